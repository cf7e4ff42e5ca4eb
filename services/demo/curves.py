"""Training curves for the demo's report: read from the run's model manifests, drawn as SVG.

Each training writes its loss curve into its model's manifest (``metrics.loss_curve``:
[step, mean loss] per window, perception/train.py ``loss_curve``), so the curve of the base
model trained in phase 0 and of every part head trained while the demo ran is on disk with
the model it made; the report draws them side by side, one panel per model, without any
plotting package.
"""

from __future__ import annotations

import html
from pathlib import Path

PANEL_W, PANEL_H, MARGIN = 320, 180, 36


def training_curves(model_root: Path) -> list[dict]:
    """One entry per model version under ``model_root`` whose manifest keeps a loss curve:
    {"model", "trained" (what the training added: "whole objects" or the part's concept),
    "curve", "train_seconds", "steps_run" and "steps" configured (None for models trained
    before they were kept)}.
    Unreadable versions are left out (the report must not fail)."""
    from services.perception.model_store import ModelStoreError, read_manifest, version_dir, versions
    out = []
    for v in versions(model_root):
        try:
            manifest = read_manifest(version_dir(model_root, v))
        except ModelStoreError:
            continue
        curve = manifest.metrics.get("loss_curve")
        if not curve:
            continue
        out.append({"model": f"seg-v{v:04d}",
                    "trained": manifest.metrics.get("concept") or "whole objects",
                    "curve": [[int(s), float(loss)] for s, loss in curve],
                    "train_seconds": manifest.metrics.get("train_seconds"),
                    "steps_run": manifest.metrics.get("steps_run"),
                    # configured: a part head's metrics, a base model's training config
                    "steps": manifest.metrics.get("steps",
                                                  manifest.metrics.get("config", {}).get("steps"))})
    return out


def curve_svg(entry: dict) -> str:
    """One training's loss against its step, as an inline SVG panel with its axes' ranges
    ("" for a curve with no point)."""
    pts = entry["curve"]
    if not pts:
        return ""
    steps, losses = [p[0] for p in pts], [p[1] for p in pts]
    lo, hi = min(losses), max(losses)
    span = (hi - lo) or 1.0
    w, h = PANEL_W - 2 * MARGIN, PANEL_H - 2 * MARGIN

    def xy(step: int, loss: float) -> str:
        x = MARGIN + w * (step - steps[0]) / max(steps[-1] - steps[0], 1)
        y = MARGIN + h * (hi - loss) / span
        return f"{x:.1f},{y:.1f}"

    line = " ".join(xy(s, loss) for s, loss in zip(steps, losses))
    cut = entry.get("steps_run") and entry.get("steps") and entry["steps_run"] < entry["steps"]
    title = html.escape(f"{entry['model']}: {entry['trained']}"
                        + (f" ({entry['train_seconds']} s)" if entry.get("train_seconds") else "")
                        + (f", {entry['steps_run']} of {entry['steps']} steps (time budget)"
                           if cut else ""))
    return (f"<svg xmlns='http://www.w3.org/2000/svg' width='{PANEL_W}' height='{PANEL_H}' "
            f"style='background:#fafafa;margin:4px'>"
            f"<text x='{MARGIN}' y='16' font-size='12'>{title}</text>"
            f"<rect x='{MARGIN}' y='{MARGIN}' width='{w}' height='{h}' fill='none' stroke='#ccc'/>"
            f"<polyline points='{line}' fill='none' stroke='#0072b2' stroke-width='1.5'/>"
            f"<text x='2' y='{MARGIN + 4}' font-size='10'>{hi:.3f}</text>"
            f"<text x='2' y='{MARGIN + h}' font-size='10'>{lo:.3f}</text>"
            f"<text x='{MARGIN}' y='{PANEL_H - 8}' font-size='10'>step {steps[0]}</text>"
            f"<text x='{MARGIN + w - 50}' y='{PANEL_H - 8}' font-size='10'>step {steps[-1]}</text>"
            f"</svg>")

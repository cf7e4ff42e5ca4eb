"""The demo's output folder: report.json (docs/report.md), report.html, the grown ontology, a
Rerun recording of frames, masks and beliefs."""

from __future__ import annotations

import base64
import html
import json
import shutil
import statistics
from pathlib import Path

import cv2
import numpy as np

from hanging.files import write_atomic, write_json_atomic

from .curves import curve_svg, training_curves
from .observer import SCORED_CLASSES, Observer
from .scenario import Scenario

PALETTE = np.array([[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48],
                    [145, 30, 180], [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212]],
                   np.uint8)


def perception_counts(obs) -> dict:
    """Frames perception answered, those it answered with the network's labels of the frame
    before, those the network ran on the changed box of alone, and contact pairs answered as
    on the frame before (the services' last status counters)."""
    counts = [dict(st.counters) for k, st in list(obs.statuses.items()) if k.startswith("perception/")]
    return {"frames_answered": sum(int(c.get("answered", 0)) for c in counts),
            "frames_labels_reused": sum(int(c.get("labels_reused", 0)) for c in counts),
            "frames_network_region": sum(int(c.get("network_regions", 0)) for c in counts),
            "contacts_reused": sum(int(c.get("contacts_reused", 0)) for c in counts)}


def flow_panel(frame, masks, prev, concept: str) -> np.ndarray:
    """The picture dimmed, with each object's flow points as perception's flow stage tracks
    them from the answered frame before (``prev``: (Frame, MaskSet) or None): a dot where a
    corner is now, a line from where it was (drawn 4x as long: a still head moves them a
    pixel or less)."""
    from services.perception.flow import FlowView, to_gray, track_points
    from services.perception.segmentation import STUFF_CLASSES

    out = (frame.rgb * 0.5).astype(np.uint8)
    if prev is None:
        return out
    prev_frame, prev_masks = prev
    views = [FlowView(to_gray(f.rgb), f.depth, f.intrinsics, f.camera_pose, f.stamp)
             for f in (prev_frame, frame)]
    before = {m.object_id: m.mask for m in prev_masks.objects}
    for i, m in enumerate(o for o in masks.objects if o.class_name != concept):
        if m.class_name in STUFF_CLASSES or m.object_id not in before:
            continue
        tracked = track_points(*views, before[m.object_id], m.mask)
        if tracked is None:
            continue
        colour = tuple(int(c) for c in PALETTE[i % len(PALETTE)])
        for (u0, v0), (u1, v1) in zip(tracked[0], tracked[1]):
            tail = (int(round(u1 + 4 * (u0 - u1))), int(round(v1 + 4 * (v0 - v1))))
            cv2.line(out, tail, (int(round(u1)), int(round(v1))), colour, 1)
            cv2.circle(out, (int(round(u1)), int(round(v1))), 2, colour, -1)
    return out


def figure(frame, masks, concept: str, prev=None) -> np.ndarray:
    """Like the paper's Figure 3: RGB | object segmentation | flow points | contact masks and
    parts (``prev``: the answered frame before, for the flow points)."""
    rgb = frame.rgb.copy()
    seg = (rgb * 0.35).astype(np.uint8)
    for i, m in enumerate(o for o in masks.objects if o.class_name != concept):
        seg[m.mask] = PALETTE[i % len(PALETTE)]
    contact = (rgb * 0.6).astype(np.uint8)
    for c in masks.contacts:
        contact[c.subject_mask | c.object_mask] = (255, 230, 0)
    for m in masks.objects:
        if m.class_name == concept:
            contact[m.mask] = (255, 0, 255)
            seg[m.mask] = (255, 0, 255)
    return np.concatenate([rgb, seg, flow_panel(frame, masks, prev, concept), contact], axis=1)


def png_b64(img_rgb: np.ndarray) -> str:
    ok, buf = cv2.imencode(".png", img_rgb[..., ::-1])
    return base64.b64encode(buf.tobytes()).decode() if ok else ""


def hanging_summary(sc: Scenario) -> dict:
    out = {}
    for goal, key in (("hang", "hanging"), ("unhook", "unhooking")):
        trials = [t for t in sc.trials if t.goal == goal]
        successes = sum(t.success for t in trials)
        out[key] = {"trials": len(trials), "successes": successes,
                    "success_rate": successes / len(trials) if trials else None,
                    "agent_believed_success": sum(t.agent_state == "succeeded" for t in trials),
                    "median_goal_s": statistics.median([t.seconds for t in trials]) if trials else None,
                    "details": [t.__dict__ | {"success": t.success} for t in trials]}
        if goal == "unhook":  # of the mugs set down on the table, how many stand on their base
            out[key]["set_down_upright"] = sum(bool(t.success and t.truth.get("upright"))
                                               for t in trials)
    return out


def versions() -> dict:
    import importlib.metadata as md
    pkgs = ("eclipse-zenoh", "sapien", "torch", "clingo", "owlready2", "open3d-cpu", "python-fcl")
    out = {}
    for p in pkgs:
        try:
            out[p] = md.version(p)
        except md.PackageNotFoundError:
            out[p] = None
    from hanging.schema import SCHEMA_VERSION
    out["schema"] = SCHEMA_VERSION
    return out


def perceived_objects(obs: Observer) -> dict:
    """Every id the agent gave a mug, hook or table: its class, where it was last seen, how
    often, and (evaluation only) the simulation object it matched last. A diagnosis: one sim
    object under several ids, or an id that matched none, shows where the agent was misled."""
    out = {}
    for oid, cls in sorted(obs.classes.items()):
        if cls in SCORED_CLASSES:
            pos = obs.positions.get(oid)
            out[oid] = {"class": cls, "sim": obs.sim_of.get(oid, ""),
                        "frames": len(obs.sightings.get(oid, ())),
                        "position": [round(float(v), 3) for v in pos] if pos is not None else None}
    return out


def write_report(out: Path, sc: Scenario, obs: Observer, result: dict, console) -> dict:
    concept = sc.cfg.concept
    concepts = [{"name": c.concept, "definition": c.definition, "supportee": c.supportee_class,
                 "supporter": c.supporter_class, "ontology": c.ontology_path,
                 "exemplars": obs.progress.get(f"collect:{c.concept}").done
                 if obs.progress.get(f"collect:{c.concept}") else 0} for c in obs.concepts]
    report = {
        "completed": result.get("completed", False),
        "phases": result.get("phases", {}),
        "concepts": concepts,
        "parts": obs.part_scores(),
        **hanging_summary(sc),
        "loop": {"triple_batches": obs.batches, "hz": round(obs.loop_hz(), 2),
                 "hz_by_phase": {name: round(obs.hz_between(*span), 2)
                                 for name, span in result.get("spans", {}).items()},
                 "ms_per_stage": obs.stage_summary(),
                 "ms_per_stage_by_phase": {name: obs.stage_summary(*span)
                                           for name, span in result.get("spans", {}).items()},
                 "reasoner_iterations": obs.beliefs.iteration if obs.beliefs else 0,
                 # frames answered, and those whose picture had not changed (the network's
                 # labels reused: perception config unchanged_max_px)
                 **perception_counts(obs)},
        "timings": result.get("timings", {}),
        "models": [{"version": m.version, "classes": list(m.classes), "metrics": dict(m.metrics)}
                   for m in obs.models],
        # the base model's and each part head's loss by step, from the run's manifests
        "training_curves": training_curves(out / "var" / "models"),
        "belief_changes": [c.__dict__ for c in obs.changes],  # all: a trial is traced from them
        "notes": sc.notes,
        "objects": perceived_objects(obs),
        "sim_objects": obs.sim_seen,
        "versions": versions(),
    }
    write_json_atomic(out / "report.json", report)
    write_atomic(out / "part_views.jsonl",
                 "".join(json.dumps(v) + "\n" for v in obs.part_views).encode())
    grown = [c["ontology"] for c in concepts if c["ontology"]]
    if grown and Path(grown[-1]).is_file():
        shutil.copy(grown[-1], out / Path(grown[-1]).name)
    pictures = {}
    for name, (frame, masks, prev) in sc.snapshots.items():
        pictures[name] = png_b64(figure(frame, masks, concept, prev))
    write_atomic(out / "report.html", render_html(report, pictures).encode())
    if obs.recorder is not None:
        obs.recorder.close()  # recording.rrd: written while the demo ran (recorder.py)
    summary_table(report, console)
    return report


def render_html(report: dict, pictures: dict[str, str]) -> str:
    esc = html.escape
    rows = "".join(f"<tr><td>{esc(k)}</td><td>{v}</td></tr>" for k, v in report["timings"].items())
    pics = "".join(f"<figure><img src='data:image/png;base64,{b}'><figcaption>{esc(n)}: RGB | "
                   f"segmentation | flow points | contact masks (yellow) and learned part (magenta)</figcaption>"
                   f"</figure>" for n, b in pictures.items())
    concepts = "".join(f"<li><b>{esc(c['name'])}</b> &equiv; {esc(c['definition'])} "
                       f"({c['exemplars']} exemplars)</li>" for c in report["concepts"]) or "<li>none</li>"
    trials = "".join(
        f"<tr><td>{esc(d['goal'])}</td><td>{esc(d['mug'])}</td><td>{esc(d['target'])}</td>"
        f"<td>{esc(d['agent_state'])}: {esc(d['agent_detail'])}</td><td>{d['success']}</td>"
        f"<td>{d['seconds']}</td></tr>"
        for key in ("hanging", "unhooking") for d in report[key]["details"])
    models = "".join(f"<li>model v{m['version']}: {esc(', '.join(m['classes']))} &mdash; "
                     f"{esc(json.dumps(m['metrics'])[:400])}</li>" for m in report["models"])
    curves = "".join(curve_svg(c) for c in report.get("training_curves", ()))
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>hanging-around demo</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}} img{{max-width:100%}}
table{{border-collapse:collapse}} td,th{{border:1px solid #ccc;padding:3px 8px}}</style></head><body>
<h1>hanging-around: demo report</h1>
<p>Completed: <b>{report['completed']}</b>. Phases: {esc(json.dumps(report['phases']))}</p>
<h2>What the agent saw</h2>{pics or '<p>no pictures captured</p>'}
<h2>New concepts (grown ontology)</h2><ul>{concepts}</ul>
<h2>Models</h2><ul>{models or '<li>none</li>'}</ul>
<h2>Training (loss by step)</h2>{curves or '<p>no training curve recorded</p>'}
<h2>Functional part recognition (vs simulation ground truth)</h2><pre>{esc(json.dumps(report['parts'], indent=2))}</pre>
<h2>Hanging and unhooking</h2><table><tr><th>goal</th><th>mug</th><th>target</th><th>agent</th><th>success (truth)</th><th>s</th></tr>{trials}</table>
<pre>{esc(json.dumps({k: {kk: vv for kk, vv in report[k].items() if kk != 'details'} for k in ('hanging', 'unhooking')}, indent=2))}</pre>
<h2>Loop</h2><pre>{esc(json.dumps(report['loop'], indent=2))}</pre>
<h2>Timings (s)</h2><table>{rows}</table>
<h2>Notes</h2><pre>{esc(chr(10).join(report['notes']))}</pre>
</body></html>"""


def _part_scores_text(p: dict) -> str:
    r = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    return f"precision {r(p['precision'])}, detection {r(p['detection_rate'])}, iou {r(p['iou'])}"


def summary_table(report: dict, console) -> None:
    from rich.table import Table
    t = Table(title="hanging-around demo summary")
    t.add_column("what")
    t.add_column("result")
    t.add_row("completed", str(report["completed"]))
    for c in report["concepts"]:
        t.add_row(f"concept {c['name']}", f"{c['exemplars']} exemplars")
    full = report["parts"].get("in_full_view", {})
    for k in ("on_hook", "off_hook"):
        t.add_row(f"part {k}", _part_scores_text(report["parts"][k]))
        if k in full:
            t.add_row("  in full view", _part_scores_text(full[k]))
    for k in ("hanging", "unhooking"):
        h = report[k]
        t.add_row(k, f"{h['successes']}/{h['trials']} (agent believed {h['agent_believed_success']})")
    total = report["loop"]["ms_per_stage"].get("perception.total")
    trials_hz = report["loop"]["hz_by_phase"].get("trials")
    t.add_row("loop", f"{report['loop']['hz']} Hz" + (f" (trials {trials_hz} Hz)" if trials_hz else "") + (
        f", perception p50 {total['p50_ms']} ms / p99 {total['p99_ms']} ms" if total else ""))
    t.add_row("total time", f"{report['timings'].get('total')} s")
    console.print(t)

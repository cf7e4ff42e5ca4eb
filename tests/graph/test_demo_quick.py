"""The main job, small: `hang demo --quick` runs every phase for real over Zenoh."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# A guard, not a speed test: on a CPU without bfloat16 (session 14) the quick demo, base
# model included, ran past the 600 s default; on session 19's slower CPU it ran 10 minutes
# and more with the base model trained before it
pytestmark = [pytest.mark.graph, pytest.mark.slow, pytest.mark.timeout(1800)]


def test_quick_demo_runs_the_whole_story(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "services.cli", "demo", "--quick", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=1800)
    tail = (proc.stdout + proc.stderr)[-4000:]
    assert proc.returncode == 0, tail
    report = json.loads((out / "report.json").read_text())
    assert report["completed"], report["notes"]
    names = {c["name"]: c for c in report["concepts"]}
    assert "MugSuppByHook" in names and names["MugSuppByHook"]["exemplars"] > 0
    assert "SuppBy" in names["MugSuppByHook"]["definition"] or "Hook" in names["MugSuppByHook"]["definition"]
    assert any("MugSuppByHook" in m["classes"] for m in report["models"]), "no retrained model"
    assert (out / "report.html").stat().st_size > 10_000  # pictures are inlined
    # the part head trained in the run left its loss curve, and the page draws it
    heads = [c for c in report["training_curves"] if c["trained"] == "MugSuppByHook"]
    assert heads and len(heads[0]["curve"]) >= 2, report["training_curves"]
    assert "<polyline" in (out / "report.html").read_text()
    assert (out / "recording.rrd").stat().st_size > 0
    assert list(out.glob("hanging-grown-v*.owl")), "grown ontology not saved with the report"
    assert report["hanging"]["trials"] >= 1
    assert report["loop"]["triple_batches"] > 0

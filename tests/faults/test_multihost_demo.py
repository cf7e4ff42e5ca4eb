"""Several hosts running the quick demo: deploy/graph.yml's `hosts:` split (h1: simulation and
perception; h2: reasoning, part learning, pose solving) in two Linux network namespaces, one
supervisor and one router per host, the routers linked over a veth. The link is cut for a few
seconds while exemplars are being collected; the demo still completes, and every exemplar and
model version stored before the cut is still there and intact afterwards.

`hang up --graph G --host h1` runs in the first namespace, `hang demo --quick --graph G
--host h2` in the second: the same commands two real machines would run.
"""

import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from .netns import two_hosts, why_no_netns
from .test_kill_during_demo import _store_rows

ROOT = Path(__file__).resolve().parents[2]
# A guard, not a speed test: on session 19's slower CPU the demo was still in its trials
# 12 minutes after the link came back (its hang and unhook goals retrying)
pytestmark = [pytest.mark.graph, pytest.mark.slow, pytest.mark.timeout(1800)]

NS1, NS2 = "hang_d1", "hang_d2"
IP1, IP2 = "10.231.8.1", "10.231.8.2"
CUT_S = 6.0
SCENE = ROOT / "services" / "sim" / "scenes" / "hook_wall.json"


def _graph_for_namespaces(path: Path) -> Path:
    """deploy/graph.yml with its placeholder host addresses replaced by the namespaces' ones."""
    g = yaml.safe_load((ROOT / "deploy" / "graph.yml").read_text())
    g["hosts"]["h1"]["listen"] = ["tcp/127.0.0.1:7447", f"tcp/{IP1}:7448"]
    g["hosts"]["h2"]["connect"] = [f"tcp/{IP1}:7448"]
    path.write_text(yaml.safe_dump(g))
    return path


def _sim_answers_from_h2(hosts) -> bool:
    """h2's router routes a status query to h1's simulation (one try, a few seconds)."""
    code = ("from hanging.bus import BusConfig, open_session; from hanging import keys; "
            "s = open_session(BusConfig(mode='client', connect=('tcp/127.0.0.1:7447',), listen=())); "
            "r = [x for x in s.get(keys.status('sim_0', 'sim', 'main'), timeout=3.0) if x.ok]; "
            "print(len(r))")
    out = subprocess.run(hosts.exec(hosts.ns2, sys.executable, "-c", code), cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    return out.stdout.strip() not in ("", "0")


def test_quick_demo_across_two_hosts_survives_a_cut_link(tmp_path):
    why = why_no_netns()
    if why:
        pytest.skip(why)
    from rich.console import Console

    from services.demo.main import ensure_base_model
    from services.part_learning.store import ExemplarStore
    from services.perception.model_store import load_model, version_dir, versions

    base = ensure_base_model(Console(), quick=True)  # trains once if there is none
    graph = _graph_for_namespaces(tmp_path / "graph.yml")
    run_dir = tmp_path / "run"
    models = run_dir / "var" / "models"
    models.mkdir(parents=True)
    shutil.copytree(base, models / base.name)  # what the demo does; h1 needs it first
    base_versions = set(versions(models))
    h1_env = {"HANGING_SIM_SCENE": str(SCENE), "HANGING_PERCEPTION_MODEL_ROOT": str(models)}
    h1_log = open(tmp_path / "h1.log", "wb")
    with two_hosts(NS1, NS2, IP1, IP2, "hang_dv1", "hang_dv2") as hosts:
        h1 = subprocess.Popen(hosts.exec(NS1, sys.executable, "-m", "services.cli", "up", "--graph",
                                         str(graph), "--host", "h1", "--log-dir",
                                         str(run_dir / "logs-h1")),
                              cwd=ROOT, env={**os.environ, **h1_env}, stdout=h1_log,
                              stderr=subprocess.STDOUT)
        demo = subprocess.Popen(hosts.exec(NS2, sys.executable, "-m", "services.cli", "demo",
                                           "--quick", "--graph", str(graph), "--host", "h2",
                                           "--scene", str(SCENE), "--out", str(run_dir)),
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True)
        lines: list[str] = []
        collecting = threading.Event()

        def read():
            for line in demo.stdout:
                lines.append(line)
                if "phase 2b" in line:
                    collecting.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        cut = {}
        try:
            assert collecting.wait(480), "the demo never reached the collect phase:\n" + \
                "".join(lines)[-3000:]
            time.sleep(3.0)
            rows_before = _store_rows(run_dir)
            versions_before = set(versions(models))
            t_cut = time.monotonic()
            hosts.cut()
            cut["reachable_during_cut"] = hosts.reachable()
            time.sleep(max(0.0, CUT_S - (time.monotonic() - t_cut)))
            hosts.restore()
            t_up = time.monotonic()
            cut["seconds"] = round(t_up - t_cut, 1)
            recovered = False
            while not recovered and time.monotonic() - t_up < 120 and demo.poll() is None:
                recovered = _sim_answers_from_h2(hosts)
            cut["recovered_after_s"] = round(time.monotonic() - t_up, 1) if recovered else None
            demo.wait(timeout=1200)  # a guard: slower on a CPU without bfloat16, or a slower CPU
            reader.join(timeout=10)
        finally:
            for p in (demo, h1):
                if p.poll() is None:
                    p.terminate()
            for p in (demo, h1):
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
            h1_log.close()
    text = "".join(lines)
    print("link cut:", cut)
    assert not cut["reachable_during_cut"], "the link was cut but h1 still answered pings"
    assert cut["recovered_after_s"] is not None, "h2 never reached h1's simulation again"
    assert demo.returncode == 0, text[-3000:]
    report = json.loads((run_dir / "report.json").read_text())
    assert report["completed"], report["notes"]
    # the services really were split: h1's supervisor ran only h1's, the demo's only h2's
    assert sorted(p.name for p in (run_dir / "logs-h1").glob("*.log")) == \
        ["perception.main.log", "router.log", "sim.main.log"]
    assert sorted(p.name for p in (run_dir / "logs").glob("*.log")) == \
        ["part_learning.main.log", "pose_solver.main.log", "reasoning.main.log", "router.log"]
    # nothing stored before the cut is lost or changed; everything stored loads and verifies
    after = _store_rows(run_dir)
    changed = {i for i, sha in rows_before.items() if after.get(i) != sha}
    assert not changed, f"exemplars lost or changed: {sorted(changed)}"
    assert len(after) >= len(rows_before)
    store = ExemplarStore(run_dir / "var" / "exemplars")
    for item in store.list():
        store.load(item)  # checksum verified
    store.close()
    all_versions = set(versions(models))
    assert versions_before <= all_versions and base_versions <= all_versions
    assert all_versions - base_versions, "no model was retrained across the hosts"
    for v in all_versions:
        load_model(version_dir(models, v))  # every version complete
    served = re.findall(r"now serving model v(\d+)", (run_dir / "logs-h1" / "perception.main.log")
                        .read_text())
    assert served, "perception on h1 never switched to the model trained on h2"
    print(f"exemplars before cut {len(rows_before)}, after {len(after)}; model versions "
          f"{sorted(all_versions)}; demo timings {report.get('timings')}")


"""Fault injection: SIGKILL each service in turn (and the router once) at random moments of a
quick demo. The supervisor restarts each one, the demo still completes with the same outcome
class, and no stored exemplar or model version is lost or corrupt."""

import json
import os
import random
import re
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# Each SIGKILL costs a restart and, for part learning, a training from the start: the quick
# demo under kills ran 9-11 minutes on this 2-core machine (the global limit is 10), and
# past 15 on session 19's slower CPU, where the base model was trained inside the test as
# well (`make test-slow` now trains it first)
pytestmark = [pytest.mark.graph, pytest.mark.slow, pytest.mark.timeout(1800)]

VICTIMS = ["services.perception.main", "services.reasoning.main", "services.part_learning.main",
           "services.pose_solver.main", "services.sim.main", "hanging.router"]


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _store_rows(run_dir: Path) -> dict[int, str]:
    db = run_dir / "var" / "exemplars" / "index.sqlite"
    if not db.exists():
        return {}
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
    try:
        return dict(con.execute("SELECT id, sha256 FROM exemplars"))
    except sqlite3.Error:
        return {}
    finally:
        con.close()


def test_services_killed_during_the_quick_demo(tmp_path):
    run_dir = tmp_path / "run"
    demo = subprocess.Popen([sys.executable, "-m", "services.cli", "demo", "--quick", "--out",
                             str(run_dir)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    rng = random.Random(int(os.environ.get("HANGING_FAULT_SEED", "1")))
    killed, seen_rows = [], {}
    output: list[str] = []
    reader = threading.Thread(target=lambda: output.extend(demo.stdout), daemon=True)
    reader.start()
    try:
        start = time.monotonic()
        victims = list(VICTIMS)
        next_kill = start + 25 + rng.uniform(0, 10)  # once the services are up
        while demo.poll() is None:
            time.sleep(0.5)
            if victims and time.monotonic() >= next_kill:
                target = victims[0]
                for pid in _children(demo.pid):
                    if target in _cmdline(pid):
                        seen_rows.update(_store_rows(run_dir))
                        os.kill(pid, signal.SIGKILL)
                        killed.append((target, round(time.monotonic() - start, 1)))
                        victims.pop(0)
                        break
                next_kill = time.monotonic() + rng.uniform(8, 20)
        reader.join(timeout=10)
    finally:
        if demo.poll() is None:
            demo.kill()
    text = "".join(output)
    assert demo.returncode == 0, text[-3000:]
    report = json.loads((run_dir / "report.json").read_text())
    assert report["completed"], report["notes"]
    assert len(killed) >= 4, f"only killed {killed}"
    # no exemplar that was stored before a kill is lost or changed
    after = _store_rows(run_dir)
    lost = {i for i in seen_rows if i not in after or after[i] != seen_rows[i]}
    assert not lost, f"exemplars lost or changed: {sorted(lost)}"
    from services.part_learning.store import ExemplarStore
    store = ExemplarStore(run_dir / "var" / "exemplars")
    for item in store.list():
        store.load(item)  # checksum verified
    from services.perception.model_store import load_model, version_dir, versions
    for v in versions(run_dir / "var" / "models"):
        load_model(version_dir(run_dir / "var" / "models", v))  # every version complete
    recoveries = [float(m) for m in re.findall(r"recovered ([0-9.]+) s after it exited", text)]
    print("killed:", killed)
    print("recovery times (s):", recoveries)
    assert len(recoveries) >= len(killed) - 1  # the router's own recovery is not a token

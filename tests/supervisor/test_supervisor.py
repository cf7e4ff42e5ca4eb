"""The supervisor as users run it: a real process tree, a real router, a tiny service."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hanging import keys
from hanging.bus import open_session
from hanging.testing import free_port, loopback_peer
from services.supervisor.core import ChildState, GraphError, RestartPolicy, load_graph

from hanging.testing import wait_until

ROOT = Path(__file__).resolve().parents[2]
TINY = Path(__file__).with_name("tiny_service.py")


def _graph(tmp_path, port, instances=1):
    g = tmp_path / "graph.yml"
    g.write_text(f"""robot: sim_0
router: {{listen: tcp/127.0.0.1:{port}}}
services:
  tiny:
    command: [{sys.executable}, {TINY}, --name, tiny]
    instances: {instances}
""")
    return g


def _alive(session):
    return {str(r.ok.key_expr) for r in session.liveliness().get(
        keys.alive_pattern("sim_0"), timeout=1.0) if r.ok is not None}


def _pid_exists(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _children_of(pid):
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


@pytest.mark.bus
def test_kill_restart_and_clean_stop(tmp_path):
    port = free_port()
    sup = subprocess.Popen([sys.executable, "-m", "services.supervisor.main", "--graph",
                            str(_graph(tmp_path, port, instances=2))], cwd=ROOT,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with open_session(loopback_peer(f"tcp/127.0.0.1:{port}")) as s:
            want = {keys.alive_key("sim_0", "tiny", "i0"), keys.alive_key("sim_0", "tiny", "i1")}
            assert wait_until(lambda: want <= _alive(s), timeout=30)
            children = _children_of(sup.pid)
            assert len(children) == 3  # router + two tiny instances
            tiny_pids = [p for p in children if "tiny_service" in Path(f"/proc/{p}/cmdline").read_text()]
            os.kill(tiny_pids[0], signal.SIGKILL)
            assert wait_until(lambda: tiny_pids[0] not in _children_of(sup.pid), timeout=10)
            assert wait_until(lambda: len(_children_of(sup.pid)) == 3 and want <= _alive(s), timeout=30)
        all_pids = _children_of(sup.pid)
        sup.send_signal(signal.SIGTERM)
        out, _ = sup.communicate(timeout=30)
        assert sup.returncode == 0
        assert "exited with -9; restarting" in out
        assert not [p for p in all_pids if _pid_exists(p)], "orphan processes left"
    finally:
        if sup.poll() is None:
            sup.kill()


def test_graph_errors_name_file_and_field(tmp_path):
    bad = tmp_path / "g.yml"
    bad.write_text("services:\n  sim: {instances: 0, module: x}\n")
    with pytest.raises(GraphError, match=r"g.yml: services.sim.instances"):
        load_graph(bad)
    bad.write_text("services:\n  sim: {}\n")
    with pytest.raises(GraphError, match="module"):
        load_graph(bad)


def test_backoff_grows_and_resets():
    st, pol = ChildState("x"), RestartPolicy(initial_s=0.5, factor=2, max_s=2, reset_after_s=10)
    st.on_start(1, 0.0)
    assert st.on_exit(1, 1.0, pol) == 0.5
    st.on_start(2, 1.5)
    assert st.on_exit(1, 2.0, pol) == 1.0
    st.on_start(3, 3.0)
    assert st.on_exit(1, 3.1, pol) == 2.0
    st.on_start(4, 5.1)
    assert st.on_exit(1, 5.2, pol) == 2.0  # capped
    st.on_start(5, 10.0)
    assert st.on_exit(1, 30.0, pol) == 0.5  # stayed up long enough: reset
    assert not st.due(30.1) and st.due(30.5)

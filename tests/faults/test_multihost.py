"""Several hosts: services in two Linux network namespaces joined by a veth link, one Zenoh
router per host, routers linked across the veth. The perception-action loop runs across the
link; the link is cut for a few seconds and the loop recovers by itself.

Host "h1" runs the simulation and perception, host "h2" the reasoning, part learning and pose
solving. The addresses exist only inside the namespaces this test creates.
"""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hanging.testing import wait_until

from .netns import sh, why_no_netns
from .netns import two_hosts as make_two_hosts

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.graph, pytest.mark.slow]

NS1, NS2 = "hang_h1", "hang_h2"
IP1, IP2 = "10.231.7.1", "10.231.7.2"


@pytest.fixture
def two_hosts():
    why = why_no_netns()
    if why:
        pytest.skip(why)
    with make_two_hosts(NS1, NS2, IP1, IP2, "hang_v1", "hang_v2") as hosts:
        yield hosts


def _spawn(ns, args, env, log):
    return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, *args], cwd=ROOT, env=env,
                            stdout=log, stderr=subprocess.STDOUT)


def _status(ns, ip, service):
    """Ask host ``ns``'s router for a service's status (from inside that host)."""
    code = (
        "import sys, zenoh; from hanging.bus import BusConfig, open_session; "
        "from hanging import keys, codec; from hanging.schema import ServiceStatus; "
        f"s = open_session(BusConfig(mode='client', connect=('tcp/{ip}:7447',), listen=())); "
        f"r = [x for x in s.get(keys.status('sim_0', '{service}', 'main'), timeout=3.0) if x.ok]; "
        "st = codec.decode(r[0].ok.payload.to_bytes(), ServiceStatus) if r else None; "
        "print(st.received if st else -1, dict(st.counters).get('iteration', -1) if st else -1)"
    )
    out = subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-c", code], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    try:
        received, iteration = out.stdout.split()
        return int(received), float(iteration)
    except ValueError:
        return -1, -1.0


def test_loop_across_two_hosts_survives_a_cut_link(two_hosts, tmp_path):
    env = {**os.environ, "HANGING_PERCEPTION_MODEL_ROOT": str(tmp_path / "models"),
           "HANGING_PART_LEARNING_MODEL_ROOT": str(tmp_path / "models"),
           "HANGING_PART_LEARNING_STORE_DIR": str(tmp_path / "exemplars"),
           "HANGING_REASONING_GROWN_ONTOLOGY_DIR": str(tmp_path / "ontology"),
           "HANGING_REASONING_GOAL_JOURNAL": str(tmp_path / "goals.json"),
           "HANGING_SIM_RATE_HZ": "5"}
    log = open(tmp_path / "hosts.log", "wb")
    procs = [
        _spawn(NS1, ["-m", "hanging.router", "--listen", f"tcp/{IP1}:7447"], env, log),
        _spawn(NS2, ["-m", "hanging.router", "--listen", f"tcp/{IP2}:7447",
                     "--connect", f"tcp/{IP1}:7447"], env, log),
    ]
    bus1 = ["--mode", "client", "--connect", f"tcp/{IP1}:7447"]
    bus2 = ["--mode", "client", "--connect", f"tcp/{IP2}:7447"]
    procs += [_spawn(NS1, ["-m", "services.sim.main", *bus1], env, log),
              _spawn(NS2, ["-m", "services.reasoning.main", *bus2], env, log)]
    try:
        # Each host sees the other's services through the router link.
        assert wait_until(lambda: _status(NS1, IP1, "reasoning")[1] > 0, timeout=120), \
            "h2's reasoner not visible from h1"
        assert wait_until(lambda: _status(NS2, IP2, "sim")[0] >= 0, timeout=120), \
            "h1's sim not visible from h2"
        sh("ip", "-n", NS1, "link", "set", "hang_v1", "down")
        time.sleep(4.0)
        assert _status(NS1, IP1, "reasoning")[0] == -1, "link is down but h2 still answers"
        sh("ip", "-n", NS1, "link", "set", "hang_v1", "up")
        t0 = time.monotonic()
        before = _status(NS2, IP2, "reasoning")[1]
        assert wait_until(lambda: _status(NS1, IP1, "reasoning")[1] > before, timeout=90), \
            "no recovery after the link came back"
        print(f"recovered {time.monotonic() - t0:.1f} s after the link came back")
        assert all(p.poll() is None for p in procs), "a process died"
    finally:
        for p in procs:
            p.kill()
        log.close()

"""Bad input on every key a service reads: thousands of random and mutated payloads per key,
sent to the real services under the real supervisor. Nothing crashes or hangs, every bad
sample is counted, and good samples in between are still served."""

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from hanging import codec, keys
from hanging.bus import BusConfig, Runtime, open_session
from hanging.schema import Action, ActionResult, ServiceStatus
from hanging.testing import free_port, wait_until
from tests.shared.examples import examples

ROOT = Path(__file__).resolve().parents[2]
PER_KEY = int(os.environ.get("HANGING_FUZZ_PER_KEY", "1000"))

pytestmark = [pytest.mark.graph, pytest.mark.slow]

# key -> the services that read it (from docs/keyspace.md / hanging.subjects)
STREAMS = [keys.queries, keys.triples, keys.masks, keys.beliefs, keys.concepts, keys.models]
QUERYABLES = [keys.sim_action, keys.goals, keys.solve]


def payloads(rng: random.Random, n: int):
    good = [codec.encode(m) for m in examples().values() if not hasattr(m, "rgb")]
    for i in range(n):
        kind = i % 4
        if kind == 0:
            yield rng.randbytes(rng.randint(0, 200))
        elif kind == 1:
            p = bytearray(rng.choice(good))
            for _ in range(rng.randint(1, 4)):
                p[rng.randrange(len(p))] = rng.randrange(256)
            yield bytes(p)
        elif kind == 2:
            p = rng.choice(good)
            yield p[: rng.randrange(len(p))]
        else:
            yield rng.choice(good)  # a valid envelope, usually of the wrong type for the key


def _statuses(session):
    out = {}
    for r in session.get(keys.status_pattern("sim_0"), timeout=3.0, target=zenoh.QueryTarget.ALL):
        if r.ok is not None:
            st = codec.decode(r.ok.payload.to_bytes(), ServiceStatus)
            out[st.service] = st
    return out


def test_every_key_survives_fuzzing(tmp_path):
    port = free_port()
    graph = tmp_path / "graph.yml"
    graph.write_text((ROOT / "deploy" / "graph.yml").read_text().replace(
        "tcp/127.0.0.1:7447", f"tcp/127.0.0.1:{port}"))
    env = {**os.environ, "HANGING_PERCEPTION_MODEL_ROOT": str(tmp_path / "models"),
           "HANGING_PART_LEARNING_MODEL_ROOT": str(tmp_path / "models"),
           "HANGING_PART_LEARNING_STORE_DIR": str(tmp_path / "exemplars"),
           "HANGING_REASONING_GROWN_ONTOLOGY_DIR": str(tmp_path / "ontology"),
           "HANGING_REASONING_GOAL_JOURNAL": str(tmp_path / "goals.json")}
    sup = subprocess.Popen([sys.executable, "-m", "services.supervisor.main", "--graph", str(graph),
                            "--log-dir", str(tmp_path / "logs")], cwd=ROOT, env=env)
    try:
        with open_session(BusConfig(connect=(f"tcp/127.0.0.1:{port}",))) as s:
            assert wait_until(lambda: len(_statuses(s)) >= 6, timeout=180), "services not up"
            before = {k: v.pid for k, v in _statuses(s).items()}
            rt = Runtime(s, "sim_0", "fuzzer")
            rng = random.Random(0)
            sent = 0
            for build in STREAMS:
                key = build("sim_0")
                for p in payloads(rng, PER_KEY):
                    s.put(key, p)
                    sent += 1
            for build in QUERYABLES:
                key = build("sim_0")
                for i, p in enumerate(payloads(rng, PER_KEY // 4)):
                    for _reply in s.get(key, payload=p, timeout=2.0):
                        pass
                    if i % 50 == 0:  # a good request in between is still served
                        if build is keys.sim_action:
                            r = rt.request(key, Action(f"ok{i}", "step", params=(("n", 1.0),)),
                                           ActionResult, timeout_s=10)
                            assert r.action_id == f"ok{i}"
            time.sleep(3.0)
            after = _statuses(s)
            assert {k: v.pid for k, v in after.items()} == before, "a service restarted"
            total_bad = sum(st.decode_errors for st in after.values())
            assert total_bad >= PER_KEY, f"only {total_bad} bad samples counted of {sent}"
            assert all(st.uptime_s > 0 for st in after.values())
    finally:
        sup.send_signal(signal.SIGTERM)
        sup.wait(timeout=60)

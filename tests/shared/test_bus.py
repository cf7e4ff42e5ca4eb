"""Real Zenoh sessions on loopback (free port, scouting off): the node runtime's contract."""

import threading
import time

import msgpack
import pytest
import zenoh

from hanging import codec, keys
from hanging.bus import RequestError, Runtime
from hanging.schema import Action, ActionResult, Frame, ServiceStatus, Triple, TripleBatch

from hanging.testing import wait_until
from .examples import FRAME, TRIPLE

pytestmark = pytest.mark.bus

BAD_PAYLOADS = [
    b"not msgpack \xc1",
    msgpack.packb([99, "TripleBatch", "x", 1, 0, {}]),  # wrong schema version
    codec.encode(TRIPLE),  # wrong message type for this key
    codec.encode(FRAME)[:-10],  # truncated array
    b"\x00" * (2 * 1024 * 1024),  # oversized for this subscription's 1 MB limit
]


def test_malformed_samples_are_counted_and_good_ones_still_served(peer_factory):
    pub_session, sub_session = peer_factory(), peer_factory()
    rt = Runtime(sub_session, "sim_0", "reasoning")
    got = []
    rt.subscribe(keys.triples("sim_0"), TripleBatch, lambda m, e: got.append(m),
                 max_bytes=1024 * 1024)
    time.sleep(0.3)
    good = codec.encode(TripleBatch(1, 0.1, 1, (TRIPLE,)), "perception/main", 1)
    # BLOCK: under a loaded machine zenoh may drop a 2 MB sample on the way (CI once received
    # 9 of 10); what is tested is that every bad sample that arrives is counted
    block = zenoh.CongestionControl.BLOCK
    for bad in BAD_PAYLOADS:
        pub_session.put(keys.triples("sim_0"), bad, congestion_control=block)
        pub_session.put(keys.triples("sim_0"), good, congestion_control=block)
    ok = wait_until(lambda: len(got) == len(BAD_PAYLOADS) and rt.counters.decode_errors == len(BAD_PAYLOADS))
    assert ok, (len(got), rt.counters)
    assert all(m.triples == (TRIPLE,) for m in got)
    assert rt.status().decode_errors == len(BAD_PAYLOADS)
    assert rt.counters.last_error
    rt.close()


def test_latest_only_subscription_skips_old_frames(peer_factory):
    pub_session, sub_session = peer_factory(), peer_factory()
    rt = Runtime(sub_session, "sim_0", "perception")
    seen = []
    release = threading.Event()

    def slow(msg, env):
        seen.append(msg.frame_id)
        release.wait(2.0)

    rt.subscribe(keys.frames("sim_0"), Frame, slow, latest_only=True)
    time.sleep(0.3)
    sender = Runtime(pub_session, "sim_0", "sim")
    pub = sender.publisher(keys.frames("sim_0"), drop_when_congested=True)
    from dataclasses import replace
    for i in range(1, 21):
        pub.put(replace(FRAME, frame_id=i))
        time.sleep(0.005)
    time.sleep(0.3)
    release.set()
    assert wait_until(lambda: seen and seen[-1] == 20)
    assert len(seen) < 20  # never a queue of old frames
    assert rt.counters.skipped >= 20 - len(seen)
    rt.close()
    sender.close()


def test_queryable_typed_reply_and_error_reply(peer_factory):
    server, client = Runtime(peer_factory(), "sim_0", "sim"), Runtime(peer_factory(), "sim_0", "reasoning")

    def act(a: Action, env):
        if a.object_id == "boom":
            raise ValueError("no such object 'boom'")
        return ActionResult(a.action_id, True)

    server.queryable(keys.sim_action("sim_0"), Action, act)
    time.sleep(0.3)
    reply = client.request(keys.sim_action("sim_0"), Action("a1", "pick", "mug_1"), ActionResult)
    assert reply == ActionResult("a1", True)
    with pytest.raises(RequestError, match="no such object"):
        client.request(keys.sim_action("sim_0"), Action("a2", "pick", "boom"), ActionResult)
    with pytest.raises(RequestError, match="bad request"):
        client.request(keys.sim_action("sim_0"), TRIPLE, ActionResult)
    assert server.counters.decode_errors == 1 and server.counters.handler_errors == 1
    # still serving after both
    assert client.request(keys.sim_action("sim_0"), Action("a3", "pick", "x"), ActionResult).ok
    server.close()
    client.close()


def test_liveliness_and_status_served(peer_factory):
    node = Runtime(peer_factory(), "sim_0", "perception")
    node.start()
    observer = peer_factory()
    assert wait_until(lambda: any(
        str(r.ok.key_expr) == keys.alive_key("sim_0", "perception", "main")
        for r in observer.liveliness().get(keys.alive_pattern("sim_0"), timeout=1.0) if r.ok))
    replies = [r for r in observer.get(keys.status_pattern("sim_0"), timeout=2.0,
                                       target=zenoh.QueryTarget.ALL) if r.ok]
    statuses = [codec.decode(r.ok.payload.to_bytes(), ServiceStatus) for r in replies]
    assert [s.service for s in statuses] == ["perception"]
    node.close()
    assert wait_until(lambda: not [r for r in observer.liveliness().get(
        keys.alive_pattern("sim_0"), timeout=0.5) if r.ok])


def test_a_handler_that_never_returns_is_reported_with_its_stack(peer_factory):
    server, client = Runtime(peer_factory(), "sim_0", "pose_solver"), Runtime(peer_factory(), "sim_0", "reasoning")
    server.handler_deadline_s = 1.0
    wedged, release = [], threading.Event()
    server.on_wedged = lambda what, seconds, stack: wedged.append((what, seconds, stack))

    def stuck_solve(a: Action, env):
        release.wait(20.0)
        return ActionResult(a.action_id, True)

    server.queryable(keys.sim_action("sim_0"), Action, stuck_solve)
    server.start()
    time.sleep(0.3)
    with pytest.raises(RequestError):
        client.request(keys.sim_action("sim_0"), Action("a1", "pick", "mug_1"), ActionResult, timeout_s=0.5)
    assert wait_until(lambda: wedged, timeout=10.0)
    what, seconds, stack = wedged[0]
    assert what == f"rpc:{keys.sim_action('sim_0')}" and seconds > 1.0
    assert "stuck_solve" in stack
    release.set()
    server.close()
    client.close()


def test_a_wedged_service_process_exits_for_the_supervisor_to_restart_it(router_endpoint):
    """The default reaction, in a real process: its exit code is WEDGED_EXIT_CODE."""
    import subprocess
    import sys
    code = f"""
import threading, time
from hanging.bus import Runtime, open_session
from hanging.testing import loopback_peer
with open_session(loopback_peer({router_endpoint!r})) as session:
    rt = Runtime(session, "sim_0", "pose_solver")
    rt.handler_deadline_s = 0.5
    rt.every(0.1, lambda: threading.Event().wait(60.0), name="stuck")
    rt.start()
    time.sleep(30.0)
"""
    from hanging.bus import WEDGED_EXIT_CODE
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == WEDGED_EXIT_CODE, done.stderr[-2000:]
    assert "stuck has not returned" in done.stderr and "wedged" in done.stderr

"""The pose-solver service over real Zenoh: it merges the views it was sent and solves; with
``dump_dir`` each solve's request and reply are kept for replay."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from hanging import codec, keys
from hanging.bus import Runtime
from hanging.schema import SolveReply, SolveRequest
from hanging.testing import wait_until
from services.pose_solver.config import PoseSolverConfig
from services.pose_solver.node import PoseSolverNode, dumps_in

pytestmark = pytest.mark.bus


def test_a_solve_from_the_views_on_the_bus_is_dumped_for_replay(peer_factory, hook_scene, tmp_path):
    _, _, _, frames, masks = hook_scene
    node_rt = Runtime(peer_factory(), "sim_0", "pose_solver")
    node = PoseSolverNode(node_rt, PoseSolverConfig(dump_dir=str(tmp_path / "solves")))
    client = Runtime(peer_factory(), "sim_0", "reasoning")
    time.sleep(0.3)
    frames_out, masks_out = client.publisher(keys.frames("sim_0")), client.publisher(keys.masks("sim_0"))
    for frame, mset in zip(frames, masks):
        frames_out.put(frame)
        time.sleep(0.05)
        masks_out.put(mset)
    assert wait_until(lambda: len(node.views) == len(frames), timeout=10.0), len(node.views)
    reply = client.request(keys.solve("sim_0"),
                           SolveRequest("g1/solve0", "hang", "mug_1", "hook_1", time_limit_s=2.0),
                           SolveReply, timeout_s=30.0)
    assert reply.ok, reply.reason
    dumped = sorted(p.name for p in Path(tmp_path / "solves").iterdir())
    assert dumped == ["0001-g1_solve0.reply.msgpack", "0001-g1_solve0.request.msgpack"]
    req = codec.decode((tmp_path / "solves" / "0001-g1_solve0.request.msgpack").read_bytes(), SolveRequest)
    assert req.object_id == "mug_1" and len(req.frames) == len(frames)  # the merged views
    again = codec.decode((tmp_path / "solves" / "0001-g1_solve0.reply.msgpack").read_bytes(), SolveReply)
    assert again.candidates == reply.candidates
    node_rt.close()
    client.close()


def test_a_restarted_solver_numbers_its_dumps_on(tmp_path):
    assert dumps_in(str(tmp_path / "none")) == 0 and dumps_in("") == 0
    for name in ("0001-g1_solve0.request.msgpack", "0007-g4_solve0.request.msgpack", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    assert dumps_in(str(tmp_path)) == 7

"""The simulation service over real Zenoh: frames at the set rate, actions with typed replies."""

import time

import pytest

from hanging import keys
from hanging.bus import RequestError, Runtime
from hanging.schema import Action, ActionResult, Frame, Pose, RobotDescription
from services.sim.config import SimConfig
from services.sim.core import rendering_available

from hanging.testing import wait_until

pytestmark = [pytest.mark.bus, pytest.mark.render]


@pytest.fixture(scope="module", autouse=True)
def _needs_render():
    ok, why = rendering_available()
    if not ok:
        pytest.skip(f"no Vulkan rendering here: {why}")


def test_frames_and_action_round_trip(peer_factory):
    from services.sim.node import SimNode
    sim_rt = Runtime(peer_factory(), "sim_0", "sim")
    node = SimNode(sim_rt, SimConfig(rate_hz=10.0))
    client = Runtime(peer_factory(), "sim_0", "reasoning")
    frames, robots = [], []
    client.subscribe(keys.robot_description("sim_0"), RobotDescription, lambda r, e: robots.append(r))
    client.subscribe(keys.frames("sim_0"), Frame, lambda f, e: frames.append((time.monotonic(), f)),
                     latest_only=True)
    assert wait_until(lambda: len(frames) >= 6, timeout=30)
    # the robot description, for the pose solver: the limits the place action enforces
    assert wait_until(lambda: robots, timeout=5)
    assert robots[-1] == node.world.robot_description() and robots[-1].reach_m > 0
    assert robots[-1].gripper_closed is False  # holding nothing
    span = frames[-1][0] - frames[1][0]
    rate = (len(frames) - 2) / span
    assert 5.0 < rate < 15.0, f"frames at {rate:.1f} Hz, configured 10 Hz"
    sim_stamps = [f.stamp for _, f in frames]
    assert sim_stamps == sorted(sim_stamps)
    f = frames[-1][1]
    assert f.rgb.shape == (240, 320, 3) and f.depth.dtype.name == "float32"

    ok = client.request(keys.sim_action("sim_0"),
                        Action("a1", "look_at", "mug_1"), ActionResult, timeout_s=10)
    assert ok.ok and ok.action_id == "a1"
    bad = client.request(keys.sim_action("sim_0"),
                         Action("a2", "pick", "no_such_mug"), ActionResult, timeout_s=10)
    assert not bad.ok and "no_such_mug" in bad.reason
    far = client.request(keys.sim_action("sim_0"),
                         Action("a3", "place", "mug_1", Pose((50.0, 0.0, 1.0))), ActionResult,
                         timeout_s=10)
    assert not far.ok and far.reason
    with pytest.raises(RequestError):
        client.request(keys.sim_action("sim_0"), f, ActionResult, timeout_s=10)  # not an Action
    assert sim_rt.counters.decode_errors == 1
    # still serving after bad input
    assert wait_until(lambda: len(frames) >= 10, timeout=20)
    sim_rt.close()
    client.close()

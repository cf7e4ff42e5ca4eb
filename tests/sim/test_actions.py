"""Actions: typed results, bad actions refused with a reason, visible motions, seeded resets."""

import math
from pathlib import Path

import numpy as np
import pytest
from hanging.schema import Action, Pose

from services.sim import poses
from services.sim.core import SimWorld
from services.sim.scene import hang_pose, load_scene, random_scene

SCENES = Path(__file__).resolve().parents[2] / "services" / "sim" / "scenes"


@pytest.fixture
def world():
    return SimWorld(load_scene(SCENES / "hook_wall.json"), render=False)


@pytest.mark.parametrize(
    "action,words",
    [
        (Action("a", "fly", "mug_1"), "unknown action kind 'fly'"),
        (Action("a", "pick", "no_such_mug"), "unknown object id 'no_such_mug'"),
        (Action("a", "pick", "wall_1"), "wall_1 is a static body"),
        (Action("a", "pick"), "needs an object_id"),
        (Action("a", "place", "mug_3", Pose((50.0, 0.0, 1.0))), "beyond its reach"),
        (Action("a", "place", "mug_3", Pose((0.5, 0.0, -1.0))), "outside the workspace"),
        (Action("a", "place", "mug_3", Pose((math.nan, 0.0, 1.0))), "non-finite"),
        (Action("a", "place", "mug_3"), "needs a pose"),
        (Action("a", "carry", pose=Pose((0.5, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0))), "zero quaternion"),
        (Action("a", "step", params=(("n", -3.0),)), "whole number"),
        (Action("a", "step", params=(("steps", 3.0),)), "unknown parameter 'steps'"),
        (Action("a", "push", "mug_5", params=(("vx", 0.0),)), "must be non-zero"),
        (Action("a", "push", "mug_5", params=(("vx", 30.0),)), "at most 3 m/s"),
        (Action("a", "release"), "holds nothing"),
        (Action("a", "reset", params=(("seed", -1.0),)), "non-negative"),
        (Action("a", "look_at"), "needs an object_id or params"),
        (
            Action("a", "move_camera", "tail_cam", Pose((0.0, 0.0, 1.0))),
            "unknown camera 'tail_cam'",
        ),
    ],
)
def test_bad_actions_are_refused_with_a_reason(world, action, words):
    before = {i: world.object_pose(i) for i in world.object_ids}
    result = world.apply(action)
    assert result.ok is False and result.action_id == "a"
    assert words in result.reason
    assert {i: world.object_pose(i) for i in world.object_ids} == before  # nothing changed
    assert world.apply(Action("s", "step", params=(("n", 5.0),))).ok  # the simulation goes on
    assert world.time == pytest.approx(5 * world.timestep)


def test_pick_holds_a_standing_mug_over_its_body_not_towards_its_handle(world):
    """The gripper goes above the centre of mass (the mean of the hull vertices lay 3 cm
    towards the finely tessellated handle, where no agent could know to expect it)."""
    axis = np.array(world.object_pose("mug_3").position)  # a standing mug's frame: its axis
    assert world.apply(Action("p", "pick", "mug_3")).ok
    grip = np.array(world.object_pose("gripper").position)
    assert np.linalg.norm(grip[:2] - axis[:2]) < 0.006


def test_pick_carry_release_moves_visibly_over_steps(world):
    start = np.array(world.object_pose("mug_3").position)
    assert world.apply(Action("p", "pick", "mug_3")).ok
    assert world.held_object == "mug_3" and world.robot_description().gripper_closed
    target = Pose((0.5, -0.2, 1.1), (1.0, 0.0, 0.0, 0.0))
    r = world.apply(Action("c", "carry", pose=target, params=(("speed", 0.5),)))
    assert r.ok and world.busy
    distance = np.linalg.norm(np.subtract(target.position, start))
    n_steps = round(distance / 0.5 / world.timestep)
    world.step(n_steps // 2)
    halfway = np.array(world.object_pose("mug_3").position)
    assert 0.3 < np.linalg.norm(halfway - start) / distance < 0.7  # in between: motion is visible
    while world.busy:
        world.step(10)
    world.step(1)
    assert np.allclose(world.object_pose("mug_3").position, target.position, atol=1e-3)
    assert world.apply(Action("r", "release")).ok and world.held_object is None
    assert world.robot_description().gripper_closed is False
    world.settle(2.0)
    assert world.is_on_floor("mug_3")  # dropped from 1.1 m above the floor


def test_place_on_hook_hangs_and_place_on_tip_does_not(world):
    hook = world._objects["hook_3"]
    seg = poses.transform_points(world.object_pose("hook_3"), hook.geometry.hook_segments[4])
    pose = hang_pose(world._objects["mug_5"].geometry, seg, 0.7, 0.005)
    r = world.apply(Action("h", "place", "mug_5", pose, params=(("settle", 2.0),)))
    assert r.ok, r.reason
    assert world.is_hooked("mug_5", "hook_3") and not world.is_on_floor("mug_5")
    assert "mug_5" in world.hooked_mugs()
    above = Pose((0.5, 0.3, 0.5))
    assert world.apply(Action("d", "place", "mug_5", above, params=(("settle", 2.0),))).ok
    assert world.is_on_floor("mug_5") and not world.is_hooked("mug_5", "hook_3")
    assert "mug_5" not in world.hooked_mugs()


def test_interpolate_path_is_linear_in_position_and_turns_evenly():
    a = Pose((0.1, -0.2, 1.0), (0.9239, 0.0, 0.3827, 0.0))
    b = Pose((0.6, 0.3, 1.4), (0.0, 0.7071, 0.0, 0.7071))
    pos, quat = poses.interpolate_path(a, b, 7)
    assert pos.shape == (7, 3) and quat.shape == (7, 4)
    assert np.allclose(pos, [np.add(a.position, k / 7 * np.subtract(b.position, a.position)) for k in range(1, 8)])
    assert np.allclose(np.abs(quat[-1] @ np.asarray(b.orientation) / np.linalg.norm(b.orientation)), 1.0)
    assert np.all(quat[:, 0] >= 0)  # one sign, as poses.wxyz gives
    turns = [poses.Rotation.from_quat(np.roll(p, -1)) for p in [np.asarray(a.orientation), *quat]]
    steps = [(r0.inv() * r1).magnitude() for r0, r1 in zip(turns, turns[1:])]
    assert np.allclose(steps, steps[0]) and steps[0] > 0.1  # slerp: equal turns per step


def test_moves_end_where_they_would_whatever_the_steps_per_call():
    """Cameras are posed once per step() call, the gripper every physics step: one call of
    100 steps or 100 calls of one end at the same camera pose and the same held object."""
    ends = []
    for calls, per_call in ((100, 1), (1, 100)):
        w = SimWorld(load_scene(SCENES / "hook_wall.json"), render=False)
        assert w.apply(Action("p", "pick", "mug_3")).ok
        assert w.apply(Action("c", "carry", pose=Pose((0.5, -0.2, 1.1)), params=(("duration", 0.15),))).ok
        assert w.apply(Action("v", "move_camera", params=(("vy", 0.2), ("duration", 0.1)))).ok
        for _ in range(calls):
            w.step(per_call)
        assert not w.busy
        ends.append((w.camera_pose(), w.object_pose("mug_3")))
    (cam_a, mug_a), (cam_b, mug_b) = ends
    assert np.allclose(cam_a.position, cam_b.position) and np.allclose(cam_a.orientation, cam_b.orientation)
    assert np.allclose(mug_a.position, mug_b.position, atol=1e-6)
    assert np.allclose(mug_a.position, (0.5, -0.2, 1.1), atol=1e-3)


def test_camera_moves_by_velocity_over_steps(world):
    start = np.array(world.camera_pose().position)
    r = world.apply(Action("v", "move_camera", params=(("vy", 0.2), ("duration", 0.5))))
    assert r.ok, r.reason
    world.settle(0.25)
    assert world.busy
    assert np.allclose(np.array(world.camera_pose().position) - start, [0, 0.05, 0], atol=1e-3)
    world.settle(0.3)
    assert not world.busy
    assert np.allclose(np.array(world.camera_pose().position) - start, [0, 0.1, 0], atol=1e-6)
    bad = world.apply(Action("w", "move_camera", params=(("vy", 9.0),)))
    assert not bad.ok and "at most 2 m/s" in bad.reason


def test_push_moves_an_object(world):
    world.settle(0.2)
    start = np.array(world.object_pose("mug_5").position)
    assert world.apply(Action("p", "push", "mug_5", params=(("vy", -1.5),))).ok
    world.settle(1.0)
    moved = np.array(world.object_pose("mug_5").position) - start
    assert moved[1] < -0.05  # friction 0.8 stops 1.5 m/s in about 0.14 m


def test_seeded_reset_is_reproducible():
    world = SimWorld(random_scene(1), render=False)
    world.settle(0.3)
    assert world.apply(Action("r", "reset", params=(("seed", 3.0),))).ok
    assert world.time == 0.0
    world.settle(0.5)
    after_reset = [world.object_pose(i) for i in world.object_ids]
    fresh = SimWorld(random_scene(3), render=False)
    fresh.settle(0.5)
    assert after_reset == [fresh.object_pose(i) for i in fresh.object_ids]
    assert world.apply(Action("r", "reset", params=(("seed", 4.0),))).ok
    assert [world.object_pose(i) for i in world.object_ids] != after_reset


def test_relative_carry_applies_a_transform_to_the_picked_pose():
    """Relative poses are transforms of the object as seen: two carries of the same transform
    end at the same place (they refer to the pose at pick time, not the current one)."""
    from services.sim.core import SimWorld
    from services.sim.scene import load_scene
    from hanging.schema import Action, Pose
    import numpy as np
    w = SimWorld(load_scene("services/sim/scenes/hook_wall.json"), render=False)
    mug = next(i for i in w.object_ids if w.object_class(i) == "Mug" and w.object_pose(i).position[2] < 0.9
               and w.object_pose(i).position[2] > 0.5)
    start = np.array(w.object_pose(mug).position)
    assert w.apply(Action("p", "pick", mug)).ok
    lift = Pose((0.0, 0.0, 0.05))
    for i in range(2):
        assert w.apply(Action(f"c{i}", "carry", mug, lift, (("relative", 1.0), ("duration", 0.2)))).ok
        while w.busy:
            w.step(10)
    end = np.array(w.object_pose(mug).position)
    assert np.allclose(end - start, [0, 0, 0.05], atol=2e-3)


def test_look_at_out_of_reach_steps_round_to_the_nearest_reachable_viewpoint(world):
    base, reach = np.asarray(world.scene.robot.base), world.scene.robot.reach
    away = np.array([1.0, 0.0, 0.0])
    target = base + away * (reach - 0.35) + [0, 0, 0.2]
    # the head beyond the target: looking from where it is would put it out of reach
    assert world.apply(Action("m", "move_camera", pose=poses.look_at(target + away * 0.3, target))).ok
    xyz = tuple(zip(("x", "y", "z"), map(float, target)))
    r = world.apply(Action("a", "look_at", params=xyz + (("distance", 0.55),)))
    assert r.ok, r.reason
    eye = np.asarray(world.camera_pose().position)
    assert np.linalg.norm(eye - base) <= reach
    assert 0.7 * 0.55 - 1e-6 <= np.linalg.norm(eye - target) <= 0.55 + 1e-6
    far = base + away * (reach + 1.0)
    xyz = tuple(zip(("x", "y", "z"), map(float, far)))
    r = world.apply(Action("b", "look_at", params=xyz + (("distance", 0.3),)))
    assert not r.ok and "is reachable either" in r.reason


def test_swung_looks_at_a_wall_hook_keep_the_head_out_of_the_wall_and_in_front_of_it(world):
    """Relative swings add up: five swings of -30 degrees round a wall hook would take the head
    round behind the hook and into the wall (the renderer then sees through the wall's back)."""
    target = world._world_points("hook_3").mean(axis=0)
    xyz = tuple(zip(("x", "y", "z"), map(float, target)))
    wall_lo, wall_hi = world._local_box("wall_1")
    wall_front = world.object_pose("wall_1").position[0] + wall_lo[0]
    for i in range(6):
        r = world.apply(Action(f"a{i}", "look_at", params=xyz + (("distance", 0.55), ("azimuth", -30.0))))
        assert r.ok, r.reason
        eye = np.asarray(world.camera_pose().position)
        assert eye[0] < wall_front - 0.04, (i, eye)


def test_the_sight_check_sees_walls_between_and_objects_around_the_head(world):
    target = world._world_points("hook_3").mean(axis=0)
    assert world._sight_blocked(target + [-0.5, 0.0, 0.1], target) == ""
    assert "inside wall_1" in world._sight_blocked(np.array([1.15, 0.15, 1.3]), target)
    assert "wall_1 stands between" in world._sight_blocked(np.array([1.4, 0.15, 1.3]), target)


@pytest.mark.parametrize("a,b,crosses", [
    ((-1, 0.5, 0.5), (2, 0.5, 0.5), True),  # straight through
    ((-1, 0.5, 0.5), (-0.1, 0.5, 0.5), False),  # stops short
    ((-1, 2, 0.5), (2, 2, 0.5), False),  # passes beside
    ((0.5, 0.5, 0.5), (3, 3, 3), True),  # starts inside
    ((-1, -1, 0.5), (2, 2, 0.5), True),  # diagonally
    ((-1, 0.5, 2), (2, 0.5, 2), False),  # parallel to a face, outside it
])
def test_segment_crosses_box(a, b, crosses):
    assert poses.segment_crosses_box(a, b, np.zeros(3), np.ones(3)) is crosses


def test_look_at_bearing_picks_a_side_of_the_target_whatever_the_head_did_before(world):
    """``bearing`` is absolute (0 = the side facing the base): four bearings give four sides,
    and the same bearing the same side after the head has moved elsewhere."""
    base = np.asarray(world.scene.robot.base)
    target = np.asarray(world.object_pose("mug_3").position)
    xyz = tuple(zip(("x", "y", "z"), map(float, target)))
    to_base = (base - target)[:2] / np.linalg.norm((base - target)[:2])
    sides = {}
    for bearing in (0.0, 90.0, -90.0, 180.0, 0.0):
        r = world.apply(Action("a", "look_at", params=xyz + (("distance", 0.45), ("bearing", bearing))))
        assert r.ok, r.reason
        d = (np.asarray(world.camera_pose().position) - target)[:2]
        angle = math.degrees(math.atan2(to_base[0] * d[1] - to_base[1] * d[0], to_base @ d))
        sides.setdefault(bearing, []).append(angle)
    # each side within the 45-degree swing the sim may take to stay in reach
    for bearing, angles in sides.items():
        for a in angles:
            assert abs((a - bearing + 180) % 360 - 180) <= 45 + 1e-6, (bearing, a)
    assert abs(sides[0.0][0] - sides[0.0][1]) < 1e-6


def test_a_look_from_below_is_raised_to_see_the_target_from_a_little_above(world):
    """The head coming from something low does not look up at what is high: the base network
    is trained on views from above, and took a wall seen from below for floor."""
    target = np.asarray(world.object_pose("mug_3").position) + [0.0, 0.0, 0.3]
    low = target + [-0.5, 0.0, -0.3]
    assert world.apply(Action("m", "move_camera", pose=poses.look_at(low, target))).ok
    xyz = tuple(zip(("x", "y", "z"), map(float, target)))
    assert world.apply(Action("a", "look_at", params=xyz + (("distance", 0.5),))).ok
    offset = np.asarray(world.camera_pose().position) - target
    elevation = math.degrees(math.atan2(offset[2], np.linalg.norm(offset[:2])))
    assert 10.0 - 1e-6 <= elevation < 11.0
    assert np.linalg.norm(offset) == pytest.approx(0.5, abs=0.16)  # (or closer, to stay in reach)
    # from above, the elevation is kept
    high = target + [-0.3, 0.0, 0.4]
    assert world.apply(Action("m2", "move_camera", pose=poses.look_at(high, target))).ok
    assert world.apply(Action("b", "look_at", params=xyz + (("distance", 0.5),))).ok
    offset = np.asarray(world.camera_pose().position) - target
    assert math.degrees(math.atan2(offset[2], np.linalg.norm(offset[:2]))) == pytest.approx(53.13, abs=0.5)


def test_look_at_elevation_sets_how_high_the_head_looks_from(world):
    target = np.asarray(world.object_pose("mug_3").position)
    xyz = tuple(zip(("x", "y", "z"), map(float, target)))
    for elevation in (50.0, 20.0):
        r = world.apply(Action("a", "look_at", params=xyz + (("distance", 0.45), ("bearing", 0.0),
                                                             ("elevation", elevation))))
        assert r.ok, r.reason
        offset = np.asarray(world.camera_pose().position) - target
        assert math.degrees(math.atan2(offset[2], np.linalg.norm(offset[:2]))) == \
            pytest.approx(elevation, abs=0.5)
    r = world.apply(Action("b", "look_at", params=xyz + (("elevation", 95.0),)))
    assert not r.ok and "elevation" in r.reason


def test_a_seeded_reset_of_a_scene_file_puts_the_resting_mugs_down_anew(world):
    """Hanging mugs stay on their hooks; mugs on the table and the floor get new places and
    headings (still standing where they were put); the same seed gives the same room and a
    reset without a seed gives the file's own poses."""
    file_poses = {i: world.object_pose(i) for i in world.object_ids}
    hanging, resting = ("mug_1", "mug_2"), ("mug_3", "mug_4", "mug_5")

    def reset(**params):
        assert world.apply(Action("r", "reset", params=tuple((k, float(v)) for k, v in params.items()))).ok
        placed = {i: world.object_pose(i) for i in world.object_ids}
        world.settle(1.0)
        return placed

    a = reset(seed=7)
    for m in hanging:
        assert a[m] == file_poses[m]
    for m in resting:
        assert a[m] != file_poses[m]
        settled = np.asarray(world.object_pose(m).position)
        assert np.linalg.norm(settled - np.asarray(a[m].position)) < 0.01, m  # it stayed put
    table = [np.asarray(world.object_pose(m).position) for m in ("mug_3", "mug_4")]
    assert np.linalg.norm(table[0][:2] - table[1][:2]) > 0.08  # apart, not inside each other
    assert reset(seed=7) == a
    assert reset(seed=8) != a
    assert reset() == file_poses

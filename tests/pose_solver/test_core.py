"""Pose solver core on synthetic clouds: real open3d, real fcl, no simulation."""

from __future__ import annotations

import ast
from pathlib import Path

import fcl
import numpy as np
import pytest
import trimesh

from hanging.schema import MaskSet, ObjectMask, Pose, SolveRequest
from services.pose_solver.core import PoseSolver, solve
from services.pose_solver.geometry import pose_matrix


def _bvh(mesh):
    model = fcl.BVHModel()
    model.beginModel(len(mesh.vertices), len(mesh.faces))
    model.addSubModel(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64))
    model.endModel()
    return fcl.CollisionObject(model)


def _solve(clouds, synth, hook_scene, **kw):
    _, pose, _, _, _ = hook_scene
    return solve(object_points=clouds.object_points, part_points=clouds.part_points,
                 supporter_points=clouds.supporter_points, obstacles=clouds.obstacles,
                 object_pose=synth.pose_of(pose), **kw)


@pytest.fixture(scope="module")
def part_reply(hook_clouds, synth, hook_scene):
    return _solve(hook_clouds, synth, hook_scene, goal="hang", mode="part", time_limit_s=20.0)


def test_part_mode_threads_the_handle_on_the_peg(part_reply, synth, hook_scene):
    mug, _, hook, _, _ = hook_scene
    assert part_reply.ok, part_reply.reason
    assert part_reply.evaluated > 0
    scores = [c.score for c in part_reply.candidates]
    assert scores == sorted(scores, reverse=True)
    best = part_reply.candidates[0]
    margins = dict(best.margins)
    for name in ("contact", "above", "through_opening", "no_overlap"):
        assert margins[name] > 0, (name, margins)
    # judged on the true meshes, not on the clouds the solver saw
    target = pose_matrix(best.pose)
    assert synth.peg_through_handle(mug, target, hook)
    moved = mug.mesh.copy().apply_transform(target)
    assert not fcl.collide(_bvh(moved), _bvh(hook.mesh), fcl.CollisionRequest(),
                           fcl.CollisionResult())
    result = fcl.DistanceResult()
    assert fcl.distance(_bvh(moved), _bvh(hook.mesh), fcl.DistanceRequest(), result) < 0.015


def test_most_part_candidates_are_threaded(part_reply, synth, hook_scene):
    mug, _, hook, _, _ = hook_scene
    threaded = [synth.peg_through_handle(mug, pose_matrix(c.pose), hook)
                for c in part_reply.candidates]
    assert sum(threaded) >= 0.75 * len(threaded)


def test_approach_comes_from_the_free_end_of_the_peg(part_reply, hook_scene):
    _, _, hook, _, _ = hook_scene
    best = part_reply.candidates[0]
    start = np.asarray(best.approach[0].position) - np.asarray(best.pose.position)
    assert start @ hook.peg_dir > 0.05  # slid on from the tip side, not through the plate


def test_whole_mode_uses_the_naive_constraints(hook_clouds, synth, hook_scene):
    reply = _solve(hook_clouds, synth, hook_scene, goal="hang", mode="whole", time_limit_s=20.0)
    assert reply.ok, reply.reason
    names = {n for n, _ in reply.candidates[0].margins}
    assert {"contact", "above", "no_overlap"} <= names
    assert "through_opening" not in names


def test_blocked_supporter_reports_no_overlap(hook_clouds, synth, hook_scene):
    _, _, hook, _, _ = hook_scene
    # a dense slab of obstacle points filling the space all around the peg
    g = np.mgrid[-0.06:0.2:0.004, -0.1:0.1:0.004, 0.36:0.56:0.004].reshape(3, -1).T
    g = g[np.linalg.norm(g[:, None] - hook_clouds.supporter_points[None, ::20], axis=2).min(1) > 0.008]
    reply = solve(object_points=hook_clouds.object_points, part_points=hook_clouds.part_points,
                  supporter_points=hook_clouds.supporter_points, obstacles={"crate": g},
                  object_pose=synth.pose_of(hook_scene[1]), goal="hang", mode="part",
                  time_limit_s=20.0)
    assert not reply.ok
    assert reply.failing_constraint == "no_overlap"


def test_vertical_pole_cannot_pass_through_the_handle(hook_clouds, synth, hook_scene):
    pole = synth.trimesh.creation.cylinder(radius=0.006, segment=[[0.0, 0.0, 0.2], [0.0, 0.0, 0.6]])
    pts = synth.trimesh.sample.sample_surface_even(pole, 3000, seed=0)[0]
    reply = solve(object_points=hook_clouds.object_points, part_points=hook_clouds.part_points,
                  supporter_points=pts, obstacles={}, object_pose=synth.pose_of(hook_scene[1]),
                  goal="hang", mode="part", time_limit_s=20.0)
    assert not reply.ok
    assert reply.failing_constraint == "through_opening"
    # the naive whole-object solver happily balances the mug on the pole's top
    naive = solve(object_points=hook_clouds.object_points, part_points=hook_clouds.part_points,
                  supporter_points=pts, obstacles={}, object_pose=synth.pose_of(hook_scene[1]),
                  goal="hang", mode="whole", time_limit_s=20.0)
    assert naive.ok


def test_time_limit_is_kept_with_an_injected_clock(hook_clouds, synth, hook_scene):
    ticks = iter(np.arange(0.0, 1e6, 0.05))
    reply = _solve(hook_clouds, synth, hook_scene, goal="hang", mode="part", time_limit_s=1.0,
                   clock=lambda: float(next(ticks)))
    assert "time_limit" in reply.reason
    assert reply.solve_s <= 2.0


def test_set_down_out_of_time_still_tries_the_first_places(synth):
    """Live, the clouds alone took the whole 2 s budget under load; a solver that then gave
    up before looking at any place said "no free stable pose" for an empty table."""
    mug = synth.make_mug()
    lift = np.eye(4)
    lift[:3, 3] = [0.0, 0.0, 1.2]  # hanging somewhere above the table, upright
    mug_pts = trimesh.sample.sample_surface(mug.mesh, 3000, seed=3)[0] + lift[:3, 3]
    g = np.arange(-0.3, 0.3, 0.004)
    top = np.stack(np.meshgrid(g, g, [0.75]), -1).reshape(-1, 3)
    handle = trimesh.sample.sample_surface(mug.handle, 300, seed=3)[0] + lift[:3, 3]
    ticks = iter(np.arange(0.0, 1e6, 10.0))  # every clock read is past the deadline
    reply = solve(object_points=mug_pts, part_points=handle, supporter_points=top, obstacles={},
                  object_pose=synth.pose_of(lift), goal="set_down", time_limit_s=1.0,
                  clock=lambda: float(next(ticks)))
    assert reply.ok and len(reply.candidates) >= 1, reply.reason
    pose = reply.candidates[0].pose
    assert abs(pose.position[0]) < 0.3 and abs(pose.position[1]) < 0.3  # on the table top
    assert pose.position[2] > 0.75


@pytest.mark.parametrize("kw, problem", [
    ({"goal": "fly"}, "unknown_goal"),
    ({"mode": "half"}, "unknown_mode"),
    ({"object_points": np.zeros((0, 3))}, "empty_mask"),
    ({"supporter_points": np.zeros((3, 3))}, "supporter_out_of_view"),
    ({"part_points": np.zeros((0, 3))}, "part_not_found"),
    ({"object_points": np.full((50, 3), np.nan)}, "bad_cloud"),
])
def test_bad_input_gives_a_typed_error(hook_clouds, kw, problem):
    args = dict(object_points=hook_clouds.object_points, part_points=hook_clouds.part_points,
                supporter_points=hook_clouds.supporter_points, obstacles={},
                object_pose=Pose(), goal="hang", mode="part")
    args.update(kw)
    reply = solve(**args)
    assert not reply.ok
    assert reply.failing_constraint == "input"
    assert reply.reason.startswith(problem + ":")


def _request(hook_scene, **kw):
    _, pose, _, frames, masks = hook_scene
    base = dict(request_id="r1", goal="hang", object_id="mug_1", supporter_id="hook_1",
                frames=tuple(frames), masks=tuple(masks), time_limit_s=20.0)
    base.update(kw)
    return SolveRequest(**base)


def test_request_level_solve(hook_scene, synth):
    mug, pose, hook, _, _ = hook_scene
    reply = PoseSolver().handle(_request(hook_scene, object_pose=synth.pose_of(pose)))
    assert reply.ok and reply.request_id == "r1"
    assert synth.peg_through_handle(mug, pose_matrix(reply.candidates[0].pose), hook)


def test_request_errors_name_the_problem(hook_scene):
    _, _, _, frames, masks = hook_scene
    solver = PoseSolver()
    assert solver.handle(_request(hook_scene, object_id="mug_9")).reason.startswith("unknown_object")
    assert solver.handle(_request(hook_scene, supporter_id="hook_9")).reason.startswith(
        "unknown_supporter")
    assert solver.handle(_request(hook_scene, frames=())).reason.startswith("no_views")
    blank = tuple(MaskSet(m.frame_id, m.stamp, tuple(
        ObjectMask(o.object_id, o.class_name, np.zeros_like(o.mask)) if o.object_id == "mug_1"
        else o for o in m.objects)) for m in masks)
    assert solver.handle(_request(hook_scene, masks=blank)).reason.startswith("empty_mask")
    out_of_view = tuple(MaskSet(m.frame_id, m.stamp, tuple(
        ObjectMask(o.object_id, o.class_name, np.zeros_like(o.mask)) if o.object_id == "hook_1"
        else o for o in m.objects)) for m in masks)
    assert solver.handle(_request(hook_scene, masks=out_of_view)).reason.startswith(
        "supporter_out_of_view")
    no_part = tuple(MaskSet(m.frame_id, m.stamp, tuple(
        o for o in m.objects if o.class_name != "MugSuppByHook")) for m in masks)
    assert solver.handle(_request(hook_scene, masks=no_part)).reason.startswith("part_not_found")


def test_core_is_pure():
    root = Path(__file__).resolve().parents[2] / "services" / "pose_solver"
    for name in ("core.py", "geometry.py", "collision.py", "config.py"):
        tree = ast.parse((root / name).read_text())
        mods = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
                for a in n.names}
        mods |= {n.module.split(".")[0] for n in ast.walk(tree)
                 if isinstance(n, ast.ImportFrom) and n.module}
        assert not mods & {"zenoh", "msgpack", "sapien"}, (name, mods)


def test_poses_the_robot_cannot_reach_are_left_out(hook_clouds, synth, hook_scene):
    from hanging.schema import RobotDescription
    far_away = RobotDescription((50.0, 0.0, 0.0), 1.8)
    reply = _solve(hook_clouds, synth, hook_scene, goal="hang", mode="part", time_limit_s=20.0,
                   robot=far_away)
    assert not reply.ok and reply.failing_constraint == "reach", reply.reason
    near = RobotDescription(tuple(float(v) for v in hook_clouds.supporter_points.mean(0)), 1.5)
    reply = _solve(hook_clouds, synth, hook_scene, goal="hang", mode="part", time_limit_s=20.0,
                   robot=near)
    assert reply.ok and all(
        np.linalg.norm(np.subtract(c.pose.position, near.base)) < 1.5 for c in reply.candidates)


def test_a_table_out_of_reach_gives_no_place_to_set_down(synth):
    from hanging.schema import RobotDescription
    mug = synth.make_mug()
    lift = np.eye(4)
    lift[:3, 3] = [0.0, 0.0, 1.2]
    mug_pts = trimesh.sample.sample_surface(mug.mesh, 3000, seed=3)[0] + lift[:3, 3]
    g = np.arange(-0.3, 0.3, 0.004)
    top = np.stack(np.meshgrid(g, g, [0.75]), -1).reshape(-1, 3)
    handle = trimesh.sample.sample_surface(mug.handle, 300, seed=3)[0] + lift[:3, 3]
    kw = dict(object_points=mug_pts, part_points=handle, supporter_points=top, obstacles={},
              object_pose=synth.pose_of(lift), goal="set_down", time_limit_s=5.0)
    assert solve(**kw).ok
    # the robot reaches the mug up there but not down to the table
    reply = solve(**kw, robot=RobotDescription((0.0, 0.0, 1.6), 0.5))
    assert not reply.ok and reply.failing_constraint == "reach", reply.reason


def test_reach_is_the_grip_points_too_not_only_the_objects(synth):
    """The robot takes an object from above its centre: a carry whose object points were all
    within reach went through with the gripper 1.81 m from the base (reach 1.80)."""
    from hanging.schema import RobotDescription
    from services.pose_solver.config import PoseSolverConfig
    from services.pose_solver.core import _Search
    mug = synth.make_mug()
    pts = trimesh.sample.sample_surface(mug.mesh, 2000, seed=3)[0]
    handle = trimesh.sample.sample_surface(mug.handle, 200, seed=3)[0]
    base = np.array([0.0, 0.0, -1.0])
    cfg = PoseSolverConfig()
    reach = float(np.linalg.norm(pts - base, axis=1).max()) + max(cfg.reach_margin_m, cfg.grip_margin_m) + 0.005
    for above, out in ((0.0, False), (0.1, True)):
        robot = RobotDescription(tuple(base), reach, min_z=-2.0, grasp_above_m=above)
        s = _Search(pts, handle, pts + [0.5, 0, 0], {}, synth.pose_of(np.eye(4)), "part", cfg, robot)
        assert s.out_of_reach(np.eye(3), [s.pivot]) is out


def test_the_grip_point_is_over_the_whole_body_not_the_side_the_camera_saw(synth):
    from hanging.schema import RobotDescription
    from services.pose_solver.config import PoseSolverConfig
    from services.pose_solver.core import _Search
    mug = synth.make_mug()
    pts = trimesh.sample.sample_surface(mug.mesh, 3000, seed=4)[0]
    handle = trimesh.sample.sample_surface(mug.handle, 200, seed=4)[0]
    centre = pts.mean(0)  # on the body's axis
    seen = np.concatenate([pts[pts[:, 0] < centre[0]], handle])  # a camera on the -x side
    robot = RobotDescription((0.0, 0.0, -1.0), 5.0, min_z=-2.0)
    s = _Search(seen, handle, seen + [0.5, 0, 0], {}, synth.pose_of(np.eye(4)), "part",
                PoseSolverConfig(), robot)
    assert np.linalg.norm(seen[:, :2].mean(0) - centre[:2]) > 0.015  # what the view's mean says
    assert np.linalg.norm(s.grip[:2] - centre[:2]) < 0.01


def test_the_grip_height_is_the_objects_top_even_where_the_top_is_thin(synth):
    """A hanging mug's highest part is its handle: few points. The grip goes above it (a
    high percentile of the heights lay 3-4 cm lower), and a lone stray point does not count."""
    from services.pose_solver.geometry import top_height
    mug = synth.make_mug()
    body = trimesh.sample.sample_surface(mug.mesh, 3000, seed=5)[0]
    handle = trimesh.sample.sample_surface(mug.handle, 100, seed=5)[0]
    # turn the mug so that the handle is on top (as when it hangs by it)
    turn = trimesh.transformations.rotation_matrix(-np.pi / 2, [0, 1, 0])[:3, :3]
    pts = np.concatenate([body, handle]) @ turn.T
    top = float(pts[:, 2].max())
    assert top - np.percentile(pts[:, 2], 98) > 0.008  # the thin top the percentile misses
    stray = np.concatenate([pts, [[0.0, 0.0, top + 0.2]]])
    assert top_height(stray, 0.003) == pytest.approx(top, abs=0.003)


def test_with_neither_end_seen_a_tilted_body_has_its_base_at_the_lower_end(synth):
    """A mug hung by its handle has its base low (the hook holds the handle above the centre
    of mass). Seen only from the side (an open tube: closed_end cannot tell), set_down takes
    the lower end for the base where the axis is tilted, and leaves the fit's sign where not."""
    from services.pose_solver.config import PoseSolverConfig
    from services.pose_solver.core import _Search
    rng = np.random.default_rng(6)
    th, z = rng.uniform(0, 2 * np.pi, 3000), rng.uniform(0.02, 0.1, 3000)
    tube = np.c_[0.04 * np.cos(th), 0.04 * np.sin(th), z]  # the side wall, no base, no inside
    for tilt_deg, told in ((25.0, True), (-25.0, True), (8.0, True), (3.0, False)):
        turn = trimesh.transformations.rotation_matrix(np.radians(tilt_deg), [1, 0, 0])[:3, :3]
        pts = tube @ turn.T + [0.3, 0.2, 1.0]
        s = _Search(pts, np.zeros((0, 3)), pts + [0.5, 0, 0], {}, synth.pose_of(np.eye(4)),
                    "part", PoseSolverConfig())
        axis = s.body_axis()
        base_dir = turn @ [0.0, 0.0, -1.0]  # from the mug's middle towards its base
        assert axis is not None and abs(abs(axis @ base_dir) - 1) < 0.01
        if told:
            assert axis @ base_dir > 0 and axis[2] < 0


def test_the_base_down_pose_is_found_however_unlikely_trimesh_ranks_it(synth):
    """Live (full175), a mug whose base no view showed had its base-down pose as trimesh's
    7th and 8th stable pose; only the first six were looked at, and it was set on its rim."""
    from services.pose_solver.config import PoseSolverConfig
    from services.pose_solver.core import _Search
    rng = np.random.default_rng(2)
    th, z = rng.uniform(0, 2 * np.pi, 3000), rng.uniform(0.0, 0.1, 3000)
    wall = np.c_[0.04 * np.cos(th), 0.04 * np.sin(th), z]
    r, a = 0.038 * np.sqrt(rng.random(400)), rng.uniform(0, 2 * np.pi, 400)
    base = np.c_[r * np.cos(a), r * np.sin(a), np.zeros(400)]  # closed at z = 0
    pts = np.r_[wall, base] + [0.3, 0.2, 1.0]
    s = _Search(pts, np.zeros((0, 3)), pts + [0.5, 0, 0], {}, synth.pose_of(np.eye(4)),
                "part", PoseSolverConfig())
    rim_down = trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0])
    transforms = [rim_down] * 7 + [np.eye(4)]  # base down last, as trimesh may rank it
    best = s.resting_orientations(transforms, [0.2] * 7 + [0.05])[0][1]
    assert np.allclose(best, np.eye(3))

"""Point clouds from depth frames and masks."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from hanging.schema import CameraIntrinsics, Frame, MaskSet, ObjectMask, Pose
from services.pose_solver.geometry import (GeometryError, back_project, clouds_from_views,
                                           complete_by_revolution, inside_hull, stable_poses,
                                           symmetry_axis)


def test_back_project_a_flat_wall():
    k = CameraIntrinsics(8, 6, 4.0, 4.0, 4.0, 3.0)
    depth = np.full((6, 8), 2.0, np.float32)
    depth[0, 0] = 0.0  # no return: no point
    # camera 1 m up, looking along world +x (OpenCV: z forward = world x, y down = world -z)
    rot = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
    from scipy.spatial.transform import Rotation
    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    frame = Frame(0, 0.0, "cam", np.zeros((6, 8, 3), np.uint8), depth, k,
                  Pose((0.0, 0.0, 1.0), (w, x, y, z)))
    pts = back_project(frame, np.ones((6, 8), bool))
    assert len(pts) == 47
    assert np.allclose(pts[:, 0], 2.0)
    centre = back_project(frame, np.pad(np.ones((1, 1), bool), ((3, 2), (4, 3))))
    assert np.allclose(centre, [[2.0, 0.0, 1.0]])


def test_clouds_lie_on_the_true_surfaces(hook_scene, hook_clouds, synth):
    mug, pose, hook, _, _ = hook_scene
    truth = cKDTree(synth.trimesh.sample.sample_surface_even(
        mug.mesh.copy().apply_transform(pose), 60000, seed=1)[0])
    # seen points (before completion) are within a few mm of the mesh
    seen = clouds_from_views(*hook_scene[3:], "mug_1", "hook_1", voxel_m=0.003,
                             revolve_unseen=False)
    assert np.percentile(truth.query(seen.object_points)[0], 95) < 0.003
    # the handle part is on the handle
    handle = cKDTree(synth.trimesh.sample.sample_surface_even(
        mug.handle.copy().apply_transform(pose), 20000, seed=1)[0])
    assert np.percentile(handle.query(hook_clouds.part_points)[0], 95) < 0.003
    hook_truth = cKDTree(synth.trimesh.sample.sample_surface_even(hook.mesh, 20000, seed=1)[0])
    assert np.percentile(hook_truth.query(hook_clouds.supporter_points)[0], 95) < 0.003
    # completion adds points mostly on the true body, not phantom ones
    assert len(hook_clouds.object_points) > len(seen.object_points)
    assert np.percentile(truth.query(hook_clouds.object_points)[0], 90) < 0.004


def test_more_views_see_more_and_revolution_fills_the_back(hook_scene, synth):
    mug, pose, _, frames, masks = hook_scene
    one = clouds_from_views(frames[:1], masks[:1], "mug_1", "hook_1", voxel_m=0.003,
                            revolve_unseen=False)
    three = clouds_from_views(frames, masks, "mug_1", "hook_1", voxel_m=0.003,
                              revolve_unseen=False)
    assert len(three.object_points) > 1.3 * len(one.object_points)

    def coverage(points):  # share of outer-wall cells (10 degrees x 1 cm) holding points
        rel = points[:, :2] - pose[:2, 3]
        r = np.linalg.norm(rel, axis=1)
        wall = (r > mug.radius - 0.0015) & (r < mug.radius + 0.002)
        sector = (np.degrees(np.arctan2(rel[wall, 1], rel[wall, 0])) // 10).astype(int)
        level = (points[wall, 2] // 0.01).astype(int)
        return len(set(zip(sector, level))) / (36 * int(np.ceil(mug.height / 0.01)))

    two = clouds_from_views(frames[1:], masks[1:], "mug_1", "hook_1", voxel_m=0.003,
                            revolve_unseen=False)
    completed = complete_by_revolution(two.object_points, 0.003)
    assert coverage(completed) >= coverage(two.object_points) + 0.1
    assert coverage(completed) > 0.85
    origin, axis, _ = symmetry_axis(two.object_points, 0.003)
    assert abs(axis[2]) > 0.98  # the upright mug's axis is vertical
    assert np.linalg.norm(origin[:2] - pose[:2, 3]) < 0.006


def test_errors_name_the_problem(hook_scene):
    _, _, _, frames, masks = hook_scene
    with pytest.raises(GeometryError) as e:
        clouds_from_views([], [], "mug_1", "hook_1")
    assert e.value.problem == "no_views"
    with pytest.raises(GeometryError) as e:
        clouds_from_views(frames, masks, "mug_7", "hook_1")
    assert e.value.problem == "unknown_object"
    bad = [MaskSet(0, 0.0, (ObjectMask("mug_1", "Mug", np.ones((3, 3), bool)),))]
    with pytest.raises(GeometryError) as e:
        clouds_from_views(frames[:1], bad, "mug_1", "hook_1")
    assert e.value.problem == "bad_mask"


def test_part_points_on_the_body_wall_are_trimmed_and_the_handle_kept():
    from services.pose_solver.geometry import trim_part_to_protrusion
    rng = np.random.default_rng(0)
    vox = 0.004
    # a mug body: cylinder r = 4 cm, 9 cm tall, seen from one side (x > -1 cm)
    a = rng.uniform(-np.pi / 2 - 0.3, np.pi / 2 + 0.3, 3000)
    z = rng.uniform(0, 0.09, 3000)
    body = np.column_stack([0.04 * np.cos(a), 0.04 * np.sin(a), z])
    # a handle: a half ring sticking out 2-4 cm beyond the wall at +y
    t = rng.uniform(0, np.pi, 400)
    handle = np.column_stack([0.004 * rng.standard_normal(400), 0.04 + 0.025 * np.sin(t),
                              0.045 + 0.03 * np.cos(t)])
    wall = body[(body[:, 1] > 0.02) & (body[:, 2] > 0.02)][:150]  # perceived as part too
    part = np.concatenate([handle, wall])
    obj = np.concatenate([body, handle])
    kept = trim_part_to_protrusion(obj, part, vox)
    on_handle = cKDTree(handle).query(kept)[0] < 1e-9
    assert on_handle.mean() > 0.95  # the wall points are gone
    assert len(kept) > 0.7 * len(handle)  # most of the handle stays
    # no axis to trust (a flat cloud): what sticks out cannot be told, and it says so
    flat = np.column_stack([rng.uniform(0, 0.1, 500), rng.uniform(0, 0.1, 500), np.zeros(500)])
    with pytest.raises(GeometryError) as e:
        trim_part_to_protrusion(flat, part, vox)
    assert e.value.problem == "body_not_fitted"


def test_a_patch_of_the_handle_grows_to_the_whole_handle_and_not_onto_the_body():
    from services.pose_solver.geometry import grow_part_to_protrusion
    rng = np.random.default_rng(1)
    vox = 0.004
    a = rng.uniform(-np.pi / 2 - 0.3, np.pi / 2 + 0.3, 3000)
    z = rng.uniform(0, 0.09, 3000)
    body = np.column_stack([0.04 * np.cos(a), 0.04 * np.sin(a), z])
    t = np.linspace(0, np.pi, 400)
    handle = np.column_stack([0.002 * rng.standard_normal(400), 0.04 + 0.025 * np.sin(t),
                              0.045 + 0.03 * np.cos(t)])
    obj = np.concatenate([body, handle])
    seed = handle[180:220]  # perception found a tenth of it, near the outermost point
    grown = grow_part_to_protrusion(obj, seed, vox)
    near_handle = cKDTree(handle).query(grown)[0] < vox
    covered = cKDTree(grown).query(handle)[0] < 1.5 * vox
    assert near_handle.mean() > 0.95  # nothing of the body's wall came with it
    assert covered.mean() > 0.6  # most of what sticks out is now the part
    # a seed on the body (no protrusion next to it) stays as it was
    wall = body[(np.abs(body[:, 1]) < 0.01) & (body[:, 0] > 0.035)][:30]
    assert cKDTree(handle).query(grow_part_to_protrusion(obj, wall, vox))[0].min() > 2 * vox


def test_main_body_drops_stray_points_and_keeps_a_nearby_piece():
    import numpy as np

    from services.pose_solver.geometry import main_body
    v = 0.003
    g = np.arange(0, 0.06, v)
    body = np.stack(np.meshgrid(g, g, [0.0]), -1).reshape(-1, 3)      # 400 points
    piece = body[:60] + [0.1, 0.0, 0.0]                                 # 4 cm away, 15 %
    stray = np.array([[3.0, 0.0, 0.0], [3.0, 0.003, 0.0]] * 10)        # far: the wall behind
    out = main_body(np.concatenate([body, piece, stray]), v)
    assert len(out) == len(body) + len(piece) and out[:, 0].max() < 0.2
    # a small piece (a handle cut from the body by a hook bar) 1.5 cm away stays; 5 cm, not
    handle, far = body[:12] + [0.075, 0.0, 0.0], body[:12] + [0.0, 0.11, 0.0]
    out = main_body(np.concatenate([body, handle, far]), v)
    assert len(out) == len(body) + len(handle) and out[:, 1].max() < 0.1



def test_a_workspace_over_three_metres_is_a_typed_error(hook_scene):
    _, _, _, frames, masks = hook_scene
    with pytest.raises(GeometryError) as e:  # a margin that wide: as if a mask leaked far away
        clouds_from_views(frames, masks, "mug_1", "hook_1", voxel_m=0.003, workspace_margin_m=1.6)
    assert e.value.problem == "workspace_too_large"


def test_a_view_without_the_hooks_mask_does_not_make_the_hook_an_obstacle(hook_scene):
    _, _, _, frames, masks = hook_scene
    # the first view lost the hook's mask (perception did not name it there)
    lost = [MaskSet(m.frame_id, m.stamp, tuple(o for o in m.objects if o.object_id != "hook_1"))
            if k == 0 else m for k, m in enumerate(masks)]
    clouds = clouds_from_views(frames, lost, "mug_1", "hook_1", voxel_m=0.003)
    hook = cKDTree(clouds.supporter_points)
    for pts in clouds.obstacles.values():
        assert hook.query(pts)[0].min() > 0.006


def test_the_points_a_hook_holds_up_are_the_held_part():
    from services.pose_solver.geometry import SURROUNDINGS, held_points
    vox = 0.003
    # a handle's top bar resting on a hook bar 5 mm below it, the rest of the mug well clear;
    # the wall (surroundings) touches the mug's back but holds nothing up
    handle_top = np.column_stack([np.linspace(0, 0.03, 11), np.zeros(11), np.full(11, 1.005)])
    body = np.column_stack([np.linspace(0, 0.03, 11), np.full(11, 0.05), np.full(11, 0.95)])
    hook = np.column_stack([np.linspace(-0.02, 0.05, 25), np.zeros(25), np.full(25, 1.0)])
    wall = np.column_stack([np.linspace(0, 0.03, 11), np.full(11, 0.055), np.full(11, 0.94)])
    obj = np.concatenate([handle_top, body])
    held = held_points(obj, {"hook_1": [hook], SURROUNDINGS: [wall]}, 0.01, vox)
    assert len(held) == len(handle_top) and np.allclose(np.sort(held[:, 2]), 1.005)
    above = held_points(obj, {"hook_1": [hook + [0, 0, 0.01]]}, 0.01, vox)  # hook on top: holds nothing
    assert len(above) == 0
    # a perceived wall the mug's back leans on, points above and below: beside, not beneath
    grid = np.arange(0.9, 1.0, vox)
    leaned_on = np.stack(np.meshgrid(np.linspace(0, 0.03, 11), [0.055], grid), -1).reshape(-1, 3)
    beside = held_points(obj, {"hook_1": [hook], "wall": [leaned_on]}, 0.01, vox)
    assert len(beside) == len(handle_top)


def _half_shell(radius=0.04, height=0.1, n=40):
    """Points of the near half of an upright cylinder's wall (one side of a mug, as a view
    sees it): its axis lies on the points' convex hull."""
    a = np.linspace(np.pi, 2 * np.pi, n)
    z = np.linspace(0.0, height, 12)
    aa, zz = np.meshgrid(a, z)
    return np.column_stack([radius * np.cos(aa.ravel()), radius * np.sin(aa.ravel()), zz.ravel()])


def test_a_centre_of_mass_on_or_past_the_hull_is_brought_inside():
    pts = _half_shell()
    hull = trimesh.PointCloud(pts).convex_hull

    def inside(p):
        return np.all(np.einsum("ij,ij->i", p - hull.triangles_center, hull.face_normals) < 0)
    on_axis = np.array([0.0, 0.0, 0.03])  # on the hull's flat face
    past = np.array([0.0, 0.02, 0.03])  # behind it, where the mug's unseen half is
    inner = np.array([0.0, -0.02, 0.05])
    assert not inside(on_axis) and not inside(past) and inside(inner)
    for p in (on_axis, past):
        moved = inside_hull(hull, p)
        assert inside(moved) and np.linalg.norm(moved - p) < 0.03
    assert (inside_hull(hull, inner) == inner).all()


@pytest.mark.timeout(60)
def test_stable_poses_return_for_a_centre_of_mass_on_the_hull():
    # trimesh loops for ever on such a centre of mass (live: a wedged solver in a set-down)
    transforms, probs = stable_poses(_half_shell(), np.array([0.0, 0.0, 0.03]))
    assert len(transforms) >= 1 and abs(float(np.sum(probs)) - 1.0) < 1e-6



def test_a_mug_lying_on_the_floor_is_fitted_without_the_floor_its_mask_ran_onto():
    """Live (full217), the mask of a mug lying on the floor held floor pixels round it, a
    fifth of its points, and no body fitted; fitted again above its lowest centimetre, it
    does. The clouds are that solve's (object and perceived part, world frame)."""
    from pathlib import Path

    from services.pose_solver.geometry import symmetry_axis, trim_part_to_protrusion
    vox = 0.003
    data = np.load(Path(__file__).parent / "data" / "lying_mug_full217.npz")
    obj, part = data["object"].astype(float), data["part"].astype(float)
    body = obj[cKDTree(part).query(obj)[0] >= vox]
    assert (body[:, 2] < 0.005).mean() > 0.15  # the floor's points
    assert symmetry_axis(body, vox)[2] > 2 * vox  # which spoil the fit
    kept = trim_part_to_protrusion(obj, part, vox)
    assert 0 < len(kept) <= len(part)

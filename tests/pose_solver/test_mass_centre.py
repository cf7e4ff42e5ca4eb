"""The centre of mass the solver hangs a mug by, from the surface it sees."""

from __future__ import annotations

import numpy as np

from services.pose_solver.geometry import clouds_from_views, mass_centre, without_skirt


def _true_centre(mug) -> np.ndarray:
    """Centre of mass of ``synthetic.make_mug``'s solid (uniform density), mug frame: the wall
    ring and the base (analytic) and the handle's torus outside the wall (on a 1 mm grid)."""
    r_out, r_in, height, wall = mug.radius, mug.radius - 0.005, mug.height, 0.005
    shell = np.pi * (r_out ** 2 - r_in ** 2) * height
    base = np.pi * r_in ** 2 * wall
    g = np.arange(-0.04, 0.04, 0.001) + 0.0005
    q = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    ring = np.hypot(q[:, 0], q[:, 2]) - mug.handle_major
    p = q + mug.handle_centre
    inside = (ring ** 2 + q[:, 1] ** 2 < mug.handle_minor ** 2) & (np.hypot(p[:, 0], p[:, 1]) > r_out)
    handle = inside.sum() * 1e-9
    return (shell * np.array([0, 0, height / 2]) + base * np.array([0, 0, wall / 2])
            + handle * p[inside].mean(0)) / (shell + base + handle)


def _world(pose: np.ndarray, local: np.ndarray) -> np.ndarray:
    return pose[:3, :3] @ local + pose[:3, 3]


def test_a_seen_mug_weighs_like_a_thin_walled_one(hook_scene):
    mug, pose, _, frames, masks = hook_scene
    clouds = clouds_from_views(frames, masks, "mug_1", "hook_1", voxel_m=0.004,
                               revolve_unseen=False)
    truth = _world(pose, _true_centre(mug))
    centre = mass_centre(clouds.object_points, 0.004, clouds.part_points)
    # the centroid of the seen surface is far off; the thin-walled model within 5 mm
    assert np.linalg.norm(clouds.object_points.mean(0) - truth) > 0.01
    assert np.linalg.norm(centre - truth) < 0.005


def test_upside_down_the_base_seen_keeps_the_centre_near_it(hook_scene):
    """Where the base is seen (surface near the axis at one end: closed_end), the centre
    stays near it whichever way the fitted axis points; with neither end told apart, as in
    these views, the mug is taken to stand with its open end up."""
    mug, pose, _, frames, masks = hook_scene
    clouds = clouds_from_views(frames, masks, "mug_1", "hook_1", voxel_m=0.004,
                               revolve_unseen=False)
    rng = np.random.default_rng(0)
    r, th = mug.radius * np.sqrt(rng.random(80)), rng.uniform(0, 2 * np.pi, 80)
    base = np.c_[r * np.cos(th), r * np.sin(th), np.zeros(80)] @ pose[:3, :3].T + pose[:3, 3]
    flip = np.eye(4)
    flip[:3, :3] = np.diag([1.0, -1.0, -1.0])  # half a turn about x
    flip[2, 3] = 0.5
    for turn in (np.eye(4), flip):
        moved = lambda pts: pts @ turn[:3, :3].T + turn[:3, 3]  # noqa: E731
        truth = _world(turn @ pose, _true_centre(mug))
        seen = moved(np.r_[clouds.object_points, base])
        centre = mass_centre(seen, 0.004, moved(clouds.part_points))
        assert np.linalg.norm(centre - truth) < 0.005


def test_the_floor_a_mask_took_in_round_the_base_is_dropped(hook_scene):
    """A perceived mask of a mug on the floor takes in a ring of floor round its base; the
    centre of mass of such a cloud came out 14-20 mm low, and the hung mug swung."""
    mug, pose, _, frames, masks = hook_scene
    clouds = clouds_from_views(frames, masks, "mug_1", "hook_1", voxel_m=0.004,
                               revolve_unseen=False)
    rng = np.random.default_rng(1)
    r, th = rng.uniform(mug.radius + 0.01, 0.1, 400), rng.uniform(0, np.pi, 400)
    ring = np.c_[r * np.cos(th), r * np.sin(th), np.full(400, 0.001)] + pose[:3, 3]
    cloud = np.r_[clouds.object_points, ring]
    truth = _world(pose, _true_centre(mug))
    assert np.linalg.norm(mass_centre(cloud, 0.004, clouds.part_points) - truth) > 0.01
    kept = without_skirt(cloud, clouds.part_points, 0.004)
    assert len(kept) >= len(clouds.object_points) - 5  # the mug's own points stay
    assert np.linalg.norm(kept.mean(0) - clouds.object_points.mean(0)) < 0.002
    assert np.linalg.norm(mass_centre(kept, 0.004, clouds.part_points) - truth) < 0.005

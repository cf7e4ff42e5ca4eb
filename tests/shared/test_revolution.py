"""Bodies of revolution: the axis of a mug-like cloud, and what sticks out of it."""

import numpy as np

from hanging.revolution import (beyond_wall, body_axis_fit, body_of_revolution, radial,
                                slice_circles, symmetry_axis)

VOX = 0.003


def _mug_cloud(rng, tilt: np.ndarray):
    """A noisy 3/4 cylinder (radius 4 cm, 10 cm tall) and a 2 cm slab sticking out of it,
    turned by ``tilt`` and moved; (points, is_handle, true axis, a point on it)."""
    th = rng.uniform(0, 4.7, 1500)
    z = rng.uniform(0, 0.1, 1500)
    wall = np.c_[0.04 * np.cos(th), 0.04 * np.sin(th), z] + rng.normal(0, 0.0007, (1500, 3))
    handle = np.c_[0.045 + 0.02 * rng.random(200), 0.004 * rng.standard_normal(200),
                   0.03 + 0.04 * rng.random(200)]
    pts = np.r_[wall, handle] @ tilt.T + [0.3, -0.2, 0.7]
    return pts, np.r_[np.zeros(1500, bool), np.ones(200, bool)], tilt @ [0, 0, 1.0], np.array([0.3, -0.2, 0.7])


def test_the_axis_of_a_tilted_mug_is_found_and_its_handle_sticks_out():
    rng = np.random.default_rng(3)
    c, s = np.cos(0.6), np.sin(0.6)
    tilt = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    pts, is_handle, axis_true, on_axis = _mug_cloud(rng, tilt)
    origin, axis, residual = symmetry_axis(pts, VOX)
    assert residual < 2 * VOX
    assert abs(axis @ axis_true) > 0.99
    off = (origin - on_axis) - ((origin - on_axis) @ axis_true) * axis_true
    assert np.linalg.norm(off) < 0.005
    out = beyond_wall(pts, pts[~is_handle], origin, axis, VOX)
    assert out[is_handle].mean() > 0.8 and out[~is_handle].mean() < 0.05
    _h, r = radial(pts[~is_handle], origin, axis)
    assert abs(np.median(r) - 0.04) < 0.003


def test_slices_too_thin_to_fit_give_no_circle():
    rng = np.random.default_rng(0)
    h = rng.uniform(0, 0.1, 30)  # 30 points over 33 slices: none has 8
    centres, residuals = slice_circles(h, rng.normal(size=(30, 2)) * 0.04, VOX)
    assert len(centres) == 0 and len(residuals) == 0
    # scattered points (no circle) have no axis that fits within a voxel
    assert symmetry_axis(rng.normal(size=(500, 3)) * 0.05, VOX)[2] > VOX


def test_a_mug_lying_on_its_side_gets_its_axis_and_its_closed_end():
    from hanging.revolution import closed_end
    rng = np.random.default_rng(3)
    lying = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])  # its axis along -y
    pts, is_handle, axis_true, _on_axis = _mug_cloud(rng, lying)
    r, th = 0.038 * np.sqrt(rng.random(60)), rng.uniform(0, 2 * np.pi, 60)
    base = np.c_[r * np.cos(th), r * np.sin(th), np.zeros(60)] @ lying.T + [0.3, -0.2, 0.7]
    cloud = np.r_[pts, base]
    origin, axis, residual = symmetry_axis(cloud, VOX)
    # the slices' centres lead the principal axis onto the true one (4 degrees off before)
    assert abs(axis @ axis_true) > 0.9995 and residual < VOX
    body = np.r_[pts[~is_handle], base]
    assert closed_end(body, origin, axis) * axis @ axis_true < 0  # the base is at local z 0
    # an open tube (no base seen) has no end to tell
    assert closed_end(pts[~is_handle], origin, axis) == 0.0



def _mug_on_a_rod(seed: int):
    """A tilted mug cloud with a rod (radius 8 mm, 16 cm long, seen from one side) through
    its handle and a knob at the rod's end, as a live mask of a mug on a coat-rack arm held
    them: (points, which are rod or knob, which are the wall, the mug's true axis)."""
    rng = np.random.default_rng(seed)
    c, s = np.cos(0.6), np.sin(0.6)
    tilt = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    pts, is_handle, axis_true, _on_axis = _mug_cloud(rng, tilt)
    t, th = rng.uniform(-0.04, 0.12, 700), rng.uniform(-1.6, 1.6, 700)
    rod = np.c_[0.055 + 0.008 * np.cos(th), t, 0.05 + 0.008 * np.sin(th)]
    u = rng.normal(size=(500, 3))
    knob = u / np.linalg.norm(u, axis=1, keepdims=True) * 0.025 + [0.055, 0.14, 0.05]
    extra = (np.r_[rod, knob] + rng.normal(0, 0.0007, (1200, 3))) @ tilt.T + [0.3, -0.2, 0.7]
    is_extra = np.r_[np.zeros(len(pts), bool), np.ones(1200, bool)]
    return np.r_[pts, extra], is_extra, np.r_[~is_handle, np.zeros(1200, bool)], axis_true


def test_a_rod_and_knob_in_the_mugs_cloud_spoil_the_plain_fit_not_the_bodys():
    for seed in range(3):
        cloud, is_extra, is_wall, axis_true = _mug_on_a_rod(seed)
        _o, axis, residual = symmetry_axis(cloud, VOX)
        assert residual > 2 * VOX or abs(axis @ axis_true) < np.cos(np.radians(10))  # the failure
        body, normals_axis = body_of_revolution(cloud, VOX)
        assert body[is_wall].mean() > 0.95 and body[is_extra].mean() < 0.05
        assert abs(normals_axis @ axis_true) > np.cos(np.radians(3))
        _o, axis, residual, used = body_axis_fit(cloud, VOX)
        assert np.array_equal(used, body)
        assert residual < 2 * VOX and abs(axis @ axis_true) > np.cos(np.radians(2))


def test_no_body_of_revolution_in_a_flat_patch_or_a_thin_rod():
    rng = np.random.default_rng(4)
    patch = np.c_[rng.uniform(0, 0.1, (800, 2)), rng.normal(0, 0.0005, 800)]
    assert body_of_revolution(patch, VOX) is None
    t, th = rng.uniform(0, 0.15, 800), rng.uniform(0, 2 * np.pi, 800)
    rod = np.c_[0.008 * np.cos(th), 0.008 * np.sin(th), t]  # a cylinder under min_radius_m
    assert body_of_revolution(rod, VOX) is None
    # and a cloud it finds none in keeps the plain fit
    assert body_axis_fit(patch, VOX)[2] == symmetry_axis(patch, VOX)[2]


def _beyond_wall_slice_by_slice(points, body, origin, axis, voxel_m, wall_percentile=90.0,
                                margin_voxels=1.0, unknown_beyond=True):
    """The rule of ``beyond_wall`` written out one slice at a time (how it was first built)."""
    hb, rb = radial(body, origin, axis)
    hp, rp = radial(points, origin, axis)
    step = 3 * voxel_m
    out = np.full(len(points), unknown_beyond)
    for lo in np.arange(hb.min(), hb.max() + step, step):
        in_body = (hb >= lo) & (hb < lo + step)
        if in_body.sum() < 4:
            continue
        outer = float(np.percentile(rb[in_body], wall_percentile))
        sel = (hp >= lo) & (hp < lo + step)
        out[sel] = rp[sel] > outer + margin_voxels * voxel_m
    return out


def test_beyond_wall_gives_the_slice_by_slice_answer_on_every_point():
    rng = np.random.default_rng(11)
    for k in range(20):
        pts, is_handle, _axis, _on = _mug_cloud(rng, np.eye(3))
        # sparse bodies leave slices under four points; points reach beyond the body's ends
        body = pts[~is_handle][rng.random((~is_handle).sum()) < (0.02 if k % 4 == 0 else 0.5)]
        probe = np.r_[pts, pts + rng.normal(0, 0.02, pts.shape)]
        origin, axis = np.array([0.3, -0.2, 0.7]) + rng.normal(0, 0.003, 3), np.array([0, 0, 1.0])
        for unknown in (True, False):
            want = _beyond_wall_slice_by_slice(probe, body, origin, axis, VOX, 75.0 + k,
                                               unknown_beyond=unknown)
            got = beyond_wall(probe, body, origin, axis, VOX, 75.0 + k, unknown_beyond=unknown)
            assert np.array_equal(got, want)


def test_group_percentiles_are_numpys_to_the_last_bit():
    from hanging.revolution import _group_percentile
    rng = np.random.default_rng(5)
    label = rng.integers(0, 40, 3000)
    label[label == 7] = 8  # group 7 empty
    values = rng.normal(size=3000)
    for q in (0.0, 10.0, 50.0, 90.0, 97.5, 100.0):
        got = _group_percentile(label, values, 41, q)
        want = [np.percentile(values[label == k], q) if (label == k).any() else np.nan
                for k in range(41)]
        assert np.array_equal(got, want, equal_nan=True)


def test_above_the_body_only_what_sticks_out_sideways_is_beyond_its_nearest_wall():
    # A body fitted without its rim (the part head marked the rim, and the fit leaves out
    # the marked points): the rim lies above the body's last slice, at the wall's radius
    rng = np.random.default_rng(2)
    th = rng.uniform(0, 2 * np.pi, 3000)
    body = np.c_[0.04 * np.cos(th), 0.04 * np.sin(th), rng.uniform(0, 0.08, 3000)]
    rim = np.c_[0.04 * np.cos(th[:200]), 0.04 * np.sin(th[:200]), np.full(200, 0.09)]
    above = np.c_[np.full(50, 0.065), np.zeros(50), np.linspace(0.085, 0.1, 50)]  # 2.5 cm out
    below = np.c_[np.zeros(20), np.full(20, 0.07), np.full(20, -0.01)]
    probe = np.r_[rim, above, below]
    origin, axis = np.zeros(3), np.array([0.0, 0.0, 1.0])
    old = beyond_wall(probe, body, origin, axis, VOX)
    assert old.all()  # every point off the body's slices counts, the rim too
    new = beyond_wall(probe, body, origin, axis, VOX, nearest_wall=True)
    assert not new[:200].any() and new[200:].all()
    # points within the body's slices get the same answer either way
    inside = np.c_[rng.uniform(-0.07, 0.07, (300, 2)), rng.uniform(0.01, 0.07, 300)]
    assert np.array_equal(beyond_wall(inside, body, origin, axis, VOX),
                          beyond_wall(inside, body, origin, axis, VOX, nearest_wall=True))

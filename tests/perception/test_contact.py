import numpy as np

from hanging.schema import CameraIntrinsics
from services.perception.contact import ContactParams, contact, erode, has_core

K = CameraIntrinsics(80, 60, 100.0, 100.0, 39.5, 29.5)  # 1 px = 1 cm at 1 m


def two_patches(b_cols: slice, b_depth: float = 1.0):
    depth = np.full((60, 80), 2.0, np.float32)  # a wall 1 m behind
    a = np.zeros((60, 80), bool)
    b = np.zeros((60, 80), bool)
    a[20:40, 20:40] = True
    b[20:40, b_cols] = True
    depth[a] = 1.0
    depth[b] = b_depth
    return a, b, depth


def test_touching_boxes_are_in_contact_and_masks_lie_at_the_seam():
    a, b, depth = two_patches(slice(40, 60))
    r = contact(a, b, depth, K)
    assert r.in_contact
    cols_a = np.nonzero(r.mask_a)[1]
    cols_b = np.nonzero(r.mask_b)[1]
    assert cols_a.min() >= 35 and cols_b.max() <= 44  # near the seam at column 40 only
    assert r.mask_a.sum() >= 20 and not (r.mask_a & ~a).any() and not (r.mask_b & ~b).any()


def test_separated_boxes_are_not_in_contact():
    a, b, depth = two_patches(slice(46, 66))  # 6 cm gap
    r = contact(a, b, depth, K)
    assert not r.in_contact
    assert r.points_a == 0 and not r.mask_a.any()


def test_adjacent_in_image_but_apart_in_depth_is_not_contact():
    a, b, depth = two_patches(slice(40, 60), b_depth=1.3)
    assert not contact(a, b, depth, K).in_contact


def test_one_pixel_mask_bleed_does_not_fake_contact():
    # b is 6 cm behind a; a's mask bleeds one pixel onto b's surface
    a, b, depth = two_patches(slice(40, 60), b_depth=1.06)
    a_noisy = a.copy()
    a_noisy[20:40, 40] = True
    b_noisy = b & ~a_noisy
    assert contact(a_noisy, b_noisy, depth, K, ContactParams(erode_px=0)).in_contact  # the trap
    assert not contact(a_noisy, b_noisy, depth, K).in_contact


def test_one_pixel_short_mask_keeps_contact():
    a, b, depth = two_patches(slice(40, 60))
    a_short = a.copy()
    a_short[:, 39] = False
    assert contact(a_short, b, depth, K).in_contact


def test_box_resting_on_oblique_floor_vs_lifted(caster):
    caster.width, caster.height, caster.f = 320, 240, 277.0  # 60 deg field of view
    pose = caster.look_at((0.0, -0.9, 0.7), (0.0, 0.0, 0.05))  # about 36 deg down
    for lift, expected in ((0.0, True), (0.04, False)):
        box = caster.Box(np.array([-0.06, -0.06, lift]), np.array([0.06, 0.06, lift + 0.12]))
        frame, labels = caster.render(pose, [box])
        r = contact(labels == 2, labels == 1, frame.depth, frame.intrinsics)
        assert r.in_contact is expected, (lift, r.points_a, r.points_b)
        if expected:
            rows = np.nonzero(r.mask_a)[0]
            box_rows = np.nonzero(labels == 2)[0]
            assert rows.min() > np.percentile(box_rows, 70)  # the box's contact pixels are at its bottom


def test_a_thin_bar_touching_a_box_is_in_contact_but_a_stray_pixel_is_not():
    """A hook 3 px wide touches along a seam 3 px long: after erosion only 1-2 of its pixels
    are near the box, fewer than min_points (4), so thin objects need fewer (>= 2)."""
    depth = np.full((60, 80), 2.0, np.float32)
    box = np.zeros((60, 80), bool)
    box[20:40, 20:40] = True
    bar = np.zeros((60, 80), bool)
    bar[29:32, 40:60] = True  # 3 px high, touching the box's right side
    depth[box | bar] = 1.0
    r = contact(box, bar, depth, K)
    assert r.in_contact and r.points_b < ContactParams().min_points
    assert not contact(box, bar, depth, K, ContactParams(thin_min_points=4)).in_contact
    # a wide object with as few near points as the bar still does not count
    wide = np.zeros((60, 80), bool)
    wide[20:40, 41:60] = True
    depth2 = np.full((60, 80), 2.0, np.float32)
    depth2[box] = 1.0
    depth2[wide] = 1.0
    depth2[20:40, 41:60] = 1.0
    depth2[20:29, 41:60] = 1.3  # only a 2-px band of the wide object is at the box's depth
    depth2[31:40, 41:60] = 1.3
    r2 = contact(box, wide, depth2, K)
    assert 0 < r2.points_b < ContactParams().min_points and not r2.in_contact


def test_a_bar_vanishing_behind_a_handle_close_behind_it_is_a_hidden_contact():
    """A hook through a handle: the bar disappears behind the handle 2.5 cm behind its front
    surface (beyond the visible-surface tolerance); 8 cm behind, it merely passes behind."""
    hidden = ContactParams(distance_m=0.005, occluded_gap_m=0.04)
    for step, expected in ((0.025, True), (0.08, False)):
        depth = np.full((60, 80), 2.0, np.float32)
        handle = np.zeros((60, 80), bool)
        bar = np.zeros((60, 80), bool)
        handle[20:40, 30:40] = True  # the handle, 1 m away
        bar[28:31, 10:30] = True  # the bar comes in from the left, 3 px thick...
        depth[handle] = 1.0
        depth[bar] = 1.0 + step  # ...and is behind the handle where they meet
        assert not contact(bar, handle, depth, K, ContactParams(distance_m=0.005)).in_contact
        r = contact(bar, handle, depth, K, hidden)
        assert r.in_contact == expected, step
        if expected:  # the masks lie along the silhouette where the bar vanishes
            assert np.nonzero(r.mask_a)[1].min() >= 24 and np.nonzero(r.mask_b)[1].max() <= 35
            assert not (r.mask_a & ~bar).any() and not (r.mask_b & ~handle).any()


def test_an_object_in_front_of_a_wall_is_not_a_hidden_contact():
    hidden = ContactParams(occluded_gap_m=0.04)
    a, b, depth = two_patches(slice(40, 60), b_depth=1.08)  # a mug 8 cm from the wall behind
    assert not contact(a, b, depth, K, hidden).in_contact


def test_one_preparation_per_object_serves_all_its_pairs():
    from services.perception.contact import contact_prepared, prepare
    a, b, depth = two_patches(slice(40, 60))
    c = np.zeros_like(a)
    c[45:55, 5:15] = True  # far from both, in the image and in 3D
    depth[c] = 1.0
    params = ContactParams(occluded_gap_m=0.05)
    prepared = {k: prepare(m, depth, K, params) for k, m in (("a", a), ("b", b), ("c", c))}
    masks = {"a": a, "b": b, "c": c}
    for x, y in (("a", "b"), ("a", "c"), ("b", "c")):
        once = contact_prepared(prepared[x], prepared[y], depth, K, params)
        fresh = contact(masks[x], masks[y], depth, K, params)
        assert once.in_contact == fresh.in_contact == ((x, y) == ("a", "b"))
        assert (once.mask_a == fresh.mask_a).all() and (once.mask_b == fresh.mask_b).all()


def test_cut_off_together_means_the_same_side_of_the_image_near_each_other():
    from services.perception.contact import cut_off_together
    h, w = 60, 80
    mug, table, wall = (np.zeros((h, w), bool) for _ in range(3))
    mug[40:, 30:40] = True  # cut off by the bottom edge
    table[50:, 45:80] = True  # ... beside it, 5 px away along that edge
    wall[:20, :] = True  # cut off by the top and both sides, not the bottom
    assert cut_off_together(mug, table, 2, 8)
    assert not cut_off_together(mug, table, 2, 4)  # farther apart along the edge than that
    assert not cut_off_together(mug, wall, 2, 8)  # different sides: seen apart
    inside = np.zeros((h, w), bool)
    inside[20:30, 20:30] = True
    assert not cut_off_together(inside, table, 2, 8)


def _mug_with_thin_handle():
    """A mug body 20 px square and a handle loop 1 px wide on its right; a 1-px hook rod
    runs into the loop from the right and touches it (all at 1 m, a wall 1 m behind)."""
    depth = np.full((60, 80), 2.0, np.float32)
    mug = np.zeros((60, 80), bool)
    mug[20:40, 20:40] = True
    mug[24, 40:46] = mug[34, 40:46] = True  # the loop's top and bottom
    mug[24:35, 46] = True  # ... and its far side
    hook = np.zeros((60, 80), bool)
    hook[29, 47:70] = True  # meets the loop's far side at column 46
    depth[mug | hook] = 1.0
    return mug, hook, depth


def test_erosion_keeps_thin_pieces_whole_but_not_the_jags_of_a_slanted_edge():
    mug, _, _ = _mug_with_thin_handle()
    assert not erode(mug, 1)[:, 40:].any()  # plain erosion removes the handle entirely
    kept = erode(mug, 1, keep_thin=True)
    assert (kept[:, 40:] == mug[:, 40:]).all()  # the handle, whole
    # a slanted edge: its 1-3 px jags are what the opening loses, and they go as before
    tri = np.tril(np.ones((30, 30), bool))
    assert (erode(tri, 1, keep_thin=True) == erode(tri, 1)).all()


def test_a_hook_touching_a_thin_handle_is_a_contact_only_if_thin_pieces_are_kept():
    mug, hook, depth = _mug_with_thin_handle()
    assert not contact(mug, hook, depth, K).in_contact  # eroded away: the miss seen live
    from services.perception.contact import prepare, contact_prepared
    p = ContactParams()
    a = prepare(mug, depth, K, p, keep_thin=True)
    b = prepare(hook, depth, K, p, keep_thin=True)
    r = contact_prepared(a, b, depth, K, p)
    assert r.in_contact and r.mask_a[:, 44:].any() and not r.mask_a[:, :40].any()
    # the same handle 10 cm in front of the rod: no contact, thin pieces or not
    depth2 = depth.copy()
    depth2[mug] = 0.9
    a2 = prepare(mug, depth2, K, p, keep_thin=True)
    b2 = prepare(hook, depth2, K, p, keep_thin=True)
    assert not contact_prepared(a2, b2, depth2, K, p).in_contact


def test_a_sliver_has_no_core_but_a_thin_solid_does():
    sliver = np.zeros((60, 80), bool)
    sliver[10:50, 30] = True
    sliver[10:12, 31] = True
    assert not has_core(sliver)
    bar = np.zeros((60, 80), bool)
    bar[10:50, 30:33] = True  # 3 px wide: one column of core
    assert has_core(bar)


def test_a_box_near_a_wall_seen_from_the_side_touches_it_only_if_it_lies_on_its_plane(caster):
    """At a grazing angle a wall's pixels are long, and so is the allowance of a point test:
    a box 25 mm off the wall read as touching it. Taken as a plane, the wall needs none."""
    from services.perception.contact import contact_prepared, prepare
    caster.width, caster.height, caster.f = 320, 240, 277.0
    params = ContactParams(distance_m=0.01)
    wall = caster.Box(np.array([-1.5, 0.30, 0.0]), np.array([1.5, 0.32, 1.5]), seed=1)
    pose = caster.look_at((1.2, -0.2, 0.6), (0.0, 0.25, 0.3))  # along the wall
    for gap, touching in ((0.0, True), (0.005, True), (0.025, False), (0.035, False)):
        box = caster.Box(np.array([-0.04, 0.22 - gap, 0.25]), np.array([0.04, 0.30 - gap, 0.37]), seed=2)
        frame, labels = caster.render(pose, [wall, box])
        a = prepare(labels == 3, frame.depth, frame.intrinsics, params)
        as_points = prepare(labels == 2, frame.depth, frame.intrinsics, params)
        as_plane = prepare(labels == 2, frame.depth, frame.intrinsics, params, planar=True)
        assert contact_prepared(a, as_points, frame.depth, frame.intrinsics, params).in_contact  # the trap
        r = contact_prepared(a, as_plane, frame.depth, frame.intrinsics, params)
        assert r.in_contact is touching, (gap, r.points_a)
        assert contact_prepared(as_plane, a, frame.depth, frame.intrinsics, params).in_contact is touching


def test_the_gap_allowed_off_a_plane_is_its_own(caster):
    """A fitted plane is exact, so what touches it is held to ``plane_distance_m``, not to
    the physical gap that sparse points of two curved objects need (``distance_m``)."""
    from services.perception.contact import contact_prepared, prepare
    caster.width, caster.height, caster.f = 320, 240, 277.0
    wall = caster.Box(np.array([-1.5, 0.30, 0.0]), np.array([1.5, 0.32, 1.5]), seed=1)
    pose = caster.look_at((1.2, -0.2, 0.6), (0.0, 0.25, 0.3))
    results = {}
    for gap in (0.0, 0.009):
        box = caster.Box(np.array([-0.04, 0.22 - gap, 0.25]), np.array([0.04, 0.30 - gap, 0.37]), seed=2)
        frame, labels = caster.render(pose, [wall, box])
        for plane_gap in (None, 0.003):
            params = ContactParams(distance_m=0.01, plane_distance_m=plane_gap)
            a = prepare(labels == 3, frame.depth, frame.intrinsics, params)
            w = prepare(labels == 2, frame.depth, frame.intrinsics, params, planar=True)
            results[gap, plane_gap] = contact_prepared(a, w, frame.depth, frame.intrinsics, params).in_contact
    assert results == {(0.0, None): True, (0.0, 0.003): True, (0.009, None): True, (0.009, 0.003): False}


def test_a_piece_of_an_object_read_as_wall_does_not_put_it_on_the_wall(caster):
    """A white mug before a white wall: the network calls the side of the mug wall. Those
    wall pixels are flat and touch the rest of the mug, but they lie 15 cm off the plane the
    wall's other pixels are on, so the mug does not touch the wall."""
    from services.perception.contact import contact_prepared, prepare
    caster.width, caster.height, caster.f = 320, 240, 277.0
    params = ContactParams(distance_m=0.01)
    wall = caster.Box(np.array([-1.5, 0.30, 0.0]), np.array([1.5, 0.32, 1.5]), seed=1)
    box = caster.Box(np.array([-0.04, 0.07, 0.25]), np.array([0.04, 0.15, 0.37]), seed=2)
    frame, labels = caster.render(caster.look_at((1.2, -0.2, 0.6), (0.0, 0.25, 0.3)), [wall, box])
    box_px = labels == 3
    cols = np.flatnonzero(box_px.any(axis=0))
    side = box_px & (np.arange(labels.shape[1]) < cols[len(cols) // 3])[None, :]
    a = prepare(box_px & ~side, frame.depth, frame.intrinsics, params)
    as_points = prepare((labels == 2) | side, frame.depth, frame.intrinsics, params)
    as_plane = prepare((labels == 2) | side, frame.depth, frame.intrinsics, params, planar=True)
    assert contact_prepared(a, as_points, frame.depth, frame.intrinsics, params).in_contact  # the trap
    assert not contact_prepared(a, as_plane, frame.depth, frame.intrinsics, params).in_contact
    assert not contact_prepared(as_plane, a, frame.depth, frame.intrinsics, params).in_contact


def test_a_box_touching_the_other_wall_of_a_corner_seen_as_one_wall_touches_it(caster):
    """Two walls meeting in a corner make one wall mask. The box touches the smaller one: the
    plane near it is square to the larger, and it is the one the box is tested against."""
    from services.perception.contact import contact_prepared, prepare
    caster.width, caster.height, caster.f = 320, 240, 277.0
    params = ContactParams(distance_m=0.01)
    side_wall = caster.Box(np.array([-1.5, 0.30, 0.0]), np.array([1.5, 0.32, 1.5]), seed=1)
    end_wall = caster.Box(np.array([-0.32, -1.0, 0.0]), np.array([-0.30, 0.30, 1.5]), seed=3)
    pose = caster.look_at((0.6, -0.6, 0.6), (-0.3, 0.05, 0.3))
    for gap, touching in ((0.0, True), (0.04, False)):
        box = caster.Box(np.array([-0.2, 0.22 - gap, 0.25]), np.array([-0.12, 0.30 - gap, 0.37]), seed=2)
        frame, labels = caster.render(pose, [side_wall, end_wall, box])
        assert (labels == 3).sum() > (labels == 2).sum()  # the end wall is most of the mask
        a = prepare(labels == 4, frame.depth, frame.intrinsics, params)
        walls = prepare((labels == 2) | (labels == 3), frame.depth, frame.intrinsics, params, planar=True)
        assert contact_prepared(a, walls, frame.depth, frame.intrinsics, params).in_contact is touching, gap


def test_a_thin_handle_piece_on_a_wall_does_not_put_the_mug_on_the_wall():
    """The network's mug mask runs onto the wall inside and around a hanging mug's handle:
    thin pieces of the mask that lie on the wall's plane, with the body 6 cm in front of it.
    Kept through the erosion for hooks, they do not count against a plane."""
    from services.perception.contact import contact_prepared, prepare
    mug, _, _ = _mug_with_thin_handle()
    depth = np.full(mug.shape, 1.06, np.float32)  # the wall, square to the camera
    depth[mug] = 1.0
    handle = mug.copy()
    handle[:, :40] = False
    depth[handle] = 1.06  # the handle's pixels are the wall behind it
    p = ContactParams()
    a = prepare(mug, depth, K, p, keep_thin=True)
    as_points = prepare(~mug, depth, K, p)
    assert contact_prepared(a, as_points, depth, K, p).in_contact  # thin pieces do count here
    wall = prepare(~mug, depth, K, p, planar=True)
    assert not contact_prepared(a, wall, depth, K, p).in_contact
    assert not contact_prepared(wall, a, depth, K, p).in_contact


def test_a_mug_against_a_wall_seen_along_it_touches_it_and_one_15mm_off_does_not(caster):
    """An upright cylinder (a mug's body) seen along a wall, from its near side and its far
    side. The erosion takes the pixel at its silhouette, the one nearest the wall, so the
    pixel's whole footprint is its allowance (measured only along the wall's normal, the two
    near-side views read apart at no gap)."""
    from services.perception.contact import contact_prepared, prepare
    caster.width, caster.height, caster.f = 320, 240, 277.0
    params = ContactParams(distance_m=0.01, plane_distance_m=0.005)
    wall = caster.Box(np.array([-1.5, 0.30, 0.0]), np.array([1.5, 0.32, 1.5]), seed=1)
    for eye in ((1.0, -0.1, 0.5), (1.2, -0.2, 0.6), (1.0, 0.1, 0.5), (0.6, -0.6, 0.6)):
        pose = caster.look_at(eye, (0.0, 0.26, 0.3))
        for gap, touching in ((0.0, True), (0.015, False)):
            mug = caster.Cylinder(np.array([0.0, 0.30 - 0.04 - gap]), 0.04, 0.25, 0.35, seed=2)
            frame, labels = caster.render(pose, [wall, mug])
            a = prepare(labels == 3, frame.depth, frame.intrinsics, params)
            w = prepare(labels == 2, frame.depth, frame.intrinsics, params, planar=True)
            r = contact_prepared(a, w, frame.depth, frame.intrinsics, params)
            assert r.in_contact is touching, (eye, gap)


def test_the_wall_seen_through_a_handle_does_not_put_the_mug_on_the_wall():
    """The network calls the wall inside a hanging mug's handle mug. Those pixels lie on the
    wall's plane, next to wall pixels just outside the handle, with the mug 6 cm in front of
    the wall; seen through the handle, they do not count against the plane."""
    from services.perception.contact import contact_prepared, prepare
    depth = np.full((60, 80), 1.06, np.float32)  # the wall, square to the camera
    mug = np.zeros(depth.shape, bool)
    mug[20:40, 20:40] = True  # the body
    mug[22:38, 40:48] = True  # the handle's loop, 2-3 px thick ...
    depth[mug] = 1.0
    hole = np.zeros(depth.shape, bool)
    hole[25:35, 40:46] = True  # ... round the wall seen through it, labelled mug
    depth[hole] = 1.06
    wall = ~mug
    for jump, touching in ((0.0, True), (0.03, False)):
        p = ContactParams(plane_seen_through_m=jump)
        a = prepare(mug, depth, K, p, keep_thin=True)
        w = prepare(wall, depth, K, p, planar=True)
        assert contact_prepared(a, w, depth, K, p).in_contact is touching, jump
        assert contact_prepared(w, a, depth, K, p).in_contact is touching, jump

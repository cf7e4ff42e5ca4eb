"""One connected piece that is two objects at different depths is split; one object is not."""

import numpy as np

from hanging.schema import CameraIntrinsics
from services.perception.depth_split import split_at_depth_jumps
from services.perception.segmentation import Segment

K = CameraIntrinsics(80, 60, 100.0, 100.0, 39.5, 29.5)  # 1 px = 1 cm at 1 m


def seg(mask, name="Mug"):
    return Segment(name, mask, int(mask.sum()))


def split(segs, depth):
    return split_at_depth_jumps(segs, depth, K, ("Mug",), jump_m=0.03, rejoin_m=0.015, min_area=20,
                                object_px=60)


def test_a_mug_behind_another_is_split_off_and_every_pixel_kept():
    depth = np.full((60, 80), 2.0, np.float32)
    front = np.zeros((60, 80), bool)
    front[20:40, 20:35] = True
    back = np.zeros((60, 80), bool)
    back[15:35, 30:50] = True
    depth[back] = 1.10
    depth[front] = 1.00  # 10 cm in front, overlapping it in the picture
    both = front | back
    out = split([seg(both)], depth)
    assert len(out) == 2
    assert np.array_equal(np.logical_or.reduce([s.mask for s in out]), both)
    near = max(out, key=lambda s: (s.mask & front).sum())
    assert (near.mask == front).mean() > 0.99  # the far side's edge pixels go to the far mug
    assert sum(s.area for s in out) == both.sum()


def test_one_mug_with_a_handle_in_front_of_its_body_stays_one():
    depth = np.full((60, 80), 2.0, np.float32)
    body = np.zeros((60, 80), bool)
    body[15:45, 25:45] = True
    depth[body] = 1.05
    # a handle loop 3 cm in front of the body, joined to it at both ends by a slope
    loop = np.zeros((60, 80), bool)
    loop[20:40, 30:33] = loop[20:40, 38:41] = loop[20:23, 30:41] = loop[37:40, 30:41] = True
    depth[loop] = 1.02
    for r in (20, 21, 22, 37, 38, 39):  # roots: the handle meets the body without a jump
        depth[r, 28:30] = 1.035
    out = split([seg(body)], depth)
    assert len(out) == 1 and np.array_equal(out[0].mask, body)


def test_other_classes_and_touching_objects_are_left_alone():
    depth = np.full((60, 80), 1.0, np.float32)
    m = np.zeros((60, 80), bool)
    m[10:30, 10:50] = True
    depth[10:30, 30:50] = 1.2  # a jump, but a table is not split
    assert split([seg(m, "Table")], depth)[0].mask is m
    depth[10:30, 30:50] = 1.01  # two mugs touching: no jump, one piece
    assert len(split([seg(m)], depth)) == 1


def test_a_small_piece_apart_in_depth_stays_with_its_neighbour():
    """A few pixels of wall the network called mug, behind the mug: not an object."""
    depth = np.full((60, 80), 2.0, np.float32)
    m = np.zeros((60, 80), bool)
    m[20:40, 20:40] = True
    depth[m] = 1.0
    m[20:25, 40:47] = True  # 35 px of wall, 1 m behind
    out = split([seg(m)], depth)
    assert len(out) == 1 and np.array_equal(out[0].mask, m)


def test_a_small_piece_far_behind_is_left_out_but_a_near_one_stays():
    """The tip of a hook 30 cm behind another, touching it in the picture: no part of it. A
    small piece within ``drop_m`` (a bit of the object past its own edge) still is."""
    depth = np.full((60, 80), 2.0, np.float32)
    m = np.zeros((60, 80), bool)
    m[20:40, 20:40] = True
    depth[m] = 1.0
    tip = np.zeros_like(m)
    tip[20:25, 40:47] = True  # 35 px, 30 cm behind
    depth[tip] = 1.3
    out = split_at_depth_jumps([seg(m | tip)], depth, K, ("Mug",), jump_m=0.03, rejoin_m=0.015,
                               min_area=20, object_px=120, drop_m=0.1)
    assert len(out) == 1 and np.array_equal(out[0].mask, m)
    depth[tip] = 1.05  # 5 cm behind: kept with its neighbour
    out = split_at_depth_jumps([seg(m | tip)], depth, K, ("Mug",), jump_m=0.03, rejoin_m=0.015,
                               min_area=20, object_px=120, drop_m=0.1)
    assert len(out) == 1 and np.array_equal(out[0].mask, m | tip)


def test_crumbs_of_wall_far_behind_a_mug_are_left_out_of_it_and_near_ones_kept():
    depth = np.full((60, 80), 1.4, np.float32)  # the wall, 40 cm behind the mug
    mug = np.zeros((60, 80), bool)
    mug[20:40, 20:35] = True
    depth[mug] = 1.0
    crumb_far, crumb_near = np.zeros((60, 80), bool), np.zeros((60, 80), bool)
    crumb_far[25:28, 35:37] = True  # 6 px of wall the network called mug, beside its edge
    crumb_near[32:35, 35:37] = True  # 6 px of a hook tip seen end-on, 12 cm nearer
    depth[crumb_near] = 0.88
    labelled = mug | crumb_far | crumb_near
    out = split_at_depth_jumps([seg(labelled)], depth, K, ("Mug",), jump_m=0.03, rejoin_m=0.015,
                               min_area=20, object_px=60, drop_m=0.1, crumb_drop_m=0.2)
    assert len(out) == 1 and np.array_equal(out[0].mask, mug | crumb_near)
    # with no limit (the default) every pixel stays, as before
    (kept,) = split([seg(labelled)], depth)
    assert np.array_equal(kept.mask, labelled)


def _components_by_union_find(mask, depth, jump_m):
    """The rule itself, pixel by pixel: 8-neighbours in ``mask`` whose depths differ by at most
    ``jump_m`` are one component (labels numbered in raster order of first pixels)."""
    h, w = mask.shape
    parent = {p: p for p in zip(*np.nonzero(mask))}

    def root(p):
        while parent[p] != p:
            p = parent[p]
        return p

    for (y, x) in list(parent):
        for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
            q = (y + dy, x + dx)
            if q in parent and abs(float(depth[y, x]) - float(depth[q])) <= jump_m:
                parent[root(q)] = root((y, x))
    labels, number = np.zeros((h, w), np.int32), {}
    for p in sorted(parent):
        labels[p] = number.setdefault(root(p), len(number) + 1)
    return len(number), labels


def test_depth_components_link_exactly_the_neighbours_within_the_jump():
    from services.perception.depth_split import depth_components

    rng = np.random.default_rng(3)
    for _ in range(60):
        h, w = rng.integers(1, 30, 2)
        mask = rng.random((h, w)) < rng.uniform(0.2, 1.0)
        # depths on a few levels 5 cm apart, with millimetre noise: jumps and no-jumps
        depth = (0.5 + rng.integers(0, 4, (h, w)) * 0.05 + rng.normal(0, 0.003, (h, w))).astype(np.float32)
        n, labels = depth_components(mask, depth, 0.02)
        n_ref, labels_ref = _components_by_union_find(mask, depth, 0.02)
        assert n == n_ref
        assert np.array_equal(labels, labels_ref)


def test_a_read_only_depth_as_wide_as_the_frame_is_split_too():
    """A frame's depth decoded from the bus is read-only, and a segment as wide as the frame
    (a table filling the view) crops it without a copy: OpenCV's flood fill refused it, and
    live runs dropped those frames ("floodFill ... readonly")."""
    depth = np.full((60, 80), 1.0, np.float32)
    depth[:, 40:] = 1.4  # two mugs' worth of surface, 40 cm apart, across the whole frame
    depth.setflags(write=False)
    out = split([seg(np.ones((60, 80), bool))], depth)
    assert sorted(p.area for p in out) == [2400, 2400]

"""Pieces of one object cut apart in the image by something in front are joined in 3D."""

import numpy as np

from hanging.schema import CameraIntrinsics
from services.perception.fragments import merge_fragments
from services.perception.segmentation import Segment

K = CameraIntrinsics(80, 60, 100.0, 100.0, 39.5, 29.5)  # 1 px = 1 cm at 1 m


def piece(cols, name="Hook"):
    m = np.zeros((60, 80), bool)
    m[28:32, cols[0]:cols[1]] = True
    return Segment(name, m, int(m.sum()))


def test_pieces_hidden_apart_by_a_handle_are_one_hook_and_far_pieces_stay_apart():
    depth = np.full((60, 80), 1.0, np.float32)  # the bar 1 m away; 1 px = 1 cm
    left, right = piece((10, 30)), piece((31, 50))  # 1 px (1 cm) hidden between them
    far = piece((55, 70))  # 5 cm further along the bar
    out = merge_fragments([left, right, far], depth, K, ("Hook",), gap_m=0.02)
    assert sorted(s.area for s in out) == [60, 156]
    assert any((s.mask == (left.mask | right.mask)).all() for s in out)


def test_a_depth_jump_keeps_pieces_apart_and_other_classes_are_left_alone():
    depth = np.full((60, 80), 1.0, np.float32)
    depth[:, 31:] = 1.3  # the right piece is 30 cm behind
    hooks = [piece((10, 30)), piece((31, 50))]
    mugs = [piece((10, 30), "Mug"), piece((31, 50), "Mug")]
    assert len(merge_fragments(hooks, depth, K, ("Hook",), 0.02)) == 2
    depth[:] = 1.0
    assert len(merge_fragments(mugs, depth, K, ("Hook",), 0.02)) == 2


def test_pieces_hidden_apart_by_a_mug_in_front_are_joined_but_not_across_the_wall():
    depth = np.full((60, 80), 1.0, np.float32)  # the bar 1 m away; 1 px = 1 cm
    base, tip = piece((10, 30)), piece((38, 50))  # 8 cm of bar hidden between them
    depth[20:40, 30:38] = 0.9  # by a mug body 10 cm nearer the camera
    out = merge_fragments([base, tip], depth, K, ("Hook",), gap_m=0.02, bridge_m=0.15)
    assert len(out) == 1 and out[0].area == base.area + tip.area
    assert len(merge_fragments([base, tip], depth, K, ("Hook",), 0.02)) == 2  # no bridging asked
    depth[20:40, 30:38] = 1.2  # what lies between is farther (the wall): two hooks
    assert len(merge_fragments([base, tip], depth, K, ("Hook",), 0.02, 0.15)) == 2
    depth[20:40, 30:38] = 0.9
    far_tip = piece((60, 75))  # 30 cm away: too far even with a nearer thing between
    depth[20:40, 30:60] = 0.9
    assert len(merge_fragments([base, far_tip], depth, K, ("Hook",), 0.02, 0.15)) == 2

"""A "mug" lying on the wall's plane is a patch of the wall; a mug touching the wall is a mug."""

import numpy as np

from hanging.schema import CameraIntrinsics
from services.perception.segmentation import Segment
from services.perception.stuff_patches import reclaim_stuff_patches

K = CameraIntrinsics(80, 60, 100.0, 100.0, 39.5, 29.5)  # 1 px = 1 cm at 1 m


def seg(name, rows, cols):
    m = np.zeros((60, 80), bool)
    m[rows[0]:rows[1], cols[0]:cols[1]] = True
    return Segment(name, m, int(m.sum()))


def test_a_patch_on_the_walls_plane_goes_back_to_the_wall_and_a_round_mug_stays():
    depth = np.full((60, 80), 1.0, np.float32)  # a wall 1 m away, head-on
    wall = seg("Wall", (0, 60), (0, 80))
    patch = seg("Mug", (5, 15), (5, 15))  # on the wall: same depth
    mug = seg("Mug", (30, 46), (40, 56))  # a cylinder of radius 8 cm touching the wall
    x = np.arange(40, 56) - 47.5
    depth[30:46, 40:56] = 1.0 - np.sqrt(np.clip(64.0 - x ** 2, 0, None)) / 100.0
    wall = Segment("Wall", wall.mask & ~patch.mask & ~mug.mask, 0)
    out = reclaim_stuff_patches([wall, patch, mug], depth, K, ("Mug",))
    names = [s.class_name for s in out]
    assert names == ["Wall", "Mug"]
    back = out[0]
    assert back.mask[patch.mask].all() and back.area == int(back.mask.sum())
    assert (out[1].mask == mug.mask).all()


def test_nothing_changes_without_a_flat_wall_or_for_other_classes():
    depth = np.full((60, 80), 1.0, np.float32)
    patch = seg("Mug", (5, 15), (5, 15))
    hook = seg("Hook", (20, 30), (5, 15))  # a hook's plate lies on the wall: it stays a hook
    wall = Segment("Wall", ~(patch.mask | hook.mask), 0)
    assert [s.class_name for s in reclaim_stuff_patches([patch, hook], depth, K, ("Mug",))] == \
        ["Mug", "Hook"]
    out = reclaim_stuff_patches([wall, patch, hook], depth, K, ("Mug",))
    assert [s.class_name for s in out] == ["Wall", "Hook"]
    rough = depth + np.random.default_rng(0).uniform(0, 0.2, depth.shape).astype(np.float32)
    assert len(reclaim_stuff_patches([wall, patch], rough, K, ("Mug",))) == 2  # no plane
    assert len(reclaim_stuff_patches([wall, patch], depth, K, ())) == 2  # off

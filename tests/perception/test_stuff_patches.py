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


def test_a_mug_on_the_floor_seen_from_above_stays_a_mug_though_its_bottom_lies_on_the_floor():
    """Seen down its axis a mug shows mostly its inside bottom, on the floor's plane, but its
    rim stands 10 cm over it: more of its points than ``off_share`` lie ``off_m`` off the
    plane, so it is no patch of the floor; with that test off (share 1) it went back."""
    depth = np.full((60, 80), 1.0, np.float32)  # the floor 1 m below the camera
    floor = seg("Floor", (0, 60), (0, 80))
    mug = seg("Mug", (20, 40), (30, 50))
    depth[20:40, 30:50] = 0.995  # the inside bottom, 5 mm above the floor
    depth[20:23, 30:50] = depth[37:40, 30:50] = 0.9  # the rim 10 cm above it: 30 % of the mug
    floor = Segment("Floor", floor.mask & ~mug.mask, 0)
    assert [s.class_name for s in reclaim_stuff_patches([floor, mug], depth, K, ("Mug",))] == \
        ["Floor", "Mug"]
    out = reclaim_stuff_patches([floor, mug], depth, K, ("Mug",), off_share=1.0)
    assert [s.class_name for s in out] == ["Floor"]


def test_the_share_off_the_plane_is_checked():
    import pytest

    from services.perception.config import PerceptionConfig
    with pytest.raises(ValueError, match="stuff_patch_off_m"):
        PerceptionConfig(stuff_patch_off_m=0.005)
    with pytest.raises(ValueError, match="stuff_patch_off_share"):
        PerceptionConfig(stuff_patch_off_share=1.5)

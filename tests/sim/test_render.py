"""Rendering: metric depth, instance masks that match object ids, handle part masks."""

from pathlib import Path

import numpy as np
import pytest
from hanging.schema import Action, Pose

from services.sim import poses
from services.sim.core import GRIPPER_ID, SimWorld
from services.sim.scene import (
    CameraSpec,
    GeometrySpec,
    ObjectSpec,
    RobotSpec,
    Scene,
    load_scene,
    random_scene,
)

pytestmark = pytest.mark.render
SCENES = Path(__file__).resolve().parents[2] / "services" / "sim" / "scenes"


@pytest.fixture(scope="module")
def hook_wall(needs_render):
    world = SimWorld(load_scene(SCENES / "hook_wall.json"), render=True)
    world.settle(0.5)
    return world


def _back_project(frame) -> np.ndarray:
    """World points of every pixel (H, W, 3), from depth, intrinsics and the OpenCV camera pose."""
    k = frame.intrinsics
    v, u = np.mgrid[0 : k.height, 0 : k.width]
    z = frame.depth
    cam = np.stack([(u + 0.5 - k.cx) * z / k.fx, (v + 0.5 - k.cy) * z / k.fy, z], axis=-1)
    return poses.transform_points(frame.camera_pose, cam.reshape(-1, 3)).reshape(
        k.height, k.width, 3
    )


def test_depth_matches_distance_to_wall(needs_render):
    wall = ObjectSpec(
        "wall_1", "Wall", GeometrySpec("box", {"size": [0.1, 6.0, 4.0]}), Pose((2.05, 0.0, 2.0))
    )
    camera = CameraSpec(pose=poses.look_at((0.0, 0.3, 1.2), (1.0, 0.3, 1.2)))
    world = SimWorld(
        Scene(
            "depth_test",
            (wall,),
            robot=RobotSpec(gripper_pose=Pose((0.0, 3.0, 0.2)), cameras=(camera,)),
        )
    )
    frame, gt = world.render()
    assert frame.rgb.shape == (240, 320, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (240, 320) and frame.depth.dtype == np.float32
    on_wall = gt.instance == gt.object_ids.index("wall_1") + 1
    assert on_wall.mean() > 0.5
    # a wall facing the camera is at one depth along the optical axis: 2.0 m
    assert np.abs(frame.depth[on_wall] - 2.0).max() < 0.01
    assert abs(frame.depth[120, 160] - 2.0) < 0.01
    k = frame.intrinsics
    assert (k.width, k.height, k.cx, k.cy) == (320, 240, 160.0, 120.0)
    assert k.fy == pytest.approx(120 / np.tan(np.radians(30)), rel=1e-4)


def test_instance_masks_match_object_ids(hook_wall):
    frame, gt = hook_wall.render()
    present = set(np.unique(gt.instance)) - {0}
    assert len(gt.object_ids) == len(gt.object_classes) == len(gt.object_poses)
    # the mugs hanging in the scene, for evaluation (a hook through the handle's opening)
    assert gt.hooked == hook_wall.hooked_mugs() and gt.hooked
    names = {gt.object_ids[i - 1] for i in present}
    assert {
        "wall_1",
        "hook_1",
        "mug_1",
        "mug_2",
        "mug_3",
        "mug_4",
        "mug_5",
        "table_1",
        "floor",
    } <= names
    points = _back_project(frame)
    for i in present:
        obj_id = gt.object_ids[i - 1]
        pix = points[(gt.instance == i) & (frame.depth > 0)]
        if obj_id == "floor":
            assert np.abs(pix[:, 2]).max() < 0.02
            continue
        if obj_id == GRIPPER_ID:
            continue
        world_pts = hook_wall._world_points(obj_id)
        lo, hi = world_pts.min(axis=0) - 0.01, world_pts.max(axis=0) + 0.01
        inside = np.all((pix >= lo) & (pix <= hi), axis=1).mean()
        assert inside > 0.98, f"{obj_id}: only {inside:.0%} of its pixels lie in its bounding box"


def test_part_mask_is_mug_handle_pixels(hook_wall):
    frame, gt = hook_wall.render()
    handle = gt.part == 1
    assert handle.sum() > 30
    owners = {gt.object_classes[i - 1] for i in np.unique(gt.instance[handle]) if i}
    assert owners == {"Mug"}
    mug_pixels = np.isin(
        gt.instance, [i + 1 for i, c in enumerate(gt.object_classes) if c == "Mug"]
    )
    assert handle.sum() < 0.5 * mug_pixels.sum()


def test_lockstep_frames_are_reproducible_and_640x480_works(needs_render):
    def run(seed):
        world = SimWorld(random_scene(seed, resolution=(640, 480)))
        world.apply(Action("r", "reset", params=(("seed", seed),)))
        world.apply(Action("p", "push", "mug_3", params=(("vx", 0.3),)))
        world.step(100)
        return world.render()

    (fa, ga), (fb, gb) = run(11), run(11)
    assert fa.rgb.shape == (480, 640, 3) and fa.depth.shape == (480, 640)
    assert np.array_equal(fa.rgb, fb.rgb) and np.array_equal(fa.depth, fb.depth)
    assert np.array_equal(ga.instance, gb.instance) and ga.object_poses == gb.object_poses
    assert fa.stamp == pytest.approx(0.2)


def test_camera_moves_and_looks_at(hook_wall):
    before = hook_wall.camera_pose()
    r = hook_wall.apply(Action("a", "look_at", "mug_5"))
    assert r.ok, r.reason
    frame, gt = hook_wall.render()
    k = frame.intrinsics
    mug = gt.object_ids.index("mug_5") + 1
    assert gt.instance[int(k.cy), int(k.cx)] == mug  # the object is now in the image centre
    r = hook_wall.apply(Action("b", "move_camera", pose=before))
    assert r.ok and hook_wall.camera_pose() == before

"""The robot's own gripper in a frame: the pixels whose 3D point lies inside its known shape.

Perception is told where the gripper was when a frame was taken (``Frame.gripper_pose``:
proprioception, like the camera's own pose) and what shape it is
(``RobotDescription.gripper_size``: a box centred on that pose). The pixels whose
back-projected point lies in that box, grown by a margin, are the gripper's whatever the
network says, and no other pixel is the gripper's (``SegModel.predict``: there the network's
next choice stands). This is the self filter of robot perception: MoveIt's robot_self_filter removes
the robot's own body from point clouds the same way, with its URDF. Nothing about the world
is told: only where the robot's own body is.

Why: the network labels a gripper that holds a mug as Mug. The box on the mug's rim then sticks
out of the "mug" like a handle. In one demo run (full105), 13 % of the part pixels reported off
hooks lay on such a gripper.
"""

from __future__ import annotations

import numpy as np

from hanging.schema import CameraIntrinsics, Pose

from .geometry import backproject, pose_to_matrix


def self_mask(depth: np.ndarray, intrinsics: CameraIntrinsics, camera_pose: Pose,
              gripper_pose: Pose, size: tuple[float, float, float],
              margin_m: float = 0.004) -> np.ndarray:
    """(H, W) bool: pixels with a depth return whose point lies in the gripper's box (``size``
    in metres, centred on ``gripper_pose``, grown by ``margin_m`` on every side)."""
    h, w = depth.shape
    out = np.zeros((h, w), bool)
    half = np.asarray(size, float) / 2.0 + margin_m
    # camera frame -> gripper frame
    to_gripper = np.linalg.inv(pose_to_matrix(gripper_pose)) @ pose_to_matrix(camera_pose)
    v0, v1, u0, u1 = _image_box(half, to_gripper, intrinsics, h, w)
    if v0 >= v1 or u0 >= u1:
        return out
    z = depth[v0:v1, u0:u1].astype(np.float64)
    us, vs = np.meshgrid(np.arange(u0, u1, dtype=np.float64), np.arange(v0, v1, dtype=np.float64))
    cam = backproject(us, vs, z, intrinsics)
    local = cam @ to_gripper[:3, :3].T + to_gripper[:3, 3]
    out[v0:v1, u0:u1] = (z > 0) & np.all(np.abs(local) <= half, axis=-1)
    return out


def _image_box(half: np.ndarray, to_gripper: np.ndarray, k: CameraIntrinsics,
               h: int, w: int) -> tuple[int, int, int, int]:
    """Rows v0:v1 and columns u0:u1 of the image the box can cover: its corners projected
    (the whole image if a corner is at or behind the camera)."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    to_camera = np.linalg.inv(to_gripper)
    corners = (signs * half) @ to_camera[:3, :3].T + to_camera[:3, 3]
    if np.any(corners[:, 2] <= 1e-3):
        return 0, h, 0, w
    us = k.fx * corners[:, 0] / corners[:, 2] + k.cx
    vs = k.fy * corners[:, 1] / corners[:, 2] + k.cy
    u0, u1 = int(np.clip(np.floor(us.min()) - 1, 0, w)), int(np.clip(np.ceil(us.max()) + 2, 0, w))
    v0, v1 = int(np.clip(np.floor(vs.min()) - 1, 0, h)), int(np.clip(np.ceil(vs.max()) + 2, 0, h))
    return v0, v1, u0, u1

"""Back-projection of depth pixels to 3D points, in the camera frame and in the world frame.

Conventions are those of ``hanging.schema``: OpenCV optical camera axes (x right, y down,
z forward), ``depth`` is the z-distance in metres (0 = no return), camera poses are
camera-to-world with wxyz quaternions.
"""

from __future__ import annotations

import numpy as np

from hanging.schema import CameraIntrinsics, Pose


def evenly(items: np.ndarray, most: int) -> np.ndarray:
    """At most ``most`` of ``items``, evenly spaced in their order: deterministic, and spread
    over the whole set (a raster-order pixel list keeps its extent)."""
    if len(items) <= most:
        return items
    return items[np.linspace(0, len(items) - 1, most).astype(np.int64)]


def quat_wxyz_to_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    w, x, y, z = q
    n = w * w + x * x + y * y + z * z
    if n < 1e-12:
        raise ValueError(f"quaternion {q} has zero norm")
    s = 2.0 / n
    return np.array(
        [
            [1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
            [s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)],
            [s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)],
        ]
    )


def pose_to_matrix(pose: Pose) -> np.ndarray:
    """4x4 homogeneous transform of a Pose."""
    m = np.eye(4)
    m[:3, :3] = quat_wxyz_to_matrix(pose.orientation)
    m[:3, 3] = pose.position
    return m


def backproject(
    us: np.ndarray, vs: np.ndarray, depths: np.ndarray, intr: CameraIntrinsics
) -> np.ndarray:
    """Pixel coordinates (u = column, v = row, may be sub-pixel) and depths -> (N, 3) camera points."""
    x = (np.asarray(us, dtype=np.float64) - intr.cx) * depths / intr.fx
    y = (np.asarray(vs, dtype=np.float64) - intr.cy) * depths / intr.fy
    return np.stack([x, y, np.asarray(depths, dtype=np.float64)], axis=-1)


def camera_to_world(points_cam: np.ndarray, camera_pose: Pose) -> np.ndarray:
    m = pose_to_matrix(camera_pose)
    return points_cam @ m[:3, :3].T + m[:3, 3]


def mask_points(
    mask: np.ndarray, depth: np.ndarray, intr: CameraIntrinsics, most: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points of the mask pixels that have a depth return (at most ``most`` of
    them, spread evenly, chosen before back-projection).

    Returns ``(points (N, 3), flat pixel indices (N,))`` so callers can map points back to pixels.
    """
    flat = np.flatnonzero(mask.ravel() & (depth.ravel() > 0))
    if most is not None:
        flat = evenly(flat, most)
    vs, us = np.divmod(flat, mask.shape[1])
    return backproject(us, vs, depth.ravel()[flat], intr), flat


def world_to_pixel(point: np.ndarray, camera_pose: Pose, intr: CameraIntrinsics) -> tuple[float, float, float]:
    """A world point -> (u, v, z) in the camera (z <= 0: behind it)."""
    m = pose_to_matrix(camera_pose)
    cam = m[:3, :3].T @ (np.asarray(point, np.float64) - m[:3, 3])
    z = float(cam[2])
    if z <= 1e-6:
        return 0.0, 0.0, z
    return intr.fx * cam[0] / z + intr.cx, intr.fy * cam[1] / z + intr.cy, z


def in_view(point: np.ndarray, camera_pose: Pose, intr: CameraIntrinsics, depth: np.ndarray,
            margin_px: int = 4, occluder_m: float = 0.05) -> bool:
    """Whether a world point should be seen in this frame: in front of the camera, inside the
    image (by ``margin_px``), and not behind a surface nearer by more than ``occluder_m``.
    A pixel with no depth return counts as not seen (nothing can be said there)."""
    u, v, z = world_to_pixel(point, camera_pose, intr)
    h, w = depth.shape
    if z <= 0.05 or not (margin_px <= u < w - margin_px and margin_px <= v < h - margin_px):
        return False
    d = float(depth[int(v), int(u)])
    return d > 0 and d >= z - occluder_m

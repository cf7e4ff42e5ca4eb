"""Surface normals from a depth image, and the axis a body of revolution's normals give.

Both perception (which part of a mug sticks out of its body) and the pose solver (which side
of a thin thing is its top) need the normals of what one view sees. The depth image already
holds each pixel's neighbours, so they come from central differences of back-projected
pixels (0.9 ms for a mug of 3 100 pixels, its axes included), not from a nearest-neighbour
search over a cloud.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .pixels import mask_pixels
from .schema import CameraIntrinsics, Pose


def facing_normals(depth: np.ndarray, intrinsics: CameraIntrinsics, camera_pose: Pose,
                   mask: np.ndarray, same_surface_m: float = 0.01) -> np.ndarray:
    """Unit world-frame normals (N, 3) of ``mask``'s pixels that have depth, in raster order,
    each turned to face the camera: a seen surface faces its camera. NaN where a 4-neighbour
    lies off the surface (a depth jump of ``same_surface_m`` or more, at an edge), has no
    depth, or is off the image."""
    depth = np.asarray(depth, dtype=np.float64)
    h, w = depth.shape
    k = intrinsics
    w_, x, y, z = camera_pose.orientation
    rot = Rotation.from_quat([x, y, z, w_]).as_matrix()
    eye = np.asarray(camera_pose.position, dtype=np.float64)

    def world(v, u):  # the back-projection of pixels (v, u)
        d = depth[v, u]
        cam = np.stack([(u - k.cx) / k.fx * d, (v - k.cy) / k.fy * d, d], axis=1)
        return cam @ rot.T + eye

    v, u = mask_pixels(mask & (depth > 0) & np.isfinite(depth))
    out = np.full((len(v), 3), np.nan)
    inner = (u > 0) & (u < w - 1) & (v > 0) & (v < h - 1)
    v, u, idx = v[inner], u[inner], np.nonzero(inner)[0]
    d0 = depth[v, u]
    near = np.ones(len(v), dtype=bool)
    for dv, du in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        dn = depth[v + dv, u + du]
        near &= np.isfinite(dn) & (dn > 0) & (np.abs(dn - d0) < same_surface_m)
    v, u, idx = v[near], u[near], idx[near]
    n = np.cross(world(v, u + 1) - world(v, u - 1), world(v + 1, u) - world(v - 1, u))
    length = np.linalg.norm(n, axis=1)
    ok = length > 0
    n = n[ok] / length[ok, None]
    towards = eye - world(v[ok], u[ok])
    n[np.einsum("ij,ij->i", n, towards) < 0] *= -1
    out[idx[ok]] = n
    return out


def normals_axes(normals: np.ndarray, min_normals: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """The direction the ``normals`` (N, 3; NaN rows skipped) are most nearly square to, and
    the one they most nearly lie along: the least and the largest eigenvector of their
    scatter; () under ``min_normals`` normals. The side of a body of revolution has normals
    square to its axis, its base and a rim seen head-on normals along it, so one of the two
    is the axis where either is most of what is seen. Candidates for the slice fit
    (``revolution.symmetry_axis``), not answers. (The middle eigenvector too: parts bench,
    six heads, on-hook detection 0.01 higher on one set of scenes, off-hook precision 0.04
    lower on the other.)"""
    normals = normals[np.isfinite(normals).all(axis=1)]
    if len(normals) < min_normals:
        return ()
    vectors = np.linalg.eigh(normals.T @ normals)[1]  # columns, eigenvalues ascending
    return vectors[:, 0], vectors[:, 2]

"""Turn a contact mask into a part label (pure numpy/scipy).

Perception's contact mask marks only the object's pixels that lie within a few millimetres of
the supporter. The functional part is more than that: it is the piece of the object's surface
*connected to* the contact that carries the load. We take it to be the set of object pixels
whose geodesic distance over the object's visible surface from the contact pixels is at most
``radius_m``. Distances are measured in 3D (back-projected with depth and intrinsics) along
4-connected pixel neighbours; a step longer than ``max_step_m`` (plus two pixel footprints) is a depth discontinuity and
is not crossed, so growth never jumps from the part onto a surface behind or in front of it.

Why geodesic and not Euclidean: a Euclidean ball around the contact on a mug handle takes in
the body wall right behind the handle; over the surface that wall is farther away.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from hanging.schema import CameraIntrinsics


def back_project(depth: np.ndarray, k: CameraIntrinsics) -> np.ndarray:
    """(H, W, 3) camera-frame points, metres (OpenCV axes)."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    z = depth.astype(np.float32)
    return np.stack([(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z], axis=-1)


def geodesic_part(depth: np.ndarray, k: CameraIntrinsics, object_mask: np.ndarray,
                  contact_mask: np.ndarray, radius_m: float = 0.04,
                  max_step_m: float = 0.01) -> np.ndarray:
    """The part label: object pixels within ``radius_m`` of the contact, over the surface."""
    valid = object_mask & (depth > 0)
    seeds = contact_mask & valid
    if not seeds.any():
        return np.zeros_like(object_mask, dtype=bool)
    idx = -np.ones(depth.shape, dtype=np.int64)
    ys, xs = np.nonzero(valid)
    idx[ys, xs] = np.arange(ys.size)
    pts = back_project(depth, k)[ys, xs]
    rows, cols, weights = [], [], []
    for dy, dx in ((0, 1), (1, 0)):
        a = idx[: depth.shape[0] - dy, : depth.shape[1] - dx]
        b = idx[dy:, dx:]
        both = (a >= 0) & (b >= 0)
        ia, ib = a[both], b[both]
        d = np.linalg.norm(pts[ia] - pts[ib], axis=1)
        # A pixel's own footprint (z / f) is not a discontinuity: allow two of them on top.
        keep = d <= max_step_m + 2.0 * pts[ia, 2] / k.fx
        rows.append(ia[keep])
        cols.append(ib[keep])
        weights.append(np.maximum(d[keep], 1e-6))  # zero weights would read as "no edge"
    r, c, wgt = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
    graph = coo_matrix((wgt, (r, c)), shape=(ys.size, ys.size)).tocsr()
    sources = idx[seeds]
    dist = dijkstra(graph, directed=False, indices=sources, min_only=True, limit=radius_m)
    part = np.zeros_like(object_mask, dtype=bool)
    part[ys, xs] = np.isfinite(dist) & (dist <= radius_m)
    return part

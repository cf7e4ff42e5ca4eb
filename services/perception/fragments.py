"""Pieces of one object seen apart: rejoin them when they nearly touch in 3D (pure).

A hook with a mug hanging on it is cut in two by the mug's handle; a table is cut by the mugs
standing in front of it. Connected components then make two objects of one, each gets its own
track id, and the reasoner's beliefs about "the hook" flicker between the pieces. Pieces of a
class in ``classes`` whose nearest 3D points are closer than ``gap_m`` are one object: in the
image they are apart only because something in front hides what joins them. Two real objects
of the same class that close are rare on a rack or a table (hooks are centimetres apart at
the very least), and then they would also be in contact, which is what perception reports.

A mug hanging on a hook can hide more than that: from the front its body covers the middle
of the bar, and base and tip are ``bridge_m`` (up to 15 cm) apart. Such pieces are joined too
when the straight image line between their nearest pixels runs over a surface *nearer* to the
camera than both ends (an occluder); two separate hooks have wall or air between them, which
is farther, so they stay apart.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from hanging.schema import CameraIntrinsics

from .geometry import backproject, mask_points
from .segmentation import Segment

SAMPLE_POINTS = 400  # per piece: nearest-point distances to within a few millimetres
BOUNDARY_SAMPLES = 300  # per piece: pixels searched for the nearest pixel pair
OCCLUDER_MARGIN_M = 0.01  # an occluder is nearer than both ends by at least this


def merge_fragments(segs: list[Segment], depth: np.ndarray, intr: CameraIntrinsics,
                    classes: tuple[str, ...], gap_m: float, bridge_m: float = 0.0) -> list[Segment]:
    """``segs`` with the pieces of each listed class that nearly touch in 3D joined, or that
    are at most ``bridge_m`` apart with only something nearer between them in the image."""
    out = [s for s in segs if s.class_name not in classes]
    for name in classes:
        pieces = [s for s in segs if s.class_name == name]
        if len(pieces) < 2:
            out.extend(pieces)
            continue
        trees = [point_tree(s.mask, depth, intr) for s in pieces]
        parent = list(range(len(pieces)))

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        for i in range(len(pieces)):
            for j in range(i + 1, len(pieces)):
                if trees[i] is None or trees[j] is None or root(i) == root(j):
                    continue
                d, _ = trees[j].query(trees[i].data, distance_upper_bound=gap_m)
                if np.isfinite(d).any() or (bridge_m > 0 and _occluded_between(
                        pieces[i].mask, pieces[j].mask, depth, intr, bridge_m)):
                    parent[root(j)] = root(i)
        groups: dict[int, list[Segment]] = {}
        for i, s in enumerate(pieces):
            groups.setdefault(root(i), []).append(s)
        for group in groups.values():
            if len(group) == 1:
                out.append(group[0])
                continue
            mask = np.logical_or.reduce([s.mask for s in group])
            out.append(Segment(name, mask, int(mask.sum())))
    return out


def point_tree(mask: np.ndarray, depth: np.ndarray, intr: CameraIntrinsics) -> cKDTree | None:
    pts, _ = mask_points(mask, depth, intr)
    if len(pts) == 0:
        return None
    if len(pts) > SAMPLE_POINTS:
        pts = pts[np.linspace(0, len(pts) - 1, SAMPLE_POINTS).astype(np.int64)]
    return cKDTree(pts)


def _pixels(mask: np.ndarray) -> np.ndarray:
    vs, us = np.nonzero(mask)
    pick = np.linspace(0, len(vs) - 1, min(len(vs), BOUNDARY_SAMPLES)).astype(np.int64)
    return np.stack([vs[pick], us[pick]], axis=1)


def _occluded_between(a: np.ndarray, b: np.ndarray, depth: np.ndarray, intr: CameraIntrinsics,
                      bridge_m: float) -> bool:
    """Whether the image gap between pieces ``a`` and ``b`` is covered by a nearer surface and
    their nearest pixels are at most ``bridge_m`` apart in 3D."""
    pa, pb = _pixels(a & (depth > 0)), _pixels(b & (depth > 0))
    if len(pa) == 0 or len(pb) == 0:
        return False
    d2 = ((pa[:, None, :] - pb[None, :, :]) ** 2).sum(-1)
    i, j = np.unravel_index(int(d2.argmin()), d2.shape)
    (va, ua), (vb, ub) = pa[i], pb[j]
    za, zb = float(depth[va, ua]), float(depth[vb, ub])
    ends = backproject(np.array([ua, ub]), np.array([va, vb]), np.array([za, zb]), intr)
    if np.linalg.norm(ends[0] - ends[1]) > bridge_m:
        return False
    n = int(np.ceil(np.sqrt(d2[i, j]))) + 1
    vs = np.rint(np.linspace(va, vb, n)).astype(np.int64)
    us = np.rint(np.linspace(ua, ub, n)).astype(np.int64)
    gap = ~(a[vs, us] | b[vs, us])
    if not gap.any():
        return False  # touching in the image yet apart in 3D: one in front of the other
    z = depth[vs[gap], us[gap]]
    return bool(np.all((z > 0) & (z < min(za, zb) - OCCLUDER_MARGIN_M)))

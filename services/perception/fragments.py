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

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from hanging.schema import CameraIntrinsics

from .geometry import backproject, evenly, mask_points
from .segmentation import Segment

SAMPLE_POINTS = 400  # per piece: nearest-point distances to within a few millimetres
BOUNDARY_SAMPLES = 300  # per piece: pixels searched for the nearest pixel pair
OCCLUDER_MARGIN_M = 0.01  # an occluder is nearer than both ends by at least this


@dataclass(frozen=True, slots=True, eq=False)
class _Piece:
    """What the pair tests need of one piece, computed once however many pairs it is in."""

    tree: cKDTree  # of up to SAMPLE_POINTS of its 3D points
    lo: np.ndarray  # 3D bounding box of all its points
    hi: np.ndarray
    pixels: np.ndarray  # (K, 2) rows, columns: up to BOUNDARY_SAMPLES of its pixels with depth
    pixel_tree: cKDTree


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
        prepared = [_piece(s.mask, depth, intr) for s in pieces]
        parent = list(range(len(pieces)))

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        for i in range(len(pieces)):
            for j in range(i + 1, len(pieces)):
                a, b = prepared[i], prepared[j]
                if a is None or b is None or root(i) == root(j):
                    continue
                # No two points are nearer than the boxes: pieces whose boxes are farther
                # apart than either test allows are skipped exactly (a hook wall has many).
                box_gap = np.linalg.norm(np.maximum(0.0, np.maximum(a.lo - b.hi, b.lo - a.hi)))
                if box_gap > max(gap_m, bridge_m):
                    continue
                d, _ = b.tree.query(a.tree.data, distance_upper_bound=gap_m)
                if np.isfinite(d).any() or (bridge_m > 0 and _occluded_between(
                        pieces[i].mask, pieces[j].mask, a, b, depth, intr, bridge_m)):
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


def _piece(mask: np.ndarray, depth: np.ndarray, intr: CameraIntrinsics) -> _Piece | None:
    pts, flat = mask_points(mask, depth, intr)
    if len(pts) == 0:
        return None
    # the pixels with depth are the ones mask_points back-projected, in raster order
    pixels = np.stack(np.divmod(evenly(flat, BOUNDARY_SAMPLES), mask.shape[1]), axis=1)
    return _Piece(cKDTree(evenly(pts, SAMPLE_POINTS)), pts.min(axis=0), pts.max(axis=0),
                  pixels, cKDTree(pixels))


def point_tree(mask: np.ndarray, depth: np.ndarray, intr: CameraIntrinsics) -> cKDTree | None:
    pts, _ = mask_points(mask, depth, intr)
    return cKDTree(evenly(pts, SAMPLE_POINTS)) if len(pts) else None


def _occluded_between(a_mask: np.ndarray, b_mask: np.ndarray, a: _Piece, b: _Piece,
                      depth: np.ndarray, intr: CameraIntrinsics, bridge_m: float) -> bool:
    """Whether the image gap between pieces ``a`` and ``b`` is covered by a nearer surface and
    their nearest pixels are at most ``bridge_m`` apart in 3D."""
    dist, nearest = b.pixel_tree.query(a.pixels)
    i = int(dist.argmin())
    (va, ua), (vb, ub) = a.pixels[i], b.pixels[nearest[i]]
    za, zb = float(depth[va, ua]), float(depth[vb, ub])
    ends = backproject(np.array([ua, ub]), np.array([va, vb]), np.array([za, zb]), intr)
    if np.linalg.norm(ends[0] - ends[1]) > bridge_m:
        return False
    n = int(np.ceil(dist[i])) + 1
    vs = np.rint(np.linspace(va, vb, n)).astype(np.int64)
    us = np.rint(np.linspace(ua, ub, n)).astype(np.int64)
    gap = ~(a_mask[vs, us] | b_mask[vs, us])
    if not gap.any():
        return False  # touching in the image yet apart in 3D: one in front of the other
    z = depth[vs[gap], us[gap]]
    return bool(np.all((z > 0) & (z < min(za, zb) - OCCLUDER_MARGIN_M)))

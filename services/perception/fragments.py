"""Pieces of one object seen apart: rejoin them when they nearly touch in 3D (pure).

A hook with a mug hanging on it is cut in two by the mug's handle; a table is cut by the mugs
standing in front of it. Connected components then make two objects of one, each gets its own
track id, and the reasoner's beliefs about "the hook" flicker between the pieces. Pieces of a
class in ``classes`` whose nearest 3D points are closer than ``gap_m`` are one object: in the
image they are apart only because something in front hides what joins them. Two real objects
of the same class that close are rare on a rack or a table (hooks are centimetres apart at
the very least), and then they would also be in contact, which is what perception reports.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from hanging.schema import CameraIntrinsics

from .geometry import mask_points
from .segmentation import Segment

SAMPLE_POINTS = 400  # per piece: nearest-point distances to within a few millimetres


def merge_fragments(segs: list[Segment], depth: np.ndarray, intr: CameraIntrinsics,
                    classes: tuple[str, ...], gap_m: float) -> list[Segment]:
    """``segs`` with the pieces of each listed class that nearly touch in 3D joined."""
    out = [s for s in segs if s.class_name not in classes]
    for name in classes:
        pieces = [s for s in segs if s.class_name == name]
        if len(pieces) < 2:
            out.extend(pieces)
            continue
        trees = [_tree(s.mask, depth, intr) for s in pieces]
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
                if np.isfinite(d).any():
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


def _tree(mask: np.ndarray, depth: np.ndarray, intr: CameraIntrinsics) -> cKDTree | None:
    pts, _ = mask_points(mask, depth, intr)
    if len(pts) == 0:
        return None
    if len(pts) > SAMPLE_POINTS:
        pts = pts[np.linspace(0, len(pts) - 1, SAMPLE_POINTS).astype(np.int64)]
    return cKDTree(pts)

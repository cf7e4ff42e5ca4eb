"""One connected piece that is two objects: split it where depth jumps (pure).

Instances are connected components of the network's class labels (segmentation.py), so two
mugs that overlap in the picture - one standing behind the other on a table - become one
mug: one track, one mask over both, and the pose solver's cloud of "the mug" spans two
objects. Depth tells them apart: along the silhouette of the front mug, the pixels of the
back one lie ``jump_m`` or more farther than their neighbours.

The pixels on the far side of every such jump are taken out, the rest is split into
connected pieces, pieces that still nearly touch in 3D (within ``rejoin_m``: the two sides
of one surface cut only by a pixel-wide strip) are joined again, and every pixel of the
original mask goes back to the piece nearest to it. Only the far side of a jump is taken
out, so a thin near edge (a mug's rim in front of its own inside, a handle in front of its
body) stays whole and keeps its object connected.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from hanging.schema import CameraIntrinsics

from .fragments import point_tree
from .segmentation import Segment


def split_at_depth_jumps(segs: list[Segment], depth: np.ndarray, intr: CameraIntrinsics,
                         classes: tuple[str, ...], jump_m: float, rejoin_m: float,
                         min_area: int) -> list[Segment]:
    """``segs`` with each segment of a listed class split into the objects its depth shows."""
    out = []
    for s in segs:
        out.extend(_split(s, depth, intr, jump_m, rejoin_m, min_area)
                   if s.class_name in classes else [s])
    return out


def far_side_of_jumps(mask: np.ndarray, depth: np.ndarray, jump_m: float) -> np.ndarray:
    """Pixels of ``mask`` that lie more than ``jump_m`` behind a 4-neighbour in ``mask``."""
    d = np.where(mask & (depth > 0), depth, np.nan).astype(np.float32)
    far = np.zeros(mask.shape, bool)
    with np.errstate(invalid="ignore"):
        down = d[1:, :] - d[:-1, :]  # > 0: the lower pixel is farther
        right = d[:, 1:] - d[:, :-1]
        far[1:, :] |= down > jump_m
        far[:-1, :] |= -down > jump_m
        far[:, 1:] |= right > jump_m
        far[:, :-1] |= -right > jump_m
    return far & mask


def _split(seg: Segment, depth: np.ndarray, intr: CameraIntrinsics, jump_m: float,
           rejoin_m: float, min_area: int) -> list[Segment]:
    ys, xs = np.nonzero(seg.mask)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    mask, d = seg.mask[y0:y1, x0:x1], depth[y0:y1, x0:x1]
    core = mask & ~far_side_of_jumps(mask, d, jump_m)
    # 4-connected: jumps are found between 4-neighbours, so a diagonal step must not join
    n, comp, stats, _ = cv2.connectedComponentsWithStats(core.astype(np.uint8), connectivity=4)
    big = [c for c in range(1, n) if stats[c, cv2.CC_STAT_AREA] >= min_area]
    if len(big) < 2:
        return [seg]
    # join pieces that nearly touch in 3D (union-find over the big pieces)
    full = lambda m: np.pad(m, ((y0, depth.shape[0] - y1), (x0, depth.shape[1] - x1)))  # noqa: E731
    trees = [point_tree(full(comp == c), depth, intr) for c in big]
    group = list(range(len(big)))
    for i in range(len(big)):
        for j in range(i + 1, len(big)):
            if trees[i] is None or trees[j] is None or group[j] == group[i]:
                continue
            dist, _ = trees[j].query(trees[i].data, distance_upper_bound=rejoin_m)
            if np.isfinite(dist).any():
                old, new = group[j], group[i]
                group = [new if g == old else g for g in group]
    if len(set(group)) < 2:
        return [seg]
    labels = np.zeros(mask.shape, np.int32)
    for c, g in zip(big, group):
        labels[comp == c] = g + 1
    # every other pixel of the mask (the far sides, small pieces) to the nearest piece
    _, (iy, ix) = ndimage.distance_transform_edt(labels == 0, return_indices=True)
    labels = np.where(mask, labels[iy, ix], 0)
    out = []
    for g in sorted(set(group)):
        m = np.zeros(seg.mask.shape, bool)
        m[y0:y1, x0:x1] = labels == g + 1
        out.append(Segment(seg.class_name, m, int(m.sum())))
    return out

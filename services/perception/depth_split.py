"""One connected piece that is two objects: split it where depth jumps (pure).

Instances are connected components of the network's class labels (segmentation.py), so two
mugs that overlap in the picture - one standing behind the other on a table - become one
mug: one track, one mask over both, and the pose solver's cloud of "the mug" spans two
objects. Depth tells them apart: along the silhouette of the front mug, the pixels of the
back one lie ``jump_m`` or more farther than their neighbours.

Pixels are joined when they are 8-neighbours whose depths differ by at most ``jump_m``: the
connected components of that graph are the objects. A mug's inside seen over its rim, or a
handle in front of its body, is joined to the rest where the surfaces meet without a jump
(rim, handle roots), while nothing joins a mug to the one behind it. Pieces that still
nearly touch in 3D (within ``rejoin_m``) stay one object. A piece becomes an object of its
own only with ``object_px`` pixels: the small ones are mostly wall or table the network
called mug, or a bit of the mug seen past its own edge (measured on held-out scenes: making
them objects added spurious ids), so they and the pixels without depth go to the nearest
object. Only a small piece farther than ``drop_m`` in 3D from every object is left out (the
tip of a hook 30 cm behind the one in front, touching it in the picture, is no part of it),
and so is a crumb (a piece under ``min_area``, also beside a single object) whose depth
differs from its nearest object pixel's by more than ``crumb_drop_m``; every other pixel of the
original mask stays in exactly one of the results.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from hanging.pixels import mask_pixels
from hanging.schema import CameraIntrinsics

from .fragments import point_tree
from .segmentation import Segment


def split_at_depth_jumps(segs: list[Segment], depth: np.ndarray, intr: CameraIntrinsics,
                         classes: tuple[str, ...], jump_m: float, rejoin_m: float,
                         min_area: int, object_px: int, drop_m: float = np.inf,
                         crumb_drop_m: float = np.inf) -> list[Segment]:
    """``segs`` with each segment of a listed class split into the objects its depth shows."""
    out = []
    for s in segs:
        out.extend(_split(s, depth, intr, jump_m, rejoin_m, min_area, object_px, drop_m, crumb_drop_m)
                   if s.class_name in classes else [s])
    return out


def depth_components(mask: np.ndarray, depth: np.ndarray, jump_m: float) -> tuple[int, np.ndarray]:
    """Connected components of ``mask`` where two 8-neighbours are linked only when their
    depths differ by at most ``jump_m``: (count, labels with 0 outside the mask, 1.. inside,
    numbered in raster order of their first pixel).

    OpenCV's flood fill in floating-range mode grows a region by exactly that rule (a pixel
    joins when its value is within the range of a neighbour already in it); one fill per
    component, from its first pixel. A quarter of the time of a sparse-graph labelling
    (scipy csgraph) on the bench's masks, whose few hundred pixels made the graph's set-up
    the cost, with the same labels."""
    h, w = mask.shape
    # a copy: OpenCV refuses a read-only image even when it only reads it, and a frame's
    # depth decoded from the bus is read-only; a crop as wide as the frame is no copy
    # (live, runs full162-173 dropped 3-16 frames a run with "floodFill ... readonly")
    img = np.array(depth, np.float32, order="C", copy=True)
    # the fill's mask: 1 (a wall) off ``mask``, 0 where the fill may go, FILLED where it went
    walls = np.ones((h + 2, w + 2), np.uint8)
    inner = walls[1:-1, 1:-1]
    inner[mask] = 0
    flags = 8 | cv2.FLOODFILL_MASK_ONLY | (_FILLED << 8)
    labels = np.zeros((h, w), np.int32)
    n = 0
    for y, x in zip(*mask_pixels(mask)):
        if inner[y, x]:
            continue  # in a component already
        n += 1
        _, _, _, (x0, y0, rw, rh) = cv2.floodFill(img, walls, (int(x), int(y)), 0,
                                                  jump_m, jump_m, flags)
        win = inner[y0:y0 + rh, x0:x0 + rw]
        new = win == _FILLED
        labels[y0:y0 + rh, x0:x0 + rw][new] = n
        win[new] = 1
    return n, labels


_FILLED = 2  # the value a flood fill writes into its mask (depth_components)


def _split(seg: Segment, depth: np.ndarray, intr: CameraIntrinsics, jump_m: float,
           rejoin_m: float, min_area: int, object_px: int, drop_m: float,
           crumb_drop_m: float) -> list[Segment]:
    ys, xs = mask_pixels(seg.mask)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    mask, d = seg.mask[y0:y1, x0:x1], depth[y0:y1, x0:x1]
    n, comp = depth_components(mask & (d > 0), d, jump_m)
    areas = np.bincount(comp.ravel(), minlength=n + 1)
    big = [c for c in range(1, n + 1) if areas[c] >= min_area]
    if len(big) < 2:
        if n < 2 or not big:
            return [seg]
        # one object and crumbs: crumbs far behind or before it in depth are no part of it
        labels = np.where(comp == big[0], 1, 0)
        kept = _without_far_crumbs(mask, labels, d, crumb_drop_m)
        if kept.sum() == mask.sum():
            return [seg]
        m = np.zeros(seg.mask.shape, bool)
        m[y0:y1, x0:x1] = kept > 0
        return [Segment(seg.class_name, m, int(m.sum()))]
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
    sizes = {g: sum(int(areas[c]) for c, h in zip(big, group) if h == g) for g in set(group)}
    keep = {g for g, a in sizes.items() if a >= object_px} | {max(sizes, key=sizes.get)}
    kept_trees = [t for t, g in zip(trees, group) if g in keep and t is not None]

    def near_kept(t) -> bool:
        return t is None or any(np.isfinite(k.query(t.data, distance_upper_bound=drop_m)[0]).any()
                                for k in kept_trees)
    near_groups = {g for t, g in zip(trees, group) if g in keep or near_kept(t)}
    far = [c for c, g in zip(big, group) if g not in near_groups]
    if len(keep) < 2 and not far:
        return [seg]
    labels = np.zeros(mask.shape, np.int32)
    for c, g in zip(big, group):
        if g in keep:
            labels[comp == c] = g + 1
    # every other pixel of the mask (small pieces, no depth) to the nearest piece; small
    # pieces far from every object out
    labels = _without_far_crumbs(mask, labels, d, crumb_drop_m)
    for c in far:
        labels[comp == c] = 0
    out = []
    for g in sorted(keep):
        m = np.zeros(seg.mask.shape, bool)
        m[y0:y1, x0:x1] = labels == g + 1
        out.append(Segment(seg.class_name, m, int(m.sum())))
    return out


def _without_far_crumbs(mask: np.ndarray, labels: np.ndarray, d: np.ndarray,
                        drop_m: float) -> np.ndarray:
    """``labels`` (objects > 0) with every other pixel of ``mask`` given the label of the
    nearest object pixel, unless its depth differs from that pixel's by more than ``drop_m``
    (then it is at least that far from it in 3D: 0, left out). Pixels without depth join.
    On the perception bench, crumbs of wall 30-40 cm behind a mug, left in its mask, made
    false contacts of the mug with the wall."""
    _, (iy, ix) = ndimage.distance_transform_edt(labels == 0, return_indices=True)
    far = (d > 0) & (np.abs(d - d[iy, ix]) > drop_m) & (labels == 0)
    return np.where(mask & ~far, labels[iy, ix], 0)


# A piece behind its neighbour is seen through the part only if that neighbour is at least
# this share of its size: one to three pixels of a hook in front of a handle are not the
# handle's near side (parts bench, session 34: such crumbs took whole handles away).
SEEN_THROUGH_MIN_SHARE = 0.25


def without_seen_through(part: np.ndarray, depth: np.ndarray, jump_m: float,
                         keep_largest: bool = False) -> np.ndarray:
    """A mask (``part``) without what is seen through it: split into pieces where depth jumps
    by more than ``jump_m`` (8-neighbours, ``depth_components``), a piece lying more than
    ``jump_m`` (median depth) behind a piece next to it in the picture, one at least
    ``SEEN_THROUGH_MIN_SHARE`` its size, is left out; with ``keep_largest``, not the largest
    piece (a mug seen from above: its inside, behind its front wall, can be most of it).

    For a learned part (``parts``) and for an object tested against a plane (``contact``).
    Why: a hanging mug's handle frames a patch of the wall behind it. The whole-object
    network takes that patch for mug, the part head marks the handle's opening with it, and
    the wall is beyond the body's wall, so ``cut_to_protrusion`` keeps it. On the demo's hook
    wall, parts of mugs on hooks seen from 0.8-1.2 m were more wall than handle (and then
    counted on no mug at all). A handle seen behind its own body is kept: nothing of the part
    lies in front of it."""
    ys, xs = np.nonzero(part)
    if len(ys) == 0:
        return part
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    box, d = part[y0:y1, x0:x1], depth[y0:y1, x0:x1]
    n, comp = depth_components(box & (d > 0), d, jump_m)
    if n < 2:
        return part
    sizes = np.bincount(comp.ravel(), minlength=n + 1)
    median = np.concatenate([[np.nan], ndimage.median(d, comp, np.arange(1, n + 1))])
    kernel = np.ones((3, 3), np.uint8)
    behind = np.zeros(n + 1, bool)
    for c in range(1, n + 1):
        piece = comp == c
        ring = cv2.dilate(piece.astype(np.uint8), kernel).astype(bool) & ~piece
        for q in np.unique(comp[ring]):
            if q > 0 and median[c] > median[q] + jump_m and \
                    sizes[q] >= max(3, SEEN_THROUGH_MIN_SHARE * sizes[c]):
                behind[c] = True
                break
    if keep_largest:
        behind[1 + int(np.argmax(sizes[1:]))] = False
    if not behind.any():
        return part
    out = part.copy()
    out[y0:y1, x0:x1] &= ~behind[comp]
    return out

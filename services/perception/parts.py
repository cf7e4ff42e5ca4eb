"""Functional parts in perception (pure): a learned part belongs to the whole it lies on.

The network labels a pixel either with a whole-object class (Mug) or with a learned part class
(MugSuppByHook, declared in the model manifest as ``part_of``). A part is part *of* something,
so part pixels are first counted as their whole's class - the mug's mask keeps its handle and
its identity - and each part region is then reported as its own object on the whole it
touches, with an id derived from the whole's (``hanging.ids.part_id``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from hanging.depth_normals import facing_normals, normals_axes
from hanging.ids import part_id
from hanging.revolution import beyond_wall, radial, symmetry_axis
from hanging.schema import CameraIntrinsics, Pose

from .geometry import camera_to_world, mask_points
from .part_head import keep_most_probable
from .tracker import TrackedObject


def split_parts(labels: np.ndarray, classes: tuple[str, ...],
                part_of: dict[str, str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Labels with part pixels relabelled to their whole's class, and each part class's mask."""
    if not part_of:
        return labels, {}
    out = labels.copy()
    masks = {}
    kernel = np.ones((3, 3), np.uint8)
    for part, whole in part_of.items():
        if part not in classes or whole not in classes:
            continue
        m = labels == classes.index(part)
        whole_px = cv2.dilate((labels == classes.index(whole)).astype(np.uint8), kernel).astype(bool)
        # Keep only part blobs that touch a whole: a part with no whole in view is noise.
        n, comp = cv2.connectedComponents(m.astype(np.uint8), connectivity=8)
        touching = np.unique(comp[m & whole_px])
        keep = np.isin(comp, touching[touching > 0])
        out[m] = 0
        out[keep] = classes.index(whole)
        masks[part] = keep
    return out, masks


def attach_parts(objects: dict[str, TrackedObject], part_masks: dict[str, np.ndarray],
                 part_of: dict[str, str], min_px: int, refine=None) -> list[TrackedObject]:
    """One part object per (whole, part class) whose region on the whole has ``min_px``
    pixels; ``refine(region, whole, part class)``, if given, turns a region into the part's
    pixels first (``cut_to_protrusion``)."""
    out = []
    kernel = np.ones((3, 3), np.uint8)
    for part, mask in part_masks.items():
        whole_class = part_of[part]
        for obj in objects.values():
            if obj.class_name != whole_class:
                continue
            near = cv2.dilate(obj.mask.astype(np.uint8), kernel).astype(bool)
            region = mask & near
            if refine is not None and int(region.sum()) >= min_px:
                region = refine(region, obj, part)
            if int(region.sum()) >= min_px:
                out.append(TrackedObject(part_id(obj.object_id, part), part, region))
    return out


def _colours(rgb: np.ndarray, mask: np.ndarray, lightness_weight: float,
             most: int | None = None) -> np.ndarray:
    """CIE Lab colours of ``mask``'s pixels (lightness scaled), evenly thinned to ``most``
    first (only those are converted: a wall has 56 000)."""
    at = np.flatnonzero(mask)
    if most is not None and len(at) > most:
        at = at[:: int(np.ceil(len(at) / most))]
    picked = np.ascontiguousarray(rgb[..., :3].reshape(-1, 3)[at][None])
    lab = cv2.cvtColor(picked, cv2.COLOR_RGB2LAB)[0].astype(np.float32)
    lab[:, 0] *= lightness_weight
    return lab


def colour_unlike(rgb: np.ndarray, region: np.ndarray, own: np.ndarray, other: np.ndarray,
                  neighbours: int = 7, lightness_weight: float = 0.5, separation_min: float = 0.9,
                  samples: int = 400) -> np.ndarray | None:
    """``region`` (on the object ``own``) without the pixels whose colour is that of the
    object ``other`` rather than the rest of ``own``'s, by a vote of their ``neighbours``
    nearest samples of both (CIE Lab, lightness weighted ``lightness_weight``: shading is not
    stuff). None when the two cannot be told apart: fewer than ``separation_min`` of their
    own samples are voted to their own side. Unchanged when either has fewer than 30 pixels.

    Where the whole-object network meets two objects it is least sure, and it gives one
    object's pixels to the other: the rod of a hook through a mug's handle, to the mug."""
    body = own & ~region
    if body.sum() < 30 or other.sum() < 30:
        return region
    theirs = _colours(rgb, other, lightness_weight, samples)
    ours = _colours(rgb, body, lightness_weight, samples)
    pool = np.concatenate([theirs, ours])
    is_theirs = np.r_[np.ones(len(theirs)), np.zeros(len(ours))]
    tree = cKDTree(pool)
    _, near = tree.query(pool, k=neighbours + 1)  # the first is the sample itself
    own_side = (is_theirs[near[:, 1:]].mean(axis=1) > 0.5) == (is_theirs > 0.5)
    if own_side.mean() < separation_min:
        return None
    _, near = tree.query(_colours(rgb, region, lightness_weight), k=neighbours)
    out = region.copy()
    out[region] = is_theirs[near].mean(axis=1) <= 0.5
    return out


def unlike_neighbours(rgb: np.ndarray, region: np.ndarray, own: np.ndarray,
                      others: list[np.ndarray], near_px: int = 2, **colour) -> np.ndarray:
    """``region`` without what looks like the objects (``others``' masks) that come within
    ``near_px`` of it (``colour_unlike``, keyword arguments ``colour``), one object at a
    time: together, a wall's 56 000 pixels drowned a hook's 150 in the samples. Unchanged
    where none does, or where one cannot be told from ``own`` by colour."""
    if not region.any():
        return region
    near = cv2.dilate(region.astype(np.uint8), np.ones((2 * near_px + 1,) * 2, np.uint8)).astype(bool)
    for other in others:
        if not (other & near).any():
            continue
        out = colour_unlike(rgb, region, own, other, **colour)
        if out is not None:
            region = out
        if not region.any():
            break
    return region


def outline_on_frame_edge(mask: np.ndarray) -> float:
    """The share of a mask's outline (its pixels with a 4-neighbour outside it, the frame
    counting as outside) that lies on the frame's edge: 0 for an object seen whole, about
    half for one the frame's corner cuts off."""
    inner = cv2.erode(mask.astype(np.uint8), np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8),
                      borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    outline = mask & ~inner
    n = int(outline.sum())
    if n == 0:
        return 0.0
    on_edge = int(outline[0].sum() + outline[-1].sum() + outline[1:-1, 0].sum() + outline[1:-1, -1].sum())
    return on_edge / n


@dataclass(frozen=True, slots=True, eq=False)
class BodyAxis:
    """A whole's fitted body of revolution (world frame), or that none fits (``axis`` None),
    and where the whole's points were then (their median)."""

    origin: np.ndarray | None
    axis: np.ndarray | None
    centre: np.ndarray


def cut_to_protrusion(part: np.ndarray, whole: np.ndarray, depth: np.ndarray,
                      intrinsics: CameraIntrinsics, camera_pose: Pose, voxel_m: float = 0.003,
                      max_residual_m: float = 0.018, fit_points: int = 800,
                      known: BodyAxis | None = None,
                      still_m: float = 0.02,
                      nearest_wall: bool = True) -> tuple[np.ndarray, BodyAxis | None]:
    """The learned part cut to the protrusion of its whole that it lies on.

    The part head says *which* piece of a mug holds it up; it also marks wall pixels around
    it, and on mugs away from hooks mostly wall (held-out precision 0.36). What holds a mug
    on a hook sticks out of its body of revolution, so: fit the axis to the whole's points
    (world frame, from depth) outside the region, mark the pixels further out than the outer
    wall (``hanging.revolution.beyond_wall``), keep the region's pixels among them and add
    the rest of each protruding piece (8-connected in the image) they touch. Above or below
    the fitted body, a pixel sticks out where it lies further out than the body's nearest
    slice (``nearest_wall``; else every such pixel does): a rim the head marked, which the
    body was fitted without, is no protrusion. A region on the wall alone comes back empty.
    Unchanged when no body of revolution fits within ``max_residual_m`` or the fit is not one
    seen from outside (a whole that is not turned, too little of it seen, a view down its
    axis): the shape cannot tell, and the head's answer stands. The fit uses at most
    ``fit_points`` points and tries, besides ``symmetry_axis``'s own candidates, the
    directions the body's normals are most nearly square to and most nearly along
    (``hanging.depth_normals.normals_axes``: a mug on a hook lies on its side, often with its
    base to the camera, and neither world up nor its principal axes were near its axis); it
    is made again (up to three times) without the points found beyond the wall: the part of
    the handle the region missed pulls it (a synthetic mug: centre 13 mm off, then 4, then 1).

    Returns the cut region and the fit, which a later frame may pass back as ``known``: while
    the whole's points stay within ``still_m`` of where they were, the body has not moved and
    its axis is not fitted again (5-10 ms a mug; ``known.axis`` None: no body fitted then).
    """
    pts, flat = mask_points(whole, depth, intrinsics)
    if len(pts) < 30:
        return part, None
    pts = camera_to_world(pts, camera_pose)
    centre = np.median(pts, axis=0)
    on_part = part.ravel()[flat]
    # a region covering (nearly) the whole object: fit to all of it (the fit drops outliers)
    body = pts[~on_part] if (~on_part).sum() >= max(30, len(pts) // 4) else pts
    body = body[:: max(1, int(np.ceil(len(body) / fit_points)))]
    if known is not None and np.linalg.norm(known.centre - centre) <= still_m:
        fit = known
    else:
        normals = normals_axes(facing_normals(depth, intrinsics, camera_pose, whole & ~part))
        fit = _fit_body(body, voxel_m, max_residual_m, np.asarray(camera_pose.position, float),
                        centre, normals)
    if fit.axis is None:
        return part, fit
    body = body[~beyond_wall(body, body, fit.origin, fit.axis, voxel_m)]
    if len(body) < 30:
        return part, fit
    sticks_out = np.zeros(part.shape, bool)
    sticks_out.ravel()[flat[beyond_wall(pts, body, fit.origin, fit.axis, voxel_m,
                                        nearest_wall=nearest_wall)]] = True
    kept = part & sticks_out
    if not kept.any():
        return kept, fit
    _n, pieces = cv2.connectedComponents(sticks_out.astype(np.uint8), connectivity=8)
    touched = np.unique(pieces[kept])
    return np.isin(pieces, touched[touched > 0]), fit


def best_protrusion(candidates: np.ndarray, prob: np.ndarray, whole: np.ndarray,
                    depth: np.ndarray, intrinsics: CameraIntrinsics, camera_pose: Pose,
                    fit: BodyAxis | None, most: int, voxel_m: float = 0.003,
                    nearest_wall: bool = True) -> np.ndarray:
    """The one protruding piece of ``whole`` (``cut_to_protrusion`` with the body ``fit``)
    on which the head's ``candidates`` (every pixel over its threshold, before its share
    limit) hold the most probability ``prob`` (the summed probability: the piece with the
    most part pixels to expect, not a crumb of rim with one sure pixel), kept to its ``most``
    most probable pixels; empty without a fitted body.

    For a part the cut left nothing of. The head's share limit keeps its most probable
    pixels, and on mugs away from hooks those were often on the body, which the cut then
    removed, while the handle, over the threshold too but less sure, had been limited away
    (parts bench, full177's head: 12 of its 15 off-hook misses, the handle at 0.06-0.998
    where the body reached 0.88-1.0). The shape says which pieces stick out, the head which
    of them is the part."""
    empty = np.zeros(whole.shape, bool)
    if fit is None or fit.axis is None or not (candidates & whole).any():
        return empty
    out, _ = cut_to_protrusion(candidates & whole, whole, depth, intrinsics, camera_pose, voxel_m,
                               known=fit, nearest_wall=nearest_wall)
    if not out.any():
        return empty
    n, pieces = cv2.connectedComponents(out.astype(np.uint8), connectivity=8)
    sure = ndimage.sum(np.where(candidates, prob, 0.0), pieces, np.arange(1, n))
    piece = pieces == 1 + int(np.argmax(sure))
    return keep_most_probable(piece, prob, most)


def _fit_body(body: np.ndarray, voxel_m: float, max_residual_m: float, eye: np.ndarray,
              centre: np.ndarray, candidates: tuple[np.ndarray, ...] = ()) -> BodyAxis:
    """The body's axis (``symmetry_axis``, trying ``candidates`` too), fitted again up to
    twice without the points found beyond its wall; each refit tries the axis before it
    as well, so a refit on fewer points never ends on a worse axis than it started from
    (parts bench: a mug on a hook, 0.7 mm on its true, horizontal axis, refitted to a tilted
    one at 6.5 mm, then 5.4)."""
    tried = tuple(candidates)
    for _ in range(3):  # the rest of the handle pulls a fit; fit again without it
        origin, axis, residual = symmetry_axis(body, voxel_m, also_try=tried)
        tried = (axis, *candidates)
        if not np.isfinite(residual) or residual > max_residual_m or \
                not _seen_from_outside(body, origin, axis, eye):
            return BodyAxis(None, None, centre)
        out = beyond_wall(body, body, origin, axis, voxel_m)
        if not out.any() or len(body) - out.sum() < 30:
            break
        body = body[~out]
    return BodyAxis(origin, axis, centre)


# Which of a whole's points must lie nearer the eye than its axis: the nearest tenth, not
# half. A cup seen from above shows its inside through the opening, farther than the axis;
# with the median its fit was refused and the head's answer stood. On the held-out off-hook
# bench, 4 700 of 7 000 wrong part pixels (one head) were on such mugs; the nearest tenth
# took three heads' off-hook precision 0.36 / 0.63 / 0.81 to 0.74 / 0.88 / 0.89.
NEAR_SIDE_PERCENTILE = 10.0


def _seen_from_outside(points: np.ndarray, origin: np.ndarray, axis: np.ndarray,
                       eye: np.ndarray) -> bool:
    """Whether the fitted axis makes ``points`` the near side of a body of revolution seen
    from ``eye``: across the axis, its nearest points (``NEAR_SIDE_PERCENTILE``) lie nearer
    the eye than the axis does, by at least a third of their radius. (A flat board fits
    circles too, centred on itself: none of its points is nearer than that.)"""
    def across(p):
        return p - np.outer((p - origin) @ axis, axis)
    _h, r = radial(points, origin, axis)
    e = across(eye[None])[0]
    near = np.percentile(np.linalg.norm(across(points) - e, axis=1), NEAR_SIDE_PERCENTILE)
    nearer = np.linalg.norm(across(origin[None])[0] - e) - near
    return float(nearer) >= float(np.median(r)) / 3


def related(a: str, b: str) -> bool:
    """Whether one id is a part of the other (they always touch: never ask about it)."""
    return a.startswith(b + "_") or b.startswith(a + "_")

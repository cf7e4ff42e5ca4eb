"""Contact between two masked objects from back-projected 3D points.

Two objects are in contact when at least ``min_points`` points of each lie close, in 3D, to
a point of the other (fewer, down to ``thin_min_points``, for an object whose eroded mask is
narrower than ``min_points`` pixels: a thin hook touches along a seam only as long as it is
wide). The contact mask of each object is the set of its pixels that do.
Masks are eroded first (``erode_px``) so that a one-pixel bleed of one mask onto the
neighbouring object's surface cannot fake a contact.

"Close" is ``distance_m`` (the physical gap tolerated) plus a sampling allowance: erosion
removed ``erode_px`` pixels on each side of the seam, pixels are a discrete sample, and a
mask may come out one pixel short, so points of touching surfaces can be up to
``2 * (erode_px + 1)`` pixel footprints apart; that is the allowance. Objects separated by a
gap of one or two pixels therefore read as touching: the resolution limit of a camera. The footprint of a
pixel is measured per point from the depth image (the 3D step to its right and lower
neighbours), so a floor seen at a grazing angle, whose pixels are long, gets a larger
allowance than a wall seen head-on. Footprints are capped (``max_footprint_px`` times the
head-on size) so a depth discontinuity at a mask edge does not inflate the allowance.

Distances are camera-frame 3D distances: a depth difference alone would call a mug in
front of a wall "in contact" with it whenever their depths happen to match.

Planes (``Prepared.planar``: a wall, the floor). A wall seen at a grazing angle has long pixels, and so
a large allowance: a box 25-35 mm in front of a wall read as touching it from the side
(synthetic views; on the perception bench, hanging mugs 27 and 30 mm off the wall). A plane
needs no allowance of its own, as it can be extended behind the seam exactly: the other
object's points found near it must also lie within ``distance_m`` plus their *own* pixel
allowance of the plane fitted to the wall's points there, or of the plane the whole wall lies
on where those are a piece of something else read as wall (``_on_plane``), less what is
seen through the object (the wall in a mug's handle, labelled mug). Thin pieces kept
through the erosion (``erode``'s ``keep_thin``: a small mug's handle) do not count against a
plane: a handle's pixels next to a wall are where the network's mug mask runs onto the wall
behind and inside it (perception bench: five false mug-wall contacts, mugs 54-60 mm and
7 mm off the wall, every point of theirs a wall pixel labelled mug on the handle).

Hidden contact (``occluded_gap_m``): a hook through a mug's handle touches the inside of the
handle, which no camera sees; the visible surfaces are 2-5 cm apart (measured on the
perception benchmark's views: 28 of 30 true hook-mug contacts at 1.8-4.6 cm, pairs not in
contact at 28 cm and more but one at 2.2 cm). What the camera does see is one object
vanishing behind the other: pixels of B right next to A's silhouette, *behind* A by less than
``occluded_gap_m``. B then continues behind A within reach of A's back, and they are taken to
touch there; the contact masks are those pixels along the silhouette. An object standing in
front of another with a real gap shows a larger step at its silhouette (a mug 1 cm in front
of a wall: its radius plus 1 cm), so it stays apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from hanging.pixels import mask_pixels
from hanging.schema import CameraIntrinsics

from .depth_split import without_seen_through
from .geometry import backproject, evenly, mask_points


THIN_PIECE_MIN_PX = 4  # measured on small hung mugs: handle pieces 5-10 px, jags 1-3
PLANE_MIN_POINTS = 20  # fewer points of a planar object near the other: no plane fitted
PLANE_MAX_RMS_M = 0.004  # a planar object's points less flat than this there: no plane
# ... then the plane of the whole object: fitted to this many of its points, refitted this
# often, and holding at least this share of them
WHOLE_PLANE_POINTS = 2000
WHOLE_PLANE_ROUNDS = 3
WHOLE_PLANE_MIN_SHARE = 0.5
# a patch this far off the whole plane is not part of it (a hook's plate stands less than a
# centimetre off its wall: sim/assets.py) unless it is at this angle or more: a corner
OFF_PLANE_M = 0.02
CORNER_DEG = 60.0


@dataclass(frozen=True, slots=True)
class ContactParams:
    distance_m: float = 0.005  # physical 3D gap tolerated between touching surfaces
    min_points: int = 4  # points of EACH object that must be that close
    # ... but a thin object (a hook 3-4 px wide, 1-2 px after erosion) can only touch along a
    # seam as long as it is wide: it needs min(min_points, its eroded width in px), >= this
    thin_min_points: int = 2
    erode_px: int = 1  # erosion of each mask before back-projection
    max_points: int = 3000  # cap per object after the bounding-box prefilter (subsampled)
    max_footprint_px: float = 3.0  # cap of a pixel's 3D footprint, in head-on pixel sizes
    occluded_gap_m: float = 0.0  # largest depth step behind an occluder read as contact (0: off)
    plane_distance_m: float | None = None  # gap tolerated off a fitted plane (None: distance_m)
    # points of an object seen through the rest of it, by a depth jump of this much, do not
    # count against a plane (``_on_plane``; 0: all count)
    plane_seen_through_m: float = 0.0


@dataclass(frozen=True, slots=True, eq=False)
class ContactResult:
    in_contact: bool
    mask_a: np.ndarray  # (H, W) bool, pixels of a near b
    mask_b: np.ndarray  # (H, W) bool, pixels of b near a
    points_a: int  # number of a's points within distance of b
    points_b: int


def _border_strips(mask: np.ndarray, px: int) -> tuple[np.ndarray, ...]:
    """Per image side (top, bottom, left, right): which places along it ``mask`` reaches
    within ``px`` pixels of."""
    return (mask[:px].any(axis=0), mask[-px:].any(axis=0), mask[:, :px].any(axis=1),
            mask[:, -px:].any(axis=1))


def cut_off_together(mask_a: np.ndarray, mask_b: np.ndarray, px: int, near_px: int) -> bool:
    """Whether both objects are cut off by the same side of the image, within ``near_px`` of
    each other along it: where they would touch may lie just out of view (a mug on a table,
    both cut off by the bottom edge)."""
    for a, b in zip(_border_strips(mask_a, px), _border_strips(mask_b, px)):
        if a.any() and b.any():
            grown = cv2.dilate(a.astype(np.uint8)[None], np.ones((1, 2 * near_px + 1), np.uint8))[0]
            if (grown.astype(bool) & b).any():
                return True
    return False


def erode(mask: np.ndarray, px: int, keep_thin: bool = False) -> np.ndarray:
    """``mask`` less ``px`` pixels all round; with ``keep_thin``, pieces of it that the
    erosion would remove entirely (thinner than ``2 px + 1``: a small mug's handle, 1-2 px
    wide) are kept whole instead, as they are where a hook touches. Such pieces are what the
    opening (erosion, then dilation) loses; those under ``THIN_PIECE_MIN_PX`` are the jags of
    a slanted edge, not parts, and go as before."""
    core, thin = _eroded_and_thin(mask, px, keep_thin)
    return core | thin if thin is not None else core


def _eroded_and_thin(mask: np.ndarray, px: int, keep_thin: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """(``mask`` eroded by ``px``, the thin pieces ``erode`` keeps as well or None without
    ``keep_thin``)."""
    if px <= 0:
        return mask.astype(bool), None
    kernel = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    m = mask.astype(np.uint8)
    eroded = cv2.erode(m, kernel)
    if not keep_thin:
        return eroded.astype(bool), None
    thin = (m & (cv2.dilate(eroded, kernel) ^ 1)).astype(np.uint8)
    n, comp, stats, _ = cv2.connectedComponentsWithStats(thin, 8)
    pieces = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= THIN_PIECE_MIN_PX) + 1
    kept = np.isin(comp, pieces) if len(pieces) else np.zeros(mask.shape, bool)
    return eroded.astype(bool), kept


def has_core(mask: np.ndarray) -> bool:
    """Whether some pixel of ``mask`` has all its 8 neighbours in it (a sliver has none)."""
    return bool(cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).any())


def footprints(
    flat: np.ndarray, depth: np.ndarray, intr: CameraIntrinsics, cap_px: float,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """3D size (metres) of the pixels at flat indices ``flat``.

    Per image axis the step to the nearer of the two neighbours (so a depth discontinuity on
    one side of a mask-edge pixel does not count), then the larger of the two axes (a floor
    seen obliquely has long pixels along one axis); capped at ``cap_px`` head-on sizes. With
    ``mask`` (the object's), only neighbours in it count: across a piece 1 px wide both
    neighbours are something else, and that axis tells nothing (it would give the cap).
    """
    h, w = depth.shape
    v, u = np.divmod(flat, w)
    z = depth.ravel()[flat].astype(np.float64)
    p = backproject(u, v, z, intr)
    head_on = z / min(intr.fx, intr.fy)
    per_axis = []
    for du, dv in ((1, 0), (0, 1)):
        sides = []
        for sign in (1, -1):
            un = np.clip(u + sign * du, 0, w - 1)
            vn = np.clip(v + sign * dv, 0, h - 1)
            zn = depth[vn, un].astype(np.float64)
            step = np.linalg.norm(backproject(un, vn, zn, intr) - p, axis=1)
            # no return, the image border or (given a mask) another object: tells nothing
            off = (zn <= 0) | ((un == u) & (vn == v))
            if mask is not None:
                off |= ~mask[vn, un]
            step[off] = np.inf
            sides.append(step)
        per_axis.append(np.minimum(sides[0], sides[1]))
    fp = np.maximum(np.where(np.isfinite(per_axis[0]), per_axis[0], 0.0),
                    np.where(np.isfinite(per_axis[1]), per_axis[1], 0.0))
    return np.where(fp > 0, np.minimum(fp, cap_px * head_on), head_on)


def eroded_width_px(mask: np.ndarray) -> float:
    """Width in pixels of the thickest part of a (eroded) mask: twice its largest distance
    to the background, computed on the mask's bounding box."""
    vs, us = mask_pixels(mask)
    if len(vs) == 0:
        return 0.0
    crop = np.pad(mask[vs.min() : vs.max() + 1, us.min() : us.max() + 1], 1).astype(np.uint8)
    return 2.0 * float(cv2.distanceTransform(crop, cv2.DIST_L2, 3).max())


def _needed(eroded: np.ndarray, have: int, params: ContactParams) -> int:
    """Points of this object that must be near the other one."""
    if have >= params.min_points or have < params.thin_min_points:
        return params.min_points  # decided either way without measuring the width
    return max(params.thin_min_points, min(params.min_points, round(eroded_width_px(eroded))))


def _near(p: Prepared, other: Prepared, margin: float, intr: CameraIntrinsics,
          shape: tuple[int, int]) -> np.ndarray:
    """Indices of ``p``'s points that can be within ``margin`` of ``other``: in the image rows
    around ``other``'s (a slice, since points are in raster order: a wall's 50k points cost a
    window, not a pass), and inside ``other``'s 3D bounding box grown by ``margin``.

    The rows are exact: two points ``margin`` apart, the nearer at depth ``z``, project at
    most ``fy * margin * (1 + tan)`` / z rows apart, ``tan`` the largest y/z in the image."""
    h, w = shape
    tan = max(intr.cy, h - intr.cy) / intr.fy
    rows = int(np.ceil(intr.fy * margin * (1.0 + tan) / max(float(other.lo[2]), 1e-3))) + 1
    lo, hi = np.searchsorted(p.flat, [(other.box[0] - rows) * w, (other.box[1] + rows + 1) * w])
    pts = p.points[lo:hi]
    inside = np.all((pts >= other.lo - margin) & (pts <= other.hi + margin), axis=1)
    return lo + np.flatnonzero(inside)


@dataclass(frozen=True, slots=True, eq=False)
class Prepared:
    """What contact needs of one object's mask, once per frame however many pairs it is in."""

    eroded: np.ndarray  # (H, W) bool
    points: np.ndarray  # (N, 3) camera-frame points of the eroded pixels with depth
    flat: np.ndarray  # (N,) their flat pixel indices
    box: tuple[int, int, int, int] | None  # eroded pixels' rows v0..v1, columns u0..u1 (inclusive)
    lo: np.ndarray | None = None  # the points' 3D bounding box (None: no points)
    hi: np.ndarray | None = None
    planar: bool = False  # the object is a plane (a wall, the floor): see the module's doc
    thin: np.ndarray | None = None  # (N,) bool: the point is of a thin piece kept (None: none)
    _cache: dict = field(default_factory=dict, repr=False)  # whole_plane, _not_seen_through


def whole_plane(p: Prepared):
    """The plane most of a planar object's points lie on (``flat_plane``), or None; fitted
    once however many pairs the object is in (about 1 ms)."""
    if "plane" not in p._cache:
        p._cache["plane"] = flat_plane(evenly(p.points, WHOLE_PLANE_POINTS), rounds=WHOLE_PLANE_ROUNDS,
                                        min_share=WHOLE_PLANE_MIN_SHARE)
    return p._cache["plane"]


def prepare(mask: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics,
            params: ContactParams = ContactParams(), keep_thin: bool = False,
            planar: bool = False) -> Prepared:
    """What contact needs of one object; ``keep_thin``: see ``erode``; ``planar``: the
    object is a plane (``Prepared``)."""
    if mask.shape != depth.shape:
        raise ValueError(f"mask shape {mask.shape} does not match depth {depth.shape}")
    core, thin = _eroded_and_thin(mask, params.erode_px, keep_thin)
    eroded = core | thin if thin is not None else core
    points, flat = mask_points(eroded, depth, intrinsics)
    vs = np.flatnonzero(eroded.any(axis=1))
    us = np.flatnonzero(eroded.any(axis=0))
    box = (int(vs[0]), int(vs[-1]), int(us[0]), int(us[-1])) if len(vs) else None
    if len(points) == 0:
        return Prepared(eroded, points, flat, box, planar=planar)
    thin_points = thin.ravel()[flat] if thin is not None and thin.any() else None
    return Prepared(eroded, points, flat, box, points.min(axis=0), points.max(axis=0), planar,
                    thin_points)


def contact(
    mask_a: np.ndarray,
    mask_b: np.ndarray,
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    params: ContactParams = ContactParams(),
) -> ContactResult:
    """Decide whether the objects under ``mask_a`` and ``mask_b`` touch, and where."""
    return contact_prepared(prepare(mask_a, depth, intrinsics, params),
                            prepare(mask_b, depth, intrinsics, params), depth, intrinsics, params)


def contact_prepared(a: Prepared, b: Prepared, depth: np.ndarray, intrinsics: CameraIntrinsics,
                     params: ContactParams = ContactParams()) -> ContactResult:
    """``contact`` of two prepared objects (a frame's pairs share each object's preparation)."""
    seen = _visible_contact(a, b, depth, intrinsics, params)
    if seen.in_contact or params.occluded_gap_m <= 0:
        return seen
    hidden = _occluded_contact(a, b, depth, params)
    return hidden if hidden.in_contact else seen


def _visible_contact(a: Prepared, b: Prepared, depth, intrinsics, params) -> ContactResult:
    shape = depth.shape
    empty = np.zeros(shape, bool)
    pa, flat_a, pb, flat_b = a.points, a.flat, b.points, b.flat
    if len(pa) == 0 or len(pb) == 0:
        return ContactResult(False, empty, empty.copy(), 0, 0)

    d = params.distance_m
    # footprints per point on each side of the seam: the eroded pixels, plus one pixel of
    # under-segmentation tolerated, so the points of touching surfaces are at most
    # 2 * (erode_px + 1) footprints apart
    reach = params.erode_px + 1.0
    # Only points near the other object's bounding box can be close to it; this exact
    # prefilter (with the largest possible allowance) keeps the trees small.
    z_max = max(a.hi[2], b.hi[2])
    margin = d + 2 * reach * params.max_footprint_px * z_max / min(intrinsics.fx, intrinsics.fy)
    if np.any(a.lo > b.hi + margin) or np.any(b.lo > a.hi + margin):
        return ContactResult(False, empty, empty.copy(), 0, 0)  # boxes apart: no point is near
    sel_a = _off_thin(_near(a, b, margin, intrinsics, shape), a, b)
    if len(sel_a) == 0:
        return ContactResult(False, empty, empty.copy(), 0, 0)
    sel_b = _off_thin(_near(b, a, margin, intrinsics, shape), b, a)
    if len(sel_b) == 0:
        return ContactResult(False, empty, empty.copy(), 0, 0)
    sel_a = evenly(sel_a, params.max_points)
    sel_b = evenly(sel_b, params.max_points)

    fa = footprints(flat_a[sel_a], depth, intrinsics, params.max_footprint_px, a.eroded)
    fb = footprints(flat_b[sel_b], depth, intrinsics, params.max_footprint_px, b.eroded)
    bound = d + reach * (fa.max() + fb.max())
    tree_a = cKDTree(pa[sel_a])
    tree_b = cKDTree(pb[sel_b])
    da, ia = tree_b.query(pa[sel_a], k=1, distance_upper_bound=bound)
    db, ib = tree_a.query(pb[sel_b], k=1, distance_upper_bound=bound)
    hit_a = np.isfinite(da)
    hit_b = np.isfinite(db)
    hit_a[hit_a] = da[hit_a] <= d + reach * (fa[hit_a] + fb[ia[hit_a]])
    hit_b[hit_b] = db[hit_b] <= d + reach * (fb[hit_b] + fa[ib[hit_b]])
    if b.planar and hit_a.any():
        hit_a[hit_a] = _on_plane(a, sel_a[hit_a], fa[hit_a], pb[sel_b], whole_plane(b), depth,
                                 intrinsics, params)
    if a.planar and hit_b.any():
        hit_b[hit_b] = _on_plane(b, sel_b[hit_b], fb[hit_b], pa[sel_a], whole_plane(a), depth,
                                 intrinsics, params)
    near_a = sel_a[hit_a]
    near_b = sel_b[hit_b]

    out_a = empty.copy()
    out_b = empty.copy()
    out_a.ravel()[flat_a[near_a]] = True
    out_b.ravel()[flat_b[near_b]] = True
    touching = (len(near_a) >= _needed(a.eroded, len(near_a), params)
                and len(near_b) >= _needed(b.eroded, len(near_b), params))
    return ContactResult(touching, out_a, out_b, len(near_a), len(near_b))


def _off_thin(sel: np.ndarray, p: Prepared, other: Prepared) -> np.ndarray:
    """``p``'s point indices ``sel`` less those of its kept thin pieces when ``other`` is a
    plane (the module's doc)."""
    if not other.planar or p.thin is None:
        return sel
    return sel[~p.thin[sel]]


def _on_plane(p: Prepared, sel: np.ndarray, footprint: np.ndarray, plane_points: np.ndarray,
              whole_plane, depth: np.ndarray, intrinsics: CameraIntrinsics,
              params: ContactParams) -> np.ndarray:
    """Which of ``p``'s points ``sel`` lie on the plane through ``plane_points``, the planar
    object's points near ``p`` (least squares, refitted once without the points far off it: a
    hook's plate on a wall): within the plane's gap (``plane_distance_m``) plus the point's
    own pixel allowance (``erode_px + 1`` footprints; ``footprint``: theirs on ``p``'s eroded
    mask).

    Points seen through the rest of the object (``plane_seen_through_m``, ``_not_seen_through``)
    do not count, nor do steps to them count in a footprint: the wall inside a hanging mug's
    handle, which the network calls mug, lies on the wall's plane. On the perception bench's
    fresh scenes (seeds 960000-2) that was 7 of 11 false mug-wall contacts, mugs 7 mm and 58 mm
    off the wall; the rest are mugs 7-8 mm off it, at the resolution's limit.

    The allowance is the pixel's whole footprint, not its step along the plane's normal,
    though a mug's pixels near its silhouette are long along the line of sight and so reach
    a plane they do not face: measured along the normal, mugs 7 mm off the wall stayed apart
    (two more of the bench's false contacts gone), but a mug against the wall seen along it
    from its near side was then apart too (``test_contact``'s upright cylinder): the erosion
    takes the pixel at its silhouette, the one nearest the wall.

    The plane is ``whole_plane``, the one all the object's points mostly lie on, instead when the
    points near the other object are not flat, or lie off that plane: then they are a piece of
    something else read as the plane. A white mug before a white wall had its side read as
    wall, a flat patch 28 cm off the wall's plane at 44 degrees to it, and the mug was taken to
    touch the wall (perception bench). A patch nearly square to the whole plane is kept: the
    other wall of a room's corner seen as one wall. All of ``sel`` pass when there is no
    plane to test against."""
    local = flat_plane(plane_points, rounds=1)
    plane = local
    if local is None or (whole_plane is not None and _off_plane(local, whole_plane)):
        plane = whole_plane
    if plane is None:
        return np.ones(len(sel), bool)
    centre, normal = plane
    own_px = _not_seen_through(p, depth, params.plane_seen_through_m)
    own = own_px.ravel()[p.flat[sel]]
    sel = sel[own]
    gap = params.distance_m if params.plane_distance_m is None else params.plane_distance_m
    # a step to what is seen through crosses its depth jump: not a pixel's size; measured
    # again only where something was seen through
    if own_px is not p.eroded:
        footprint = footprints(p.flat[sel], depth, intrinsics, params.max_footprint_px, own_px)
    else:
        footprint = footprint[own]
    allowance = (params.erode_px + 1.0) * footprint
    out = np.zeros(len(own), bool)
    out[own] = np.abs((p.points[sel] - centre) @ normal) <= gap + allowance
    return out


def _not_seen_through(p: Prepared, depth: np.ndarray, jump_m: float) -> np.ndarray:
    """(H, W) bool: ``p``'s eroded pixels less those seen through the rest of it
    (``depth_split.without_seen_through``, ``jump_m``; all with 0), but for the largest piece
    that depth joins: a mug seen from above shows its inside, farther than its front wall,
    and that inside is most of it (a mug on the floor 1.9 m off, on the perception bench,
    touched it there); once per object."""
    if "own" not in p._cache:
        p._cache["own"] = p.eroded if jump_m <= 0 else \
            without_seen_through(p.eroded, depth, jump_m, keep_largest=True)
    return p._cache["own"]


def _off_plane(p: tuple[np.ndarray, np.ndarray], q: tuple[np.ndarray, np.ndarray]) -> bool:
    """Whether the patch of plane ``p`` (a point on it, unit normal) lies off plane ``q``, and
    is not a corner's other wall (at ``CORNER_DEG`` or more to it)."""
    corner = abs(float(p[1] @ q[1])) <= np.cos(np.deg2rad(CORNER_DEG))
    return not corner and abs(float((p[0] - q[0]) @ q[1])) > OFF_PLANE_M


def flat_plane(points: np.ndarray, rounds: int, min_share: float = 0.0):
    """(a point on it, unit normal) of the plane most of ``points`` lie on, or None: too few
    points, or those it keeps (at least ``min_share`` of them) not flat. Each of ``rounds``
    refits drops the points farther off than three times the median distance."""
    if len(points) < PLANE_MIN_POINTS:
        return None
    centre, normal, off = _plane(points)
    kept = points
    for _ in range(rounds):
        inliers = off <= max(3.0 * float(np.median(off)), 1e-3)
        if inliers.sum() < PLANE_MIN_POINTS:
            break
        kept = kept[inliers]
        centre, normal, off = _plane(kept)
    if len(kept) < min_share * len(points) or float(np.sqrt(np.mean(off ** 2))) > PLANE_MAX_RMS_M:
        return None
    return centre, normal


def _plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares plane: a point on it, its unit normal, each point's distance to it."""
    centre = points.mean(axis=0)
    normal = np.linalg.svd(points - centre, full_matrices=False)[2][-1]
    return centre, normal, np.abs((points - centre) @ normal)


def _apart(p: tuple[int, int, int, int], q: tuple[int, int, int, int], px: int) -> bool:
    """Whether two pixel boxes are more than ``px`` apart along rows or columns."""
    return p[0] > q[1] + px or q[0] > p[1] + px or p[2] > q[3] + px or q[2] > p[3] + px


def _behind_silhouette(front: np.ndarray, back: np.ndarray, depth: np.ndarray,
                       params: ContactParams) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of ``back`` next to ``front``'s silhouette and at most ``occluded_gap_m``
    behind it, and the pixels of ``front`` they border (both masks eroded first)."""
    reach = 2 * (params.erode_px + 1)  # the eroded seam, on both sides
    kernel = np.ones((2 * reach + 1, 2 * reach + 1), np.uint8)
    z_front = np.where(front & (depth > 0), depth, np.inf).astype(np.float32)
    nearest_front = cv2.erode(z_front, kernel)  # nearest front depth around each pixel
    step = depth - nearest_front
    hit_back = back & (depth > 0) & (step > 0) & (step <= params.occluded_gap_m)
    hit_front = front & cv2.dilate(hit_back.astype(np.uint8), kernel).astype(bool)
    return hit_back, hit_front


def _occluded_contact(pa: Prepared, pb: Prepared, depth, params) -> ContactResult:
    a, b = pa.eroded, pb.eroded
    reach = 2 * (params.erode_px + 1)
    if pa.box is None or pb.box is None or _apart(pa.box, pb.box, reach):
        # nothing of one lies within reach of the other's silhouette
        empty = np.zeros(depth.shape, bool)
        return ContactResult(False, empty, empty.copy(), 0, 0)
    # work on the box around both masks: a small pair costs a small window
    pad = reach + 1
    v0, v1 = max(0, min(pa.box[0], pb.box[0]) - pad), min(depth.shape[0], max(pa.box[1], pb.box[1]) + pad + 1)
    u0, u1 = max(0, min(pa.box[2], pb.box[2]) - pad), min(depth.shape[1], max(pa.box[3], pb.box[3]) + pad + 1)
    box = (slice(v0, v1), slice(u0, u1))
    ca, cb, cd = a[box], b[box], depth[box]
    b_behind, a_front = _behind_silhouette(ca, cb, cd, params)
    a_behind, b_front = _behind_silhouette(cb, ca, cd, params)
    out_a = np.zeros(depth.shape, bool)
    out_b = np.zeros(depth.shape, bool)
    out_a[box] = a_behind | a_front
    out_b[box] = b_behind | b_front
    na, nb = int(out_a.sum()), int(out_b.sum())
    touching = (b_behind.any() or a_behind.any()) and na >= _needed(a, na, params) \
        and nb >= _needed(b, nb, params)
    return ContactResult(touching, out_a, out_b, na, nb)

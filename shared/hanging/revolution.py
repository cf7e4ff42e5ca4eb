"""Bodies of revolution (a mug's body) in point clouds, and what sticks out of them.

A mug is a cup turned about an axis plus a handle. Fitting that axis to the points of its
body tells, for any point, how far out from the axis it lies; the wall is at the body's outer
radius, height slice by height slice, and what lies further out - the handle - protrudes.
Perception uses it to cut a learned part to the protrusion it lies on, the pose solver to
tell a handle from the wall and to complete the unseen side (pure numpy).
"""

from __future__ import annotations

import numpy as np

def _circle_fits(label: np.ndarray, xy: np.ndarray, weight: np.ndarray, n: int):
    """Least-squares circles (Kasa fit) of every group of points at once (group ``label``,
    points weighted 0 or 1): the normal equations summed per group, solved by pseudo-inverse
    (the least-norm solution, as ``lstsq``). Centres (n, 2) and radii (n,). One fit per
    slice in a Python loop took 2-3 times as long."""
    x, y = xy[:, 0], xy[:, 1]
    b = x * x + y * y

    def total(v):
        return np.bincount(label, weights=weight * v, minlength=n)

    sxx, sxy, syy, sx, sy, s1 = total(x * x), total(x * y), total(y * y), total(x), total(y), total(1.0)
    m = np.stack([np.stack([4 * sxx, 4 * sxy, 2 * sx], -1), np.stack([4 * sxy, 4 * syy, 2 * sy], -1),
                  np.stack([2 * sx, 2 * sy, s1], -1)], 1)
    v = np.stack([2 * total(x * b), 2 * total(y * b), total(b)], -1)
    sol = (np.linalg.pinv(m) @ v[:, :, None])[:, :, 0]
    centre = sol[:, :2]
    return centre, np.sqrt(np.maximum(sol[:, 2] + (centre**2).sum(1), 0.0))


def _sorted_groups(label: np.ndarray, values: np.ndarray, n: int):
    """``values`` sorted by group, then value; each group's count and first index there."""
    v = values[np.lexsort((values, label))]
    counts = np.bincount(label, minlength=n)
    return v, counts, np.concatenate([[0], np.cumsum(counts)[:-1]])


def _group_median(label: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Median of ``values`` per group (NaN for an empty group)."""
    v, counts, starts = _sorted_groups(label, values, n)
    out = np.full(n, np.nan)
    some = counts > 0
    lo = starts[some] + (counts[some] - 1) // 2
    hi = starts[some] + counts[some] // 2
    out[some] = 0.5 * (v[lo] + v[hi])
    return out


def _group_percentile(label: np.ndarray, values: np.ndarray, n: int, q: float) -> np.ndarray:
    """``np.percentile(values[label == k], q)`` for every group k at once, to the last bit
    (its default linear method; NaN for an empty group)."""
    v, counts, starts = _sorted_groups(label, values, n)
    out = np.full(n, np.nan)
    some = np.flatnonzero(counts > 0)
    virtual = (counts[some] - 1) * np.true_divide(q, 100)
    below = np.floor(virtual)
    t = virtual - below
    a = v[starts[some] + below.astype(int)]
    b = v[starts[some] + np.minimum(below.astype(int) + 1, counts[some] - 1)]
    # numpy's lerp: from the nearer end, so that t = 1 gives b exactly
    out[some] = np.where(t >= 0.5, b - (b - a) * (1 - t), a + (b - a) * t)
    return out


def slice_circles(h: np.ndarray, xy: np.ndarray, voxel_m: float, with_heights: bool = False):
    """One circle per height slice of three voxels with at least 8 points: centres (S, 2) and
    median residuals (S,; inf where under 6 points lie within three voxels of the circle), and
    with ``with_heights`` the slices' middle heights (S,).

    A slice of a mug has two walls (outer, inner) and maybe a handle: each circle is fitted
    again, twice, to the points on the outer side of the last one without far outliers (the
    handle); a slice with under 6 such points keeps its last circle. All slices at once."""
    step = 3 * voxel_m
    edges = np.arange(h.min(), h.max() + step, step)
    label = np.searchsorted(edges, h, side="right") - 1  # slice k is [edges[k], edges[k + 1])
    inside = (label >= 0) & (label < len(edges) - 1)
    counts = np.bincount(label[inside], minlength=len(edges) - 1)
    full = np.nonzero(counts >= 8)[0]
    if len(full) == 0:
        return (np.zeros((0, 2)), np.zeros(0)) + ((np.zeros(0),) if with_heights else ())
    slot = np.full(len(edges), -1)
    slot[full] = np.arange(len(full))
    lab = np.where(inside, slot[np.clip(label, 0, len(edges) - 1)], -1)
    use = lab >= 0
    lab, xy = lab[use], xy[use]
    n = len(full)
    centre, r = _circle_fits(lab, xy, np.ones(len(lab)), n)
    active = np.ones(n, bool)
    for _ in range(2):
        d = np.linalg.norm(xy - centre[lab], axis=1) - r[lab]
        limit = np.maximum(2 * _group_median(lab, np.abs(d), n), voxel_m)
        keep = (d > -voxel_m) & (d < limit[lab])
        enough = np.bincount(lab, weights=keep.astype(float), minlength=n) >= 6
        active &= enough
        if not active.any():
            break
        c2, r2 = _circle_fits(lab, xy, (keep & active[lab]).astype(float), n)
        centre[active], r[active] = c2[active], r2[active]
    d = np.abs(np.linalg.norm(xy - centre[lab], axis=1) - r[lab])
    near = d < 3 * voxel_m
    residual = _group_median(lab[near], d[near], n)
    residual[np.bincount(lab[near], minlength=n) < 6] = np.inf
    if with_heights:
        return centre, residual, edges[full] + step / 2
    return centre, residual


AXIS_REFINEMENTS = 2  # times a candidate axis is turned to the line of its slices' centres


def symmetry_axis(points: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Estimate a surface-of-revolution axis: (point on axis, unit direction, residual m).

    Tries world up and the cloud's principal axes; for each, fits one circle per height slice
    (``slice_circles``) and scores the median residual plus the spread of the slices' centres.
    Where its slices fit circles (median residual within half a voxel), each candidate is then
    turned towards the line through the slices' centres (the axis, if they are circles of one
    body) and scored again, up to ``AXIS_REFINEMENTS`` times; the best score wins. Without the
    refinement a principal axis 10 degrees off a mug lying on its side (seen on a hook) lost
    to world up by its centres' spread: horizontal slices of the lying mug fit circles to
    3 mm, and the mug's hidden side was revolved about the vertical.
    """
    c = points.mean(0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    best = (c, np.array([0.0, 0.0, 1.0]), np.inf)
    for axis in [np.array([0.0, 0.0, 1.0]), *vt]:
        axis = axis / np.linalg.norm(axis)
        for _ in range(AXIS_REFINEMENTS + 1):
            fit = _axis_fit(points, c, axis, voxel_m)
            if fit is None:
                break
            origin, score, residual, centres = fit
            if score < best[2]:
                best = (origin, axis, score)
            if len(centres) < 3 or residual > voxel_m / 2:
                break  # the slices are no circles (a flat cloud): no line of centres to follow
            _, _, vc = np.linalg.svd(centres - centres.mean(0), full_matrices=False)
            turned = vc[0] if vc[0] @ axis >= 0 else -vc[0]
            if turned @ axis > np.cos(np.radians(0.5)):
                break
            axis = turned
    return best


def _axis_fit(points: np.ndarray, c: np.ndarray, axis: np.ndarray, voxel_m: float):
    """Slices across ``axis``: (point on the axis, score, median circle residual, 3D centres of
    the fitted slices)."""
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    rel = points - c
    h = rel @ axis
    centres, residuals, heights = slice_circles(h, np.column_stack([rel @ e1, rel @ e2]), voxel_m,
                                                with_heights=True)
    if len(centres) < 3:
        return None
    centre = np.median(centres, axis=0)
    # Slices of one axis share a centre: add the spread of the centres to the residual.
    spread = float(np.median(np.linalg.norm(centres - centre, axis=1)))
    residual = float(np.median(residuals))
    fitted = np.isfinite(residuals)
    in_3d = c + np.outer(centres[fitted, 0], e1) + np.outer(centres[fitted, 1], e2) \
        + np.outer(heights[fitted], axis)
    return c + centre[0] * e1 + centre[1] * e2, residual + spread, residual, in_3d


def closed_end(points: np.ndarray, origin: np.ndarray, axis: np.ndarray,
               end_m: float = 0.015) -> float:
    """Which end of a body of revolution is closed: +1 the end ``axis`` points to, -1 the
    other, 0 when it cannot be told. A closed end (a mug's base) has surface near the axis:
    points within ``end_m`` of that end and inside half the body's median radius, seen from
    outside or through the opening; an open end (a rim) has none there."""
    h, r = radial(points, origin, axis)
    inner = r < 0.5 * float(np.median(r))
    near_top = int((inner & (h > h.max() - end_m)).sum())
    near_bottom = int((inner & (h < h.min() + end_m)).sum())
    if max(near_top, near_bottom) < 5 or min(near_top, near_bottom) * 3 > max(near_top, near_bottom):
        return 0.0  # both ends alike (or nothing seen near the axis): cannot tell
    return 1.0 if near_top > near_bottom else -1.0


def toward_base(points: np.ndarray, origin: np.ndarray, axis: np.ndarray,
                min_tilt_z: float = 0.0) -> np.ndarray:
    """``axis`` turned to point towards the body's base: its closed end where that is seen
    (``closed_end``), else its lower end where the axis is at least ``min_tilt_z`` off level
    (a mug stands base down, and hung by its handle it hangs base low: the hook holds the
    handle's top, above the centre of mass the heavy base pulls low), else as fitted."""
    closed = closed_end(points, origin, axis)
    if closed:
        return axis * closed
    if abs(axis[2]) >= min_tilt_z and axis[2] > 0:
        return -axis
    return axis


def radial(points: np.ndarray, origin: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Height along the axis and distance from it, of each point."""
    rel = points - origin
    h = rel @ axis
    return h, np.linalg.norm(rel - np.outer(h, axis), axis=1)


def beyond_wall(points: np.ndarray, body: np.ndarray, origin: np.ndarray, axis: np.ndarray,
                voxel_m: float, wall_percentile: float = 90.0, margin_voxels: float = 1.0,
                unknown_beyond: bool = True) -> np.ndarray:
    """Which ``points`` lie further out than the outer wall of ``body``: per slice of three
    voxels along the axis, than the ``wall_percentile`` radius of the body's points there plus
    ``margin_voxels``. Points in slices where the body has fewer than four points count as
    beyond it if ``unknown_beyond`` (what sticks out above or below a body), else not (a
    rim, where the slices thin out). (A cloud of several views has the inner wall too, and the 90th percentile is
    the outer one; in a single view the body may still hold some of the handle, and the median
    is the wall.)"""
    hb, rb = radial(body, origin, axis)
    hp, rp = radial(points, origin, axis)
    step = 3 * voxel_m
    lows = np.arange(hb.min(), hb.max() + step, step)  # slice k is [lows[k], lows[k] + step)
    out = np.full(len(points), unknown_beyond)
    if len(lows) == 0:
        return out

    def slice_of(h):
        k = np.searchsorted(lows, h, side="right") - 1
        return np.where((k >= 0) & (h < lows[np.maximum(k, 0)] + step), k, -1)

    kb, kp = slice_of(hb), slice_of(hp)
    in_slices = kb >= 0
    counts = np.bincount(kb[in_slices], minlength=len(lows))
    outer = _group_percentile(kb[in_slices], rb[in_slices], len(lows), wall_percentile)
    known = kp >= 0
    known[known] = counts[kp[known]] >= 4
    out[known] = rp[known] > outer[kp[known]] + margin_voxels * voxel_m
    return out

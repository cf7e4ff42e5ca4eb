"""Bodies of revolution (a mug's body) in point clouds, and what sticks out of them.

A mug is a cup turned about an axis plus a handle. Fitting that axis to the points of its
body tells, for any point, how far out from the axis it lies; the wall is at the body's outer
radius, height slice by height slice, and what lies further out - the handle - protrudes.
Perception uses it to cut a learned part to the protrusion it lies on, the pose solver to
tell a handle from the wall and to complete the unseen side (numpy; open3d's surface normals
find a body among other points: ``body_of_revolution``).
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


def symmetry_axis(points: np.ndarray, voxel_m: float,
                  also_try: tuple[np.ndarray, ...] = ()) -> tuple[np.ndarray, np.ndarray, float]:
    """Estimate a surface-of-revolution axis: (point on axis, unit direction, residual m).

    Tries world up, the cloud's principal axes and the directions ``also_try``; for each,
    fits one circle per height slice (``slice_circles``) and scores the median residual plus
    the spread of the slices' centres.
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
    for axis in [np.array([0.0, 0.0, 1.0]), *vt, *also_try]:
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
                unknown_beyond: bool = True, nearest_wall: bool = False) -> np.ndarray:
    """Which ``points`` lie further out than the outer wall of ``body``: per slice of three
    voxels along the axis, than the ``wall_percentile`` radius of the body's points there plus
    ``margin_voxels``. Points in slices where the body has fewer than four points count as
    beyond it if ``unknown_beyond`` (what sticks out above or below a body), else not (a
    rim, where the slices thin out); with ``nearest_wall``, they are measured against the
    wall of the nearest slice that has them instead (what sticks out sideways above or below
    the body is beyond it, the rest of a rim the body was fitted without is not). (A cloud
    of several views has the inner wall too, and the 90th percentile is the outer one; in a
    single view the body may still hold some of the handle, and the median is the wall.)"""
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
    filled = np.flatnonzero(counts >= 4)
    if nearest_wall and len(filled) and not known.all():
        k = np.floor((hp[~known] - lows[0]) / step)
        nearest = filled[np.abs(k[:, None] - filled[None, :]).argmin(1)]
        out[~known] = rp[~known] > outer[nearest] + margin_voxels * voxel_m
    return out


def surface_normals(points: np.ndarray, k: int = 12) -> np.ndarray:
    """Unit normal (unsigned) of each point: the least-variance direction of its ``k`` nearest
    neighbours (open3d's estimate)."""
    import open3d as o3d  # here: perception imports this module and never needs it

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(min(k, len(points))))
    return np.asarray(cloud.normals)


def _circle_through(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (T, 2) and radii (T,) of the circles through point triples ``p`` (T, 3, 2)
    (infinite radius where the three are on a line)."""
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    d = 2 * (a[:, 0] * (b[:, 1] - c[:, 1]) + b[:, 0] * (c[:, 1] - a[:, 1])
             + c[:, 0] * (a[:, 1] - b[:, 1]))
    sa, sb, sc = (a**2).sum(1), (b**2).sum(1), (c**2).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (sa * (b[:, 1] - c[:, 1]) + sb * (c[:, 1] - a[:, 1]) + sc * (a[:, 1] - b[:, 1])) / d
        uy = (sa * (c[:, 0] - b[:, 0]) + sb * (a[:, 0] - c[:, 0]) + sc * (b[:, 0] - a[:, 0])) / d
    centre = np.column_stack([ux, uy])
    r = np.linalg.norm(a - centre, axis=1)
    return centre, np.where(np.isfinite(r), r, np.inf)


VOTERS = 400  # side points a candidate circle's votes are counted on (body_of_revolution)


def body_of_revolution(points: np.ndarray, voxel_m: float, min_radius_m: float = 0.015,
                       max_radius_m: float = 0.12, tries: int = 400,
                       seed: int = 0) -> tuple[np.ndarray, np.ndarray] | None:
    """Which ``points`` belong to the one cylinder-like body among them (a mug's body and
    base), leaving out what lies beside it: a handle, and things a view took for part of it;
    and the body's axis direction as the normals give it. None where no such body is found.

    Live, the mask of a mug on a coat-rack arm held the arm and its knob too: the axis fit
    over all its points (``symmetry_axis``) was 6-20 mm off, and the robot set the mug down
    on its side. Two consensus searches (seeded, so the answer is repeatable) find the body
    instead. The side of a body of revolution has normals square to its axis: the axis is the
    direction most normals are square to (the cross product of two normals, best of
    ``tries``). Across that axis its wall is a circle (or an arc, seen from one side): the
    circle through three points that most others lie on, with their normals pointing away
    from its centre. The body is the points inside that circle's radius plus two voxels,
    within the height its wall spans. A rod is a cylinder too: circles under
    ``min_radius_m`` are not a body."""
    if len(points) < 50:
        return None
    rng = np.random.default_rng(seed)
    normals = surface_normals(points)
    i, j = rng.integers(0, len(points), (2, tries))
    dirs = np.cross(normals[i], normals[j])
    length = np.linalg.norm(dirs, axis=1)
    dirs = dirs[length > 0.3] / length[length > 0.3, None]
    if len(dirs) == 0:
        return None
    square = np.abs(normals @ dirs.T) < np.sin(np.radians(12.0))  # (points, directions)
    best = None
    for d in dirs[np.argsort(square.sum(0))[::-1][:5]]:
        on_side = np.abs(normals @ d) < np.sin(np.radians(12.0))
        axis = np.linalg.eigh(normals[on_side].T @ normals[on_side])[1][:, 0]  # refined
        e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        flat = np.column_stack([points @ e1, points @ np.cross(axis, e1)])
        side = np.flatnonzero(np.abs(normals @ axis) < np.sin(np.radians(12.0)))
        if len(side) < 3:
            continue
        centre, r = _circle_through(flat[side[rng.integers(0, len(side), (tries, 3))]])
        ok = (r >= min_radius_m) & (r <= max_radius_m)
        if not ok.any():
            continue
        centre, r = centre[ok], r[ok]
        # the circles' votes are counted on at most VOTERS side points (the cost is theirs
        # times the circles'); the winner's wall is then taken from all of them
        voters = side if len(side) <= VOTERS else rng.choice(side, VOTERS, replace=False)
        out = flat[voters][:, None] - centre[None]  # (voters, circles, 2)
        dist = np.linalg.norm(out, axis=2)
        # a voter lies on the circle, and its normal points away from the centre (a wall's
        # normals are radial: a 15 mm circle grazing an 8 mm rod is no body)
        n_flat = np.column_stack([normals[voters] @ e1, normals[voters] @ np.cross(axis, e1)])
        n_flat /= np.maximum(np.linalg.norm(n_flat, axis=1, keepdims=True), 1e-9)
        radial_dot = np.abs(np.einsum("vck,vk->vc", out, n_flat)) / np.maximum(dist, 1e-9)
        on = (np.abs(dist - r) < 1.5 * voxel_m) & (radial_dot > np.cos(np.radians(25.0)))
        votes = on.mean(0) * len(side)  # side points on each circle, estimated
        k = int(np.argmax(votes))
        if best is None or votes[k] > best[0]:
            best = (float(votes[k]), axis, flat, side, centre[k], r[k])
    if best is None or best[0] < 30:
        return None
    _, axis, flat, side, centre, r = best
    for _ in range(2):  # the circle fitted to its own wall (least squares), and its wall again
        wall = side[np.abs(np.linalg.norm(flat[side] - centre, axis=1) - r) < 1.5 * voxel_m]
        if len(wall) < 30:
            return None
        c, rr = _circle_fits(np.zeros(len(wall), int), flat[wall], np.ones(len(wall)), 1)
        centre, r = c[0], float(rr[0])
    if not min_radius_m <= r <= max_radius_m:
        return None  # what the consensus circle grazed was narrower (a rod)
    wall = side[np.abs(np.linalg.norm(flat[side] - centre, axis=1) - r) < 1.5 * voxel_m]
    h = points @ axis
    lo, hi = h[wall].min() - 2 * voxel_m, h[wall].max() + 2 * voxel_m
    inside = np.linalg.norm(flat - centre, axis=1) <= r + 2 * voxel_m
    return inside & (h >= lo) & (h <= hi), axis


def body_axis_fit(points: np.ndarray, voxel_m: float):
    """``symmetry_axis`` of the body of revolution among ``points`` (``body_of_revolution``),
    or of all of them where that finds none or fits worse: (point on the axis, unit direction,
    residual m, which points the fit used). On the seen clouds of 25 live set-downs (mugs
    taken off hooks; the truth from the simulation's release poses), the axis was within 10
    degrees of the true one 25 times, against 5 with ``symmetry_axis`` over all points
    (median error 0.8 degrees against 56)."""
    found = body_of_revolution(points, voxel_m)
    whole = symmetry_axis(points, voxel_m, () if found is None else (found[1],))
    if found is not None and found[0].sum() >= 30:
        body, axis = found
        # the normals' axis is tried too: the body's principal axes need not be near its
        # axis (a body seen from one side), and the slices refine only a near one
        fit = symmetry_axis(points[body], voxel_m, (axis,))
        if fit[2] <= whole[2]:
            return (*fit, body)
    return (*whole, np.ones(len(points), bool))

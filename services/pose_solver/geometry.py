"""World point clouds from RGB-D frames and masks, for the pose solver.

What comes in is what the agent perceives: ``Frame`` (depth in metres, intrinsics, camera pose
camera-to-world in OpenCV optical axes) and ``MaskSet`` (one ``ObjectMask`` per object, plus the
functional part as an ``ObjectMask`` whose ``class_name`` is the part concept, e.g.
``MugSuppByHook``). Masks may come from any source: the learned segmentation or, in the
benchmark's stand-in mode, the simulation's ground truth.

How the unseen side is handled (one view never shows a whole mug):

1. **Several views.** Every frame given is back-projected into the world frame and the clouds are
   merged, then voxelised. The agent can collect frames from several camera poses; each one
   fills in what the others missed.
2. **Revolving the body around its symmetry axis.** A mug body is a surface of revolution. The
   axis is estimated from the visible points (the candidate axis, among the cloud's principal
   axes and world up, around which circles fit the points best, height slice by height slice);
   points that lie on those circles (the body) are copied around the axis in 30 degree steps.
   Points off the circles (the handle, the part) are kept as seen, never mirrored.
3. **Conservative collision.** Every point stands for a blob of half a voxel in collision
   checks (closing the gaps between neighbouring samples), the broad-phase grid is grown by one
   cell, and obstacles keep an extra clearance (``clearance_m``), so a surface seen only
   sparsely still blocks. Space that no view saw is *not* treated as an obstacle: a hidden
   obstacle behind the supporter can be missed, which is why the agent should give views from
   two sides of the supporter. With a single view the symmetry axis is often not found with
   confidence (residual above two voxels) and the object cloud stays as seen.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from hanging import depth_normals
from hanging.ids import part_id
from hanging.pixels import mask_pixels
from hanging.revolution import beyond_wall, body_axis_fit, radial, symmetry_axis, toward_base
from hanging.schema import Frame, MaskSet, ObjectMask, Pose

SURROUNDINGS = "_surroundings"  # obstacle id for depth pixels that belong to no mask


class GeometryError(ValueError):
    """Bad perception input; ``problem`` names it (e.g. "empty_mask", "unknown_object")."""

    def __init__(self, problem: str, detail: str) -> None:
        super().__init__(f"{problem}: {detail}")
        self.problem = problem
        self.detail = detail


@dataclass(frozen=True)
class SceneClouds:
    """World-frame point clouds, (N, 3) float64 each, voxelised."""

    object_points: np.ndarray
    part_points: np.ndarray
    supporter_points: np.ndarray
    obstacles: dict[str, np.ndarray] = field(default_factory=dict)
    views: int = 0
    # unit outward normals of supporter_points (each faces a camera that saw it), or None
    supporter_normals: np.ndarray | None = None
    # the object's body of revolution as fitted to its seen points (None: none fits), which
    # the completed object_points were revolved about
    body: BodyFit | None = None


@dataclass(frozen=True)
class BodyFit:
    """A body of revolution fitted to seen points: a point on its axis, the axis (unit), and
    the seen points the fit used (what tells its closed end)."""

    origin: np.ndarray
    axis: np.ndarray
    points: np.ndarray


def near_body(points: np.ndarray, body: BodyFit, reach_m: float) -> np.ndarray:
    """Which ``points`` lie within ``reach_m`` of ``body``: out from its axis no further than
    its wall (the 90th percentile radius of its points) plus ``reach_m``, and along the axis
    no further than that past its ends."""
    hb, rb = radial(body.points, body.origin, body.axis)
    h, r = radial(points, body.origin, body.axis)
    return (r <= np.percentile(rb, 90) + reach_m) & (h >= hb.min() - reach_m) & \
        (h <= hb.max() + reach_m)


def fit_body(points: np.ndarray, voxel_m: float, among_others: bool = False) -> BodyFit | None:
    """The body of revolution of ``points`` (``symmetry_axis`` over all of them), or with
    ``among_others`` the one found among them (``hanging.revolution.body_axis_fit``), where
    one fits within two voxels."""
    if len(points) < 30:
        return None
    if among_others:
        origin, axis, residual, used = body_axis_fit(points, voxel_m)
    else:
        (origin, axis, residual), used = symmetry_axis(points, voxel_m), np.ones(len(points), bool)
    if not np.isfinite(residual) or residual > 2 * voxel_m:
        return None
    return BodyFit(origin, axis, points[used])


def pose_matrix(pose: Pose) -> np.ndarray:
    w, x, y, z = pose.orientation
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    m[:3, 3] = pose.position
    return m


def matrix_pose(m: np.ndarray) -> Pose:
    x, y, z, w = Rotation.from_matrix(m[:3, :3]).as_quat()
    return Pose(tuple(float(v) for v in m[:3, 3]), (float(w), float(x), float(y), float(z)))


def back_project(frame: Frame, mask: np.ndarray) -> np.ndarray:
    """World points of the masked pixels that have a depth return."""
    depth = np.asarray(frame.depth, dtype=np.float64)
    if mask.shape != depth.shape:
        raise GeometryError("bad_mask", f"mask shape {mask.shape} != depth shape {depth.shape}")
    v, u = mask_pixels(mask & (depth > 0) & np.isfinite(depth))
    z = depth[v, u]
    k = frame.intrinsics
    cam = np.stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z], axis=1)
    m = pose_matrix(frame.camera_pose)
    return cam @ m[:3, :3].T + m[:3, 3]


MAX_WORKSPACE_M = 3.0  # object, supporter and margin: a larger box is a perception error
OWN_SURFACE_VOXELS = 2.0  # obstacle points this close to the supporter or object are theirs


def voxelise(points: np.ndarray, voxel_m: float) -> np.ndarray:
    if len(points) == 0:
        return np.zeros((0, 3))
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    return np.asarray(cloud.voxel_down_sample(voxel_m).points)


def main_body(points: np.ndarray, voxel_m: float, join_m: float = 0.15,
              min_share: float = 0.1, near_m: float = 0.02) -> np.ndarray:
    """An object's points without stray ones: its largest connected piece (points 2.5 voxels
    apart touch), the pieces of at least ``min_share`` of its size within ``join_m`` of it
    (a hook seen in two pieces either side of a mug in front of it) and any piece within
    ``near_m`` of it (a mug's handle, cut from the body in the picture by the hook bar through
    it: 60 and 23 points 1.2 and 1.6 cm from a body of 940, the very points the hook holds).
    Mask pixels that took the depth of the wall behind, or a blob mislabelled far away, would
    stretch the object and its workspace: one perceived mask once asked for a 28 GB grid."""
    if len(points) < 10:
        return points
    pairs = cKDTree(points).query_pairs(2.5 * voxel_m, output_type="ndarray")
    n = len(points)
    graph = coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _n, label = connected_components(graph, directed=False)
    counts = np.bincount(label)
    big = int(counts.argmax())
    keep = label == big
    # each piece's gap to the largest: one query for all other points, the least per piece
    rest = ~keep
    gap = np.full(len(counts), np.inf)
    if rest.any():
        np.minimum.at(gap, label[rest], cKDTree(points[keep]).query(points[rest])[0])
    joined = (gap <= near_m) | ((counts >= min_share * counts[big]) & (gap <= join_m))
    return points[keep | joined[label]]


def _object_mask(masks: MaskSet, object_id: str, part_class: str) -> ObjectMask | None:
    for m in masks.objects:
        if m.object_id == object_id and m.class_name != part_class:
            return m
    return None


def _part_mask(masks: MaskSet, object_id: str, part_class: str) -> ObjectMask | None:
    """The part region perception reported on this object (id from hanging.ids.part_id)."""
    wanted = part_id(object_id, part_class)
    for m in masks.objects:
        if m.class_name == part_class and m.object_id in (wanted, object_id):
            return m
    return None


def clouds_from_views(
    frames: tuple[Frame, ...] | list[Frame],
    masks: tuple[MaskSet, ...] | list[MaskSet],
    object_id: str,
    supporter_id: str,
    voxel_m: float = 0.004,
    part_class: str = "MugSuppByHook",
    workspace_margin_m: float = 0.30,
    min_points: int = 20,
    revolve_unseen: bool = True,
    need_part: bool = True,
    trim_part: bool = False,
    grow_part: bool = False,
    part_from_contact_m: float = 0.0,
    body_reach_m: float = 0.0,
) -> SceneClouds:
    """Merge every view into world clouds of object, part, supporter and obstacles.

    ``masks[i]`` belongs to ``frames[i]``. Raises ``GeometryError`` naming the problem:
    ``no_views``, ``unknown_object`` / ``unknown_supporter`` (no mask in any view),
    ``empty_mask`` (masks present but no depth points), ``supporter_out_of_view``,
    ``part_not_found``, ``body_not_fitted`` (``trim_part`` only: ``trim_part_to_protrusion``).
    With ``body_reach_m`` (set-down; with ``revolve_unseen``), the object's body of revolution
    is found among its points (``fit_body`` ``among_others``), and points farther than that
    from it are left out (``near_body``). Without (hanging), it is fitted over all of them:
    the consensus fit was not shown better there (perceived-mask hang bench, 50 trials: 49
    hung against 50).
    """
    if len(frames) == 0 or len(frames) != len(masks):
        raise GeometryError("no_views", f"{len(frames)} frames and {len(masks)} mask sets")
    obj, part, sup, sup_normals, other = [], [], [], [], {}
    seen_obj = seen_sup = seen_part = False
    for frame, mset in zip(frames, masks):
        om = _object_mask(mset, object_id, part_class)
        pm = _part_mask(mset, object_id, part_class)
        sm = _object_mask(mset, supporter_id, part_class)
        used = np.zeros(frame.depth.shape, dtype=bool)
        if om is not None:
            seen_obj = True
            obj.append(back_project(frame, om.mask))
            used |= om.mask
        if pm is not None:
            seen_part = True
            part.append(back_project(frame, pm.mask))
            obj.append(back_project(frame, pm.mask))  # the part belongs to the object
            used |= pm.mask
        if sm is not None:
            seen_sup = True
            sup.append(back_project(frame, sm.mask))
            sup_normals.append(facing_normals(frame, sm.mask))
            used |= sm.mask
        for m in mset.objects:
            if m.object_id in (object_id, supporter_id) or m.class_name == part_class:
                continue
            other.setdefault(m.object_id, []).append(back_project(frame, m.mask))
            used |= m.mask
        other.setdefault(SURROUNDINGS, []).append(back_project(frame, ~used))
    if not seen_obj:
        raise GeometryError("unknown_object", f"no mask for object {object_id!r} in any view")
    if not seen_sup:
        raise GeometryError("unknown_supporter",
                            f"no mask for supporter {supporter_id!r} in any view")
    obj_pts = main_body(voxelise(np.concatenate(obj), voxel_m), voxel_m)
    sup_pts = main_body(voxelise(np.concatenate(sup), voxel_m), voxel_m)
    if len(obj_pts) < min_points:
        raise GeometryError("empty_mask", f"object {object_id!r}: {len(obj_pts)} points with depth")
    if len(sup_pts) < min_points:
        raise GeometryError(
            "supporter_out_of_view", f"supporter {supporter_id!r}: {len(sup_pts)} points with depth"
        )
    part_pts = voxelise(np.concatenate(part), voxel_m) if part else np.zeros((0, 3))
    if len(part_pts) and len(obj_pts):  # only what lies on the object's main body
        part_pts = part_pts[cKDTree(obj_pts).query(part_pts)[0] <= 1.5 * voxel_m]
    if need_part and part_from_contact_m > 0 and len(part_pts) < min_points // 2:
        held = held_points(obj_pts, other, part_from_contact_m, voxel_m)
        if len(held) >= min_points // 2:
            part_pts, seen_part = held, True
    if need_part and (not seen_part or len(part_pts) < min_points // 2):
        raise GeometryError(
            "part_not_found",
            f"no {part_class} region of {object_id!r} in any view ({len(part_pts)} points)"
        )
    if trim_part and revolve_unseen and len(part_pts):
        seen_part_n = len(part_pts)
        try:
            part_pts = trim_part_to_protrusion(obj_pts, part_pts, voxel_m)
        except GeometryError as exc:  # another view may show more of the body
            raise GeometryError(exc.problem, f"{object_id!r}: {exc.detail}") from None
        if len(part_pts) < min_points // 2:
            # what holds a mug on a hook sticks out of it: marked only on the wall or the rim,
            # the part was not seen (another view may show it)
            raise GeometryError(
                "part_not_found",
                f"the {part_class} region of {object_id!r} lies on its body: {len(part_pts)} of "
                f"{seen_part_n} points stick out of it")
    if grow_part and len(part_pts):
        part_pts = grow_part_to_protrusion(obj_pts, part_pts, voxel_m)
    if revolve_unseen:
        obj_pts = without_skirt(obj_pts, part_pts, voxel_m)
    seen_obj_pts = obj_pts
    body = None
    if revolve_unseen:
        is_part = (cKDTree(part_pts).query(obj_pts)[0] < voxel_m) if len(part_pts) \
            else np.zeros(len(obj_pts), bool)
        # fitted once, to the seen points: a refit to the completed cloud found other axes
        # (replayed live set-downs: vertical for a mug whose seen body lay 24 degrees off level)
        body = fit_body(obj_pts[~is_part], voxel_m, among_others=body_reach_m > 0)
        if body is not None and body_reach_m > 0:
            near = near_body(obj_pts, body, body_reach_m)
            obj_pts, is_part = obj_pts[near], is_part[near]
            seen_obj_pts = obj_pts
        obj_pts = voxelise(complete_by_revolution(obj_pts, voxel_m, keep_as_seen=is_part,
                                                  body=body), voxel_m)
    lo = np.minimum(sup_pts.min(0), obj_pts.min(0)) - workspace_margin_m
    hi = np.maximum(sup_pts.max(0), obj_pts.max(0)) + workspace_margin_m
    if np.any(hi - lo > MAX_WORKSPACE_M):
        raise GeometryError(
            "workspace_too_large",
            f"{object_id!r} and {supporter_id!r} span {np.round(hi - lo, 2).tolist()} m "
            f"(at most {MAX_WORKSPACE_M} m a side): are they near each other?")
    obstacles = {}
    # Depth points on the supporter's or the object's surface are those things, whatever mask
    # (or none) a view gave them: the rim a perceived mask leaves unmasked around a hook would
    # otherwise coat it as an obstacle, and a view that missed its mask would put a second hook
    # in its place. The object moves, so where it is now is no obstacle either.
    own = cKDTree(np.concatenate([sup_pts, seen_obj_pts]))
    for oid, chunks in other.items():
        pts = np.concatenate(chunks)
        pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
        pts = voxelise(pts, voxel_m)
        if len(pts):
            pts = pts[own.query(pts)[0] > OWN_SURFACE_VOXELS * voxel_m]
        if len(pts):
            obstacles[oid] = pts
    return SceneClouds(obj_pts, part_pts, sup_pts, obstacles, views=len(frames),
                       supporter_normals=cloud_normals(sup_pts, np.concatenate(sup),
                                                       np.concatenate(sup_normals), voxel_m),
                       body=body)


def cloud_normals(points: np.ndarray, seen: np.ndarray, seen_normals: np.ndarray,
                  voxel_m: float) -> np.ndarray:
    """Each of ``points`` gets the normal of the nearest seen point whose normal is known
    (NaN where none lies within two voxels: an edge pixel's neighbours were off the surface)."""
    known = ~np.isnan(seen_normals[:, 0])
    out = np.full((len(points), 3), np.nan)
    if not known.any() or not len(points):
        return out
    d, i = cKDTree(seen[known]).query(points, distance_upper_bound=2 * voxel_m)
    near = np.isfinite(d)
    out[near] = seen_normals[known][i[near]]
    return out


def facing_normals(frame: Frame, mask: np.ndarray, same_surface_m: float = 0.01) -> np.ndarray:
    """Unit surface normals of ``back_project(frame, mask)``'s points, in the same order, from
    the depth image, each turned to face the camera (``hanging.depth_normals``): so which
    side of a thin thing is its top is known - a rod seen from below shows its underside,
    whose normals point down. NaN where a neighbour lies off the surface or has no depth."""
    return depth_normals.facing_normals(frame.depth, frame.intrinsics, frame.camera_pose, mask,
                                        same_surface_m)


def held_points(obj_pts: np.ndarray, other: dict, contact_m: float, voxel_m: float,
                beneath_share: float = 0.8) -> np.ndarray:
    """The object's points that something else holds up: within ``contact_m`` of another
    object (not the surroundings) whose points there lie lower than them - at least
    ``beneath_share`` of them: beneath, not beside - axiom (17) read straight from the
    geometry. For an object that hangs now, this is the part its hook holds, seen or not by
    the learned part head. (A wall a hanging mug leans on has points above as well as below
    the mug's within 1 cm: any one lower point made 37 points of a mug's back "held" by the
    wall in one view, its hook 36; with 0.8 the wall holds 1, the hook 14.)"""
    held = np.zeros(len(obj_pts), bool)
    for oid, chunks in other.items():
        holder = voxelise(np.concatenate(chunks), voxel_m) if oid != SURROUNDINGS else ()
        if not len(holder) or not len(obj_pts):
            continue
        for i, near in enumerate(cKDTree(holder).query_ball_point(obj_pts, contact_m)):
            if near and np.mean(holder[near, 2] < obj_pts[i, 2] - voxel_m / 2) >= beneath_share:
                held[i] = True
    return obj_pts[held]


REST_BAND_M = 0.01  # of an object's lowest points, those that may be what it rests on


def trim_part_to_protrusion(obj_pts: np.ndarray, part_pts: np.ndarray, voxel_m: float) -> np.ndarray:
    """The perceived part without the points that lie on the object's body of revolution.

    A part that holds a mug on a hook is what sticks out of the mug - a handle - not its wall;
    perception marks some wall pixels too (part_learning/README.md: precision 0.35-0.64), and
    wall points in the part make the part look as wide as the mug, so no hook sticks out past
    it (``through_opening``). Per height slice along the fitted axis, part points no further
    out than the body's outer wall (90th percentile radius of the non-part points) plus one
    voxel are dropped (all of them, if the part lies on the body alone).

    No axis fitting within two voxels (too few points off the part, or a body seen too little
    to fit) raises ``body_not_fitted``: what sticks out cannot be told then, and keeping the
    part as perceived put a mug lying on the floor, its rim marked as the part, rim-first on
    a hook (live, full148 and full155: it rested there unhooked and was believed hung).
    """
    if len(part_pts) == 0:
        return part_pts
    on_part = cKDTree(part_pts).query(obj_pts)[0] < voxel_m
    body = obj_pts[~on_part]
    origin, axis, residual = symmetry_axis(body, voxel_m) if len(body) >= 30 else \
        (None, None, np.inf)
    if not residual <= 2 * voxel_m:
        # again without the lowest centimetre: where the object meets what it rests on, the
        # mask may run onto that (live, full217-218: a mug fallen to the floor, a fifth of its
        # points the floor's; the first failed re-solves fitted at 8.6 and 6.3 mm, and at 4.8
        # and 1.4 mm above the lowest centimetre)
        above = body[body[:, 2] > body[:, 2].min() + REST_BAND_M] if len(body) else body
        if len(above) >= 30:
            fit = symmetry_axis(above, voxel_m)
            if fit[2] <= 2 * voxel_m:
                body, (origin, axis, residual) = above, fit
    if not residual <= 2 * voxel_m:
        raise GeometryError(
            "body_not_fitted",
            f"no body of revolution fits the object off its part ({len(body)} points, axis "
            f"residual {residual * 1000:.1f} mm, at most {2 * voxel_m * 1000:.1f}): which of "
            f"the part sticks out of it cannot be told")
    return part_pts[beyond_wall(part_pts, body, origin, axis, voxel_m)]


def grow_part_to_protrusion(obj_pts: np.ndarray, part_pts: np.ndarray, voxel_m: float) -> np.ndarray:
    """The perceived part grown to the whole protrusion of the object it lies on.

    Perception may mark only a patch of a handle (on standing mugs the part head's pixels
    overlap the true handle by an IoU of 0.1-0.65, bench/parts.json and the demo report): too
    little for the solver to see the handle's opening. The learned part says *which* piece
    of the object holds it up; where that piece ends is geometry: the object's points
    further out from its symmetry axis than the body's wall (per height slice, the median
    radius plus two voxels), connected (1.8 voxels) to a part point, are added. Unchanged if
    no axis fits or nothing protrudes next to the part.
    """
    if len(part_pts) == 0 or len(obj_pts) < 30:
        return part_pts
    origin, axis, residual = symmetry_axis(obj_pts, voxel_m)
    if not np.isfinite(residual) or residual > 2 * voxel_m:
        return part_pts
    h, r = radial(obj_pts, origin, axis)
    step = 3 * voxel_m
    out = np.zeros(len(obj_pts), bool)
    for lo in np.arange(h.min(), h.max() + step, step):
        sel = (h >= lo) & (h < lo + step)
        if sel.sum() >= 4:
            out[sel] = r[sel] > np.median(r[sel]) + 2 * voxel_m
    prot = obj_pts[out]
    if len(prot) == 0:
        return part_pts
    graph = cKDTree(prot).sparse_distance_matrix(cKDTree(prot), 1.8 * voxel_m)
    _n, label = connected_components(graph, directed=False)
    seeded = np.unique(label[cKDTree(part_pts).query(prot)[0] <= 1.5 * voxel_m])
    grown = prot[np.isin(label, seeded)]
    return voxelise(np.concatenate([part_pts, grown]), voxel_m) if len(grown) else part_pts


def _slice_outer_radii(h: np.ndarray, r: np.ndarray, body: np.ndarray, step: float):
    """Slice edges along the axis from the body's lowest point, and per slice the 90th
    percentile radius of its body points (the outer wall; NaN under four points)."""
    edges = np.arange(h[body].min(), h[body].max() + step, step)
    outer = np.full(len(edges) - 1, np.nan)
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        sel = body & (h >= lo) & (h < hi)
        if sel.sum() >= 4:
            outer[i] = np.percentile(r[sel], 90)
    return edges, outer


def without_skirt(points: np.ndarray, part_points: np.ndarray, voxel_m: float,
                  skirt_voxels: float = 2.0, wider: float = 1.25) -> np.ndarray:
    """``points`` without the patch of the surface it stands on that its masks took in: points
    within ``skirt_voxels`` of the body's lowest end and further out than ``wider`` times its
    radius (the median over its slices), where a body of revolution stands (axis within 25
    degrees of vertical) and the points are not the part. Why: perceived masks of a mug on
    the floor took a ring of floor round its base (bench trials 1010 and 1021: out to 11 cm
    from the axis, on a 3.5 cm mug); its centre of mass then came out 14-20 mm too low, and
    every hang candidate swung."""
    if len(points) < 30:
        return points
    keep = (cKDTree(part_points).query(points)[0] < voxel_m) if len(part_points) else \
        np.zeros(len(points), bool)
    origin, axis, residual = symmetry_axis(points[~keep], voxel_m)
    if not np.isfinite(residual) or residual > 2 * voxel_m or abs(axis[2]) < np.cos(np.radians(25)):
        return points
    axis = axis if axis[2] > 0 else -axis
    h, r = radial(points, origin, axis)
    body = ~keep
    _edges, outer = _slice_outer_radii(h, r, body, 3 * voxel_m)
    if np.isnan(outer).all():
        return points
    skirt = body & (h < h[body].min() + skirt_voxels * voxel_m) & (r > wider * float(np.nanmedian(outer)))
    return points[~skirt]


def complete_by_revolution(points: np.ndarray, voxel_m: float, step_deg: float = 30.0,
                           keep_as_seen: np.ndarray | None = None,
                           body: BodyFit | None = None) -> np.ndarray:
    """Add the hidden side of the body by revolving its visible points around the symmetry axis
    (``body``'s, else fitted to the points not in ``keep_as_seen``).

    Per height slice, points no further out than the slice's median radius plus one voxel are
    the body (outer wall, inner wall, bottom) and are revolved; points further out (a handle)
    and points flagged in ``keep_as_seen`` (the perceived part) stay as seen. If no axis fits
    within 2 voxels, the cloud is returned unchanged.
    """
    if len(points) < 30:
        return points
    keep = np.zeros(len(points), bool) if keep_as_seen is None else keep_as_seen
    if body is None:
        body = fit_body(points[~keep], voxel_m)
    if body is None:
        return points
    origin, axis = body.origin, body.axis
    rel = points - origin
    h = rel @ axis
    r = np.linalg.norm(rel - np.outer(h, axis), axis=1)
    body = np.zeros(len(points), dtype=bool)
    edges = np.arange(h.min(), h.max() + 3 * voxel_m, 3 * voxel_m)
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (h >= lo) & (h < hi) & ~keep
        if sel.sum() < 4:
            continue
        body[sel] = r[sel] <= np.median(r[sel]) + voxel_m
    copies = [points]
    for angle in np.deg2rad(np.arange(step_deg, 360.0, step_deg)):
        rot = Rotation.from_rotvec(axis * angle).as_matrix()
        copies.append((rel[body] @ rot.T) + origin)
    return np.concatenate(copies)


def top_height(points: np.ndarray, voxel_m: float, min_neighbours: int = 3) -> float:
    """Height of the highest point that has ``min_neighbours`` others within 2 voxels.

    The plain maximum follows a stray pixel; a high percentile misses a thin top: a hanging
    mug's highest part is its handle, and the 98th percentile lay 3-4 cm below it (so the
    gripper, which the robot puts above the top, was planned that much too low)."""
    order = np.argsort(points[:, 2])[::-1]
    tree = cKDTree(points)
    for i in order[: max(1, len(points) // 20)]:
        if len(tree.query_ball_point(points[i], 2 * voxel_m)) > min_neighbours:
            return float(points[i, 2])
    return float(np.percentile(points[:, 2], 95))


def mass_centre(points: np.ndarray, voxel_m: float, part_points: np.ndarray | None = None,
                rod_thickness_m: float = 0.008, wall_fraction: float = 0.125) -> np.ndarray:
    """Centre of mass of a thin-walled body of revolution (a mug), from its surface samples.

    The centroid of surface samples puts the centre of mass too high: a mug's bottom is solid
    and its walls are thin. Along the fitted symmetry axis, turned so that the closed end (the
    base) is its low end, each 3-voxel slice gets the volume of a ring of the wall's thickness
    inside its outer radius, and the base is a disc as thick as the wall; points off the body
    (the handle) count as a rod of ``rod_thickness_m``. The wall is ``wall_fraction`` of the
    radius, not measured: for a shell and a base of one thickness the body's centre does not
    depend on it (only the handle's share does), and the inner wall's radius, which this once
    took from the points, came from points near the axis too: on bench views the body was
    then nearly solid and the centre 11-14 mm too high in 5 of 15 trials (now: median 4-5, at
    most 6 mm from PhysX's centre of mass). With neither end told apart (``toward_base``), the
    lower end is taken for the base. Without a confident axis: the samples' centroid.
    """
    if len(points) < 30:
        return points.mean(0)
    is_part = np.zeros(len(points), bool)
    if part_points is not None and len(part_points):
        is_part = cKDTree(part_points).query(points)[0] < voxel_m
    body = ~is_part
    origin, axis, residual = symmetry_axis(points[body], voxel_m)
    if not np.isfinite(residual) or residual > 2 * voxel_m:
        return points.mean(0)
    axis = -toward_base(points[body], origin, axis)  # from the base up
    h, r = radial(points, origin, axis)
    step = 3 * voxel_m
    base = float(h[body].min())
    edges, outer = _slice_outer_radii(h, r, body, step)
    big = float(np.nanmedian(outer))
    wall = wall_fraction * big
    masses, heights = [], []
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        if np.isnan(outer[i]):
            continue
        solid = float(np.clip(base + wall - lo, 0.0, step))  # part of the slice in the base
        ring = outer[i] ** 2 - max(outer[i] - wall, 0.0) ** 2
        masses += [np.pi * outer[i] ** 2 * solid, np.pi * ring * (step - solid)]
        heights += [lo + solid / 2, lo + solid + (step - solid) / 2]
    masses, heights = np.array(masses), np.array(heights)
    total = masses.sum()
    centre = origin + axis * float((masses * heights).sum() / total)
    off_body = points[~body] if is_part.any() else points[r > big + 1.5 * voxel_m]
    if len(off_body):
        # a rod's volume per area of its surface is thickness / 4; half of it is seen
        rod = len(off_body) * voxel_m ** 2 * rod_thickness_m / 4 * 2
        centre = (centre * total + off_body.mean(0) * rod) / (total + rod)
    return centre


def inside_hull(hull, point: np.ndarray, keep: float = 0.9) -> np.ndarray:
    """``point`` if it lies strictly inside the convex ``hull`` (a trimesh), else the point
    ``keep`` of the way from the hull's centre of mass to where the segment between them
    leaves the hull. Raises ValueError for a hull with no inside (flat)."""
    normals, centres = hull.face_normals, hull.triangles_center
    c0 = np.asarray(hull.center_mass, float)
    a = np.einsum("ij,ij->i", c0 - centres, normals)  # < 0 on every face: c0 is inside
    if not np.all(a < 0):
        raise ValueError("the convex hull has no inside")
    b = (np.asarray(point, float) - c0) @ normals.T
    out = b > 0
    t_exit = float(np.min(-a[out] / b[out])) if out.any() else np.inf
    if t_exit > 1.0:
        return np.asarray(point, float)
    return c0 + keep * t_exit * (np.asarray(point, float) - c0)


def stable_poses(points: np.ndarray, centre_of_mass: np.ndarray):
    """trimesh's resting poses of the convex hull of ``points`` (transforms, probabilities),
    with the centre of mass first brought strictly inside the hull (``inside_hull``).

    trimesh samples centres of mass around the given one and keeps those inside the hull; with
    no spread (sigma 0) it loops for ever on one outside it or on its surface. A view of one
    side of a mug puts the body's axis, and so its centre of mass (``mass_centre``), on or past
    the seen points' hull: live, the pose solver hung in a set-down (runs full120, full122).
    """
    hull = trimesh.PointCloud(points).convex_hull
    return trimesh.poses.compute_stable_poses(hull, center_mass=inside_hull(hull, centre_of_mass))

"""Turn a contact mask into a part label (pure: numpy, scipy, OpenCV).

Perception's contact mask marks only the object's pixels that lie within a few millimetres of
the supporter. The functional part is more than that: it is the piece of the object's surface
*connected to* the contact that carries the load. We take it to be the set of object pixels
whose geodesic distance over the object's visible surface from the contact pixels is at most
``radius_m``. Distances are measured in 3D (back-projected with depth and intrinsics) along
4-connected pixel neighbours; a step longer than ``max_step_m`` (plus two pixel footprints) is a depth discontinuity and
is not crossed, so growth never jumps from the part onto a surface behind or in front of it.

Why geodesic and not Euclidean: a Euclidean ball around the contact on a mug handle takes in
the body wall right behind the handle; over the surface that wall is farther away.

Not every contact pixel carries the load. Axiom (17) of the paper defines the part by a
contact *with the supporter below it*: a hook's tip that merely grazes the mug's body, or
touches the side of the handle, does not hold the mug up. ``load_bearing`` keeps the contact
pixels with supporter points below them (in a downward cone, in the world frame given by
the camera pose) and the growth starts from those only. Measured on 12 random hook scenes,
8 views each: without this filter 31 % of the grown label lay on the true handle.

The whole-object network is least sure where two objects meet, and that is where a label
starts: on a mug hanging on a hook it often gives the rod through the handle to the mug, the
rod is within millimetres of the hook, and the label grows along it. With
``cfg.label_unlike_supporter`` the label pixels whose colour is the supporter's rather than
the supportee's are taken back (``perception.parts.colour_unlike``), and a view in which the
two look alike (a dark mug on a dark hook; a piece of hook the network calls a mug) gives no
label: there the label cannot be told from the hook at all.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from hanging.pixels import mask_pixels
from hanging.schema import CameraIntrinsics, Frame, Pose
from services.perception.geometry import camera_to_world, mask_points
from services.perception.parts import colour_unlike, cut_to_protrusion


def back_project(depth: np.ndarray, k: CameraIntrinsics) -> np.ndarray:
    """(H, W, 3) camera-frame points, metres (OpenCV axes)."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    z = depth.astype(np.float32)
    return np.stack([(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z], axis=-1)


def geodesic_part(depth: np.ndarray, k: CameraIntrinsics, object_mask: np.ndarray,
                  contact_mask: np.ndarray, radius_m: float = 0.04,
                  max_step_m: float = 0.01) -> np.ndarray:
    """The part label: object pixels within ``radius_m`` of the contact, over the surface."""
    valid = object_mask & (depth > 0)
    seeds = contact_mask & valid
    if not seeds.any():
        return np.zeros_like(object_mask, dtype=bool)
    idx = -np.ones(depth.shape, dtype=np.int64)
    ys, xs = mask_pixels(valid)
    idx[ys, xs] = np.arange(ys.size)
    pts = back_project(depth, k)[ys, xs]
    rows, cols, weights = [], [], []
    for dy, dx in ((0, 1), (1, 0)):
        a = idx[: depth.shape[0] - dy, : depth.shape[1] - dx]
        b = idx[dy:, dx:]
        both = (a >= 0) & (b >= 0)
        ia, ib = a[both], b[both]
        d = np.linalg.norm(pts[ia] - pts[ib], axis=1)
        # A pixel's own footprint (z / f) is not a discontinuity: allow two of them on top.
        keep = d <= max_step_m + 2.0 * pts[ia, 2] / k.fx
        rows.append(ia[keep])
        cols.append(ib[keep])
        weights.append(np.maximum(d[keep], 1e-6))  # zero weights would read as "no edge"
    r, c, wgt = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
    graph = coo_matrix((wgt, (r, c)), shape=(ys.size, ys.size)).tocsr()
    sources = idx[seeds]
    dist = dijkstra(graph, directed=False, indices=sources, min_only=True, limit=radius_m)
    part = np.zeros_like(object_mask, dtype=bool)
    part[ys, xs] = np.isfinite(dist) & (dist <= radius_m)
    return part


def load_bearing(depth: np.ndarray, k: CameraIntrinsics, camera_pose: Pose, contact_mask: np.ndarray,
                 supporter_mask: np.ndarray, radius_m: float = 0.015, cone_deg: float = 50.0,
                 min_drop_m: float = 0.002, max_supporter_points: int = 4000) -> np.ndarray:
    """Contact pixels with a supporter point below them: within ``radius_m``, at least
    ``min_drop_m`` lower, inside a downward cone of half-angle ``cone_deg`` (world z is up)."""
    out = np.zeros_like(contact_mask, dtype=bool)
    cam_p, flat_p = mask_points(contact_mask, depth, k)
    cam_q, _ = mask_points(supporter_mask, depth, k)
    if len(cam_p) == 0 or len(cam_q) == 0:
        return out
    if len(cam_q) > max_supporter_points:  # evenly thinned: every n-th pixel
        cam_q = cam_q[:: int(np.ceil(len(cam_q) / max_supporter_points))]
    p = camera_to_world(cam_p, camera_pose)
    q = camera_to_world(cam_q, camera_pose)
    tree = cKDTree(q)
    cos_cone = np.cos(np.radians(cone_deg))
    keep = np.zeros(len(p), dtype=bool)
    for i, near in enumerate(tree.query_ball_point(p, radius_m)):
        if not near:
            continue
        d = p[i] - q[near]  # from the supporter point up to the contact point
        drop = d[:, 2]
        keep[i] = bool(np.any((drop >= min_drop_m) & (drop >= cos_cone * np.linalg.norm(d, axis=1))))
    out.ravel()[flat_p[keep]] = True
    return out


def part_label(frame: Frame, contact: np.ndarray, supportee: np.ndarray, supporter: np.ndarray,
               cfg) -> tuple[np.ndarray | None, str]:
    """The part label of one view (``cfg``: PartLearningConfig), or None and why not
    (``no_load_bearing``, ``looks_like_supporter``, ``part_too_small``): the load-bearing
    contact pixels (axiom 17: the supporter *below* the part), grown over the surface, cut to
    the protrusion of the supportee's body they lie on (``cfg.label_to_protrusion``), less
    what looks like the supporter (``cfg.label_unlike_supporter``)."""
    bearing = load_bearing(frame.depth, frame.intrinsics, frame.camera_pose, contact, supporter,
                           cfg.bearing_radius_m, cfg.bearing_cone_deg)
    if not bearing.any():
        return None, "no_load_bearing"
    part = geodesic_part(frame.depth, frame.intrinsics, supportee, bearing, cfg.part_radius_m,
                         cfg.part_max_step_m)
    if cfg.label_to_protrusion:
        part = cut_to_protrusion(part, supportee, frame.depth, frame.intrinsics,
                                 frame.camera_pose)[0] & supportee
    if cfg.label_unlike_supporter:
        part = colour_unlike(frame.rgb, part, supportee, supporter, cfg.colour_neighbours,
                             cfg.colour_lightness_weight, cfg.colour_separation_min)
        if part is None:
            return None, "looks_like_supporter"
    if part.sum() < cfg.min_part_px:
        return None, "part_too_small"
    return part, ""

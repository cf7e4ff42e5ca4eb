"""Patches of a wall or the floor that the network labels as a thing (pure).

A mug is round: one that touches the wall meets the wall's plane along a line, and even a mug
lying on the floor has most of its surface centimetres above it. A "mug" segment whose points
lie nearly all (``min_share``) within ``within_m`` of the plane of a wall or floor segment of
the same frame is a patch of that wall or floor, mislabelled where its colour or shading
resembles a mug's, unless more than ``off_share`` of them lie farther than ``off_m`` from every
such plane. Its pixels go back to the wall or floor segment.

Why: live (full143), such a patch of the wall 8 cm below a free hook made the hook "taken",
and the trial hung nothing; the same patches at hooks, tables and mugs on the floor were
24 of 39 false mug segments on 120 views of the demo scene, none of 384 true mug segments
lost (those had at most 6 % of their points within 1 cm of the wall's plane, 50 % of the
floor's; docs/history.md, session 36).

Why the second test (session 53): a mug standing on the floor seen from above shows mostly
its inside bottom, a few millimetres above the floor's plane, and the network's mug there
went back to the floor (parts bench: two of the sixteen segments folded on 60 views, each a
real mug, its handle lost). Its rim stands 8-10 cm above the floor: 25-27 % of its points lay
farther than 3 cm from every plane, against at most 1.5 % of the fourteen true patches'.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hanging.schema import CameraIntrinsics

from .contact import WHOLE_PLANE_MIN_SHARE, flat_plane
from .geometry import mask_points
from .segmentation import STUFF_CLASSES, Segment

THING_POINTS = 400  # of a segment tested: its share near a plane to about 2 %
# of a wall or floor, to fit its plane, refitted once without the points far off it (a hook's
# plate): 2000 points and three refits took 1.2 ms a plane, this 0.2-0.4 ms
PLANE_POINTS, PLANE_ROUNDS = 500, 1


def reclaim_stuff_patches(segs: list[Segment], depth: np.ndarray, intrinsics: CameraIntrinsics,
                          classes: tuple[str, ...], within_m: float = 0.01,
                          min_share: float = 0.7, off_m: float = 0.03,
                          off_share: float = 0.1) -> list[Segment]:
    """``segs`` with each segment of ``classes`` that lies on a wall's or the floor's plane
    folded into that segment. Planes are fitted in the camera frame, once per frame."""
    if not classes or not any(s.class_name in classes for s in segs):
        return segs
    planes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for i, s in enumerate(segs):
        if s.class_name in STUFF_CLASSES:
            plane = flat_plane(mask_points(s.mask, depth, intrinsics, PLANE_POINTS)[0],
                               PLANE_ROUNDS, WHOLE_PLANE_MIN_SHARE)
            if plane is not None:
                planes[i] = plane
    if not planes:
        return segs
    folded: dict[int, np.ndarray] = {}  # plane segment index -> the patches it takes back
    out: list[int] = []
    for i, s in enumerate(segs):
        host = _host_plane(s, depth, intrinsics, planes, within_m, min_share, off_m, off_share) \
            if s.class_name in classes else None
        if host is None:
            out.append(i)
        else:
            folded[host] = folded.get(host, np.zeros_like(s.mask)) | s.mask
    result = []
    for i in out:
        s = segs[i]
        if i in folded:
            mask = s.mask | folded[i]
            s = replace(s, mask=mask, area=int(mask.sum()))
        result.append(s)
    return result


def _host_plane(s: Segment, depth, intrinsics, planes, within_m: float, min_share: float,
                off_m: float, off_share: float):
    """The plane segment ``s`` lies on (the one nearest most of its points), or None."""
    pts = mask_points(s.mask, depth, intrinsics, THING_POINTS)[0]
    if len(pts) == 0:
        return None
    off = {i: np.abs((pts - c) @ n) for i, (c, n) in planes.items()}
    near = {i: d <= within_m for i, d in off.items()}
    on_any = np.logical_or.reduce(list(near.values()))
    off_all = np.logical_and.reduce([d > off_m for d in off.values()])
    if on_any.mean() < min_share or off_all.mean() > off_share:
        return None
    return max(near, key=lambda i: int(near[i].sum()))


"""Vertical order at a contact, from the local surface of each object there (pure).

The theory of support needs to know which of two touching things can push the other up: by
axiom (9) a supporter is below what it supports. Touching a wall, or a mug beside another
mug, is a contact at the side: the surface there is vertical and cannot exert an upward
force. For each object of a touching pair the points of its surface near the contact are
fitted with a plane (principal components, world frame):

* plane nearly horizontal (normal within ``flat_deg`` of vertical) and its contact lower than
  the other's: ``below o s`` (a table under a mug);
* plane nearly vertical (normal within ``side_deg`` of horizontal): ``-below o s`` (o is
  beside s, not below it; a wall);
* a thin or curved piece (a hook's bar: no plane fits, one principal axis dominates), or a
  slanted plane: nothing is said (the reasoner abduces the supporter, axiom 1).
"""

from __future__ import annotations

import numpy as np

from hanging.schema import CameraIntrinsics, Pose

from .geometry import camera_to_world, mask_points

NEAR_M = 0.03  # surface points within this of the contact are its local surface
MIN_POINTS = 12
FLAT_DEG = 25.0  # normal this close to vertical: a horizontal surface
SIDE_DEG = 25.0  # normal this close to horizontal: a vertical surface
PLANAR = 0.05  # smallest / middle eigenvalue below this: the points lie on a plane
LINEAR = 0.15  # middle / largest eigenvalue below this: a bar, no plane to speak of


def _world(mask: np.ndarray, depth: np.ndarray, intr: CameraIntrinsics, pose: Pose) -> np.ndarray:
    pts, _ = mask_points(mask, depth, intr)
    return camera_to_world(pts, pose)


def surface_kind(points: np.ndarray) -> str:
    """"flat", "side" or "" for a patch of surface points (N, 3), world frame (z up)."""
    if len(points) < MIN_POINTS:
        return ""
    centred = points - points.mean(axis=0)
    values, vectors = np.linalg.eigh(centred.T @ centred / len(points))  # ascending
    small, middle, large = np.maximum(values, 1e-12)
    if middle / large < LINEAR or small / middle > PLANAR:
        return ""
    tilt = np.degrees(np.arccos(min(1.0, abs(float(vectors[2, 0])))))  # normal vs vertical
    if tilt <= FLAT_DEG:
        return "flat"
    if tilt >= 90.0 - SIDE_DEG:
        return "side"
    return ""


def vertical_order(mask_s: np.ndarray, mask_o: np.ndarray, contact_s: np.ndarray,
                   contact_o: np.ndarray, depth: np.ndarray, intr: CameraIntrinsics,
                   pose: Pose) -> list[tuple[str, str, bool]]:
    """Evidence of vertical order for touching s and o, as (lower, upper, negated) pairs in
    terms of "s"/"o": ("o", "s", False) says o is below s; ("o", "s", True) o is not."""
    cs, co = _world(contact_s, depth, intr, pose), _world(contact_o, depth, intr, pose)
    if len(cs) == 0 or len(co) == 0:
        return []
    where = np.concatenate([cs, co]).mean(axis=0)
    out = []
    for me, other, mask, mine, theirs in (("o", "s", mask_o, co, cs), ("s", "o", mask_s, cs, co)):
        pts = _world(mask, depth, intr, pose)
        kind = surface_kind(pts[np.linalg.norm(pts - where, axis=1) <= NEAR_M])
        if kind == "side":
            out.append((me, other, True))
        elif kind == "flat" and mine[:, 2].mean() < theirs[:, 2].mean():
            out.append((me, other, False))
    return out

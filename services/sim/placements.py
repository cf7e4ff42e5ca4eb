"""New start placements for a scene file: the same room, the loose objects put down anew.

A scene file fixes every pose, so ``reset`` without a seed starts it again exactly. With a
seed, the movable objects that *rest* on a table or on the floor (not those hanging from a
hook) are put down again: on a table anywhere on its top, on the floor within
``FLOOR_SHIFT_M`` of where the file put them, each turned to a random heading about the
vertical (a mug's handle then faces anywhere). Hanging objects, static ones and the robot
stay. Placements keep ``CLEARANCE_M`` between the movable objects' footprints (vertical
cylinders around their points) and are drawn from ``numpy.random.default_rng(seed)``: the same seed
gives the same room.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from hanging.schema import Pose

from . import poses
from .scene import Scene

REST_TOLERANCE_M = 0.02  # an object whose lowest point is this close to a top rests on it
TABLE_MARGIN_M = 0.03  # footprints stay this far inside a table's edge
FLOOR_SHIFT_M = 0.08
CLEARANCE_M = 0.02
TRIES = 60


def rearranged(scene: Scene, seed: int, geometry_points) -> Scene:
    """``scene`` with its resting movable objects placed anew; ``geometry_points(spec)`` gives
    an object's points in its own frame (for footprints and heights)."""
    rng = np.random.default_rng(seed)
    world = {o.id: poses.transform_points(o.pose, geometry_points(o)) for o in scene.objects}
    tops = [_top(world[o.id]) for o in scene.objects if o.cls == "Table" and o.body == "static"]
    footprints = {o.id: _footprint(world[o.id]) for o in scene.objects}
    placed: dict[str, Pose] = {}
    movable = {o.id for o in scene.objects if o.body == "dynamic"}
    for o in scene.objects:
        if o.body != "dynamic":
            continue
        pts = world[o.id]
        low = float(pts[:, 2].min())
        centre, radius = footprints[o.id][0], footprints[o.id][1]
        table = next((t for t in tops if abs(low - t[0]) <= REST_TOLERANCE_M
                      and np.all(centre >= t[1]) and np.all(centre <= t[2])), None)
        if table is None and low > REST_TOLERANCE_M:
            continue  # hanging (or lying on something else): leave it where it is
        for _ in range(TRIES):
            if table is not None:
                lo, hi = table[1] + radius + TABLE_MARGIN_M, table[2] - radius - TABLE_MARGIN_M
                if np.any(lo > hi):
                    break
                xy = rng.uniform(lo, hi)
            else:
                xy = centre + rng.uniform(-FLOOR_SHIFT_M, FLOOR_SHIFT_M, 2)
            yaw = float(rng.uniform(0.0, 360.0))
            if _clear(o.id, xy, radius, pts, footprints, movable):
                placed[o.id] = _moved(o.pose, centre, xy, yaw)
                footprints[o.id] = (xy, radius, footprints[o.id][2])
                break
    if not placed:
        return scene
    objects = tuple(replace(o, pose=placed[o.id]) if o.id in placed else o for o in scene.objects)
    return replace(scene, objects=objects, name=f"{scene.name} (placements seed {seed})")


def _top(pts: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """A table's top height and the xy corners of its top surface."""
    z = float(pts[:, 2].max())
    surface = pts[pts[:, 2] >= z - 0.03, :2]
    return z, surface.min(axis=0), surface.max(axis=0)


def _footprint(pts: np.ndarray) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Centre (xy), radius and height range of the vertical cylinder around ``pts``."""
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    centre = (lo + hi) / 2.0
    radius = float(np.linalg.norm(pts[:, :2] - centre, axis=1).max())
    return centre, radius, (float(pts[:, 2].min()), float(pts[:, 2].max()))


def _clear(oid: str, xy: np.ndarray, radius: float, pts: np.ndarray, footprints: dict,
           movable: set[str]) -> bool:
    """No other movable object's footprint at the same heights comes within ``CLEARANCE_M``.
    Static objects are not checked: a table top is clear by construction and a floor
    placement stays near where the file put it, clear of the room."""
    z0, z1 = float(pts[:, 2].min()), float(pts[:, 2].max())
    for other, (c, r, (oz0, oz1)) in footprints.items():
        if other == oid or other not in movable or oz1 < z0 or oz0 > z1:
            continue
        if np.linalg.norm(np.asarray(c) - xy) < radius + r + CLEARANCE_M:
            return False
    return True


def _moved(pose: Pose, centre: np.ndarray, xy: np.ndarray, yaw_deg: float) -> Pose:
    """``pose`` turned by ``yaw_deg`` about the vertical through ``centre`` and moved so that
    ``centre`` comes to ``xy``."""
    turn = Rotation.from_euler("z", yaw_deg, degrees=True)
    p = np.asarray(pose.position, dtype=float)
    c = np.array([centre[0], centre[1], p[2]])
    new_p = turn.apply(p - c) + np.array([xy[0], xy[1], p[2]])
    return poses.make_pose(tuple(new_p), turn * poses.rotation(pose))

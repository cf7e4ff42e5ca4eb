"""Collision geometry for the pose solver: a voxel grid (broad phase) and python-fcl boxes.

Every voxel of a cloud becomes an axis-aligned box (in the cloud's own frame); obstacle boxes
are grown by the clearance, so "no overlap" means the moved object stays ``clearance_m`` away
from every seen obstacle surface.
"""

from __future__ import annotations

import fcl
import numpy as np

_CUBE_CORNERS = np.array(
    [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)], dtype=np.float64
)
_CUBE_FACES = np.array(
    [
        [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
        [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
    ],
    dtype=np.int64,
)


def box_model(centres: np.ndarray, size: float) -> fcl.BVHModel:
    """One fcl BVH mesh made of a cube of edge ``size`` around every centre."""
    n = len(centres)
    verts = (centres[:, None, :] + _CUBE_CORNERS[None] * size).reshape(-1, 3)
    faces = (_CUBE_FACES[None] + 8 * np.arange(n)[:, None, None]).reshape(-1, 3)
    model = fcl.BVHModel()
    model.beginModel(len(verts), len(faces))
    model.addSubModel(verts, faces)
    model.endModel()
    return model


class FclChecker:
    """Exact overlap check of a moved object (voxel boxes) against static obstacle boxes."""

    def __init__(self, object_rel: np.ndarray, obstacle_points: np.ndarray, voxel_m: float,
                 clearance_m: float) -> None:
        self._object = fcl.CollisionObject(box_model(object_rel, voxel_m))
        self._env = fcl.CollisionObject(box_model(obstacle_points, voxel_m + 2 * clearance_m))
        self.queries = 0

    def clearance(self, rotation: np.ndarray, translation: np.ndarray) -> float:
        """Distance between object and obstacles in metres; negative (-1e-3) when they overlap."""
        self.queries += 1
        self._object.setTransform(fcl.Transform(rotation, translation))
        if fcl.collide(self._object, self._env, fcl.CollisionRequest(), fcl.CollisionResult()):
            return -1e-3
        result = fcl.DistanceResult()
        return float(fcl.distance(self._object, self._env, fcl.DistanceRequest(), result))


class VoxelGrid:
    """Occupancy of obstacle points on a regular grid; cells outside count as free."""

    def __init__(self, points: np.ndarray, voxel_m: float, pad_m: float = 0.0) -> None:
        self.voxel = voxel_m
        self.origin = points.min(0) - pad_m
        idx = self.index(points)
        self.shape = idx.max(0) + 1 + int(np.ceil(pad_m / voxel_m))
        self.occupied = np.zeros(tuple(self.shape), dtype=bool)
        self.occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True

    def index(self, points: np.ndarray) -> np.ndarray:
        return np.rint((points - self.origin) / self.voxel).astype(np.int64)

    def position(self, idx: np.ndarray) -> np.ndarray:
        return self.origin + idx * self.voxel

    def hits(self, idx: np.ndarray) -> np.ndarray:
        """Occupied flags for integer cells of any leading shape (..., 3)."""
        inside = np.all((idx >= 0) & (idx < self.shape), axis=-1)
        out = np.zeros(idx.shape[:-1], dtype=bool)
        sel = idx[inside]
        out[inside] = self.occupied[sel[:, 0], sel[:, 1], sel[:, 2]]
        return out

"""Collision geometry for the pose solver: a voxel grid (broad phase) and python-fcl boxes.

Every voxel of a cloud becomes an axis-aligned box (in the cloud's own frame) of edge
``BOX_FRACTION * voxel``; obstacle boxes are grown by the clearance, so "no overlap" means the
moved object stays ``clearance_m`` away from every seen obstacle surface sample.
"""

from __future__ import annotations

import fcl
import numpy as np
from scipy.ndimage import binary_dilation, generate_binary_structure
from scipy.spatial import cKDTree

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


BOX_FRACTION = 0.6  # fcl box edge per voxel


class FclChecker:
    """Exact overlap check of a moved object (voxel boxes) against static obstacle boxes."""

    def __init__(self, object_rel: np.ndarray, obstacle_points: np.ndarray, voxel_m: float,
                 clearance_m: float) -> None:
        # Boxes are smaller than a voxel: a point is a sample *on* a surface, and a full voxel box
        # would thicken every surface by half a voxel on each side, closing handle holes.
        edge = BOX_FRACTION * voxel_m
        self._object = fcl.CollisionObject(box_model(object_rel, edge))
        self._env = fcl.CollisionObject(box_model(obstacle_points, edge + 2 * clearance_m))
        self._object_rel = object_rel
        self._env_tree = cKDTree(obstacle_points)
        self._gap = edge + clearance_m  # centre distance at which two boxes touch (face on)
        self.queries = 0

    def clearance(self, rotation: np.ndarray, translation: np.ndarray) -> float:
        """Free distance between object and obstacles in metres; < 0 when fcl finds overlap.

        The overlap decision is fcl's (box meshes); the reported margin is the nearest
        voxel-centre distance minus one voxel and the clearance (fcl's own BVH distance query
        takes ~100 ms on these box soups, too slow for a search).
        """
        self.queries += 1
        self._object.setTransform(fcl.Transform(rotation, translation))
        centres = self._object_rel @ rotation.T + translation
        margin = float(self._env_tree.query(centres)[0].min()) - self._gap
        if fcl.collide(self._object, self._env, fcl.CollisionRequest(), fcl.CollisionResult()):
            return min(margin, -1e-4)
        return max(margin, 1e-5)


class VoxelGrid:
    """Occupancy of obstacle points on a regular grid, padded so lookups never leave it.

    ``pad_m`` must cover how far a moved object can reach beyond the obstacles' bounding box;
    cells beyond the padding are clipped to the border (which is free).
    """

    def __init__(self, points: np.ndarray, voxel_m: float, pad_m: float = 0.0) -> None:
        self.voxel = voxel_m
        pad = int(np.ceil(pad_m / voxel_m)) + 1
        self.origin = points.min(0) - pad * voxel_m
        idx = self.index(points)
        self.shape = idx.max(0) + 1 + pad
        occupied = np.zeros(tuple(self.shape), dtype=bool)
        occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        # Grow by one cell (6 neighbours): two points in neighbouring cells can be closer than a voxel,
        # which the exact fcl check would call an overlap; the broad phase must not let them by.
        occupied = binary_dilation(occupied, generate_binary_structure(3, 1))
        self.flat = occupied.ravel()
        self.strides = np.array([self.shape[1] * self.shape[2], self.shape[2], 1], dtype=np.int64)

    def index(self, points: np.ndarray) -> np.ndarray:
        return np.rint((points - self.origin) / self.voxel).astype(np.int64)

    def position(self, idx: np.ndarray) -> np.ndarray:
        return self.origin + idx * self.voxel

    def linear(self, idx: np.ndarray) -> np.ndarray:
        """Flat cell numbers; cells outside the grid map to cell 0 (a free corner)."""
        inside = np.all((idx >= 0) & (idx < self.shape), axis=-1)
        return np.where(inside, idx @ self.strides, 0)

    def hits(self, idx: np.ndarray) -> np.ndarray:
        """Occupied flags for integer cells of any leading shape (..., 3)."""
        return self.flat[self.linear(idx)]

    def hits_offsets(self, cells: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """(len(offsets),) bool: does the cell set moved by each offset touch an obstacle?

        Checks a sample of the cells first and the rest only for offsets still free; relative
        cells plus offsets must stay inside the padded grid (the caller's ``pad_m``).
        """
        lin_cells = cells @ self.strides
        lin_off = offsets @ self.strides
        n = len(self.flat)
        hit = np.zeros(len(offsets), dtype=bool)
        step = max(1, len(cells) // 256)
        for part in (lin_cells[::step], lin_cells):
            todo = np.nonzero(~hit)[0]
            if len(todo) == 0:
                break
            lin = np.clip(lin_off[todo, None] + part[None, :], 0, n - 1)
            hit[todo] = self.flat[lin].any(axis=1)
        return hit

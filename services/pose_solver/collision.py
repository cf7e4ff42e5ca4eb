"""Collision geometry for the pose solver: a voxel grid (broad phase) and python-fcl blobs.

Every point of a (voxelised) cloud becomes a small icosahedron of radius half a voxel, in the
cloud's own frame; obstacle blobs are grown by the clearance, so "no overlap" means the moved
object's surface samples stay a voxel plus ``clearance_m`` away from every seen obstacle sample.
"""

from __future__ import annotations

import fcl
import numpy as np
import trimesh
from scipy.ndimage import binary_dilation, generate_binary_structure
from scipy.spatial import cKDTree

_ICO = trimesh.creation.icosahedron()  # unit circumradius, 20 faces: a near-isotropic blob
_ICO_VERTS = np.array(_ICO.vertices, dtype=np.float64)
_ICO_FACES = np.array(_ICO.faces, dtype=np.int64)


def blob_model(centres: np.ndarray, radius: float) -> fcl.BVHModel:
    """One fcl BVH mesh made of an icosahedron of circumradius ``radius`` around every centre."""
    n = len(centres)
    verts = (centres[:, None, :] + _ICO_VERTS[None] * radius).reshape(-1, 3)
    faces = (_ICO_FACES[None] + len(_ICO_VERTS) * np.arange(n)[:, None, None]).reshape(-1, 3)
    model = fcl.BVHModel()
    model.beginModel(len(verts), len(faces))
    model.addSubModel(verts, faces)
    model.endModel()
    return model


class FclChecker:
    """Exact overlap check of a moved object against static obstacles, both as fcl blob meshes.

    Only samples that can matter go into fcl: object samples within reach of some obstacle
    sample at the queried pose, and the obstacle samples near those. Samples further apart than
    two blob radii plus the clearance cannot overlap, so this is exact, and it keeps each fcl
    model to a few hundred blobs (a BVH of the whole mug, 150k triangles, takes 0.6 s to build).
    """

    def __init__(self, object_rel: np.ndarray, obstacle_points: np.ndarray, voxel_m: float,
                 clearance_m: float) -> None:
        # Each point is a sample on a surface spaced about a voxel from its neighbours; a blob of
        # radius half a voxel closes the gaps between samples without thickening the surface
        # more than needed (full voxel boxes closed handle holes: their corners reach 0.87 vox).
        self.radius = 0.5 * voxel_m
        self.clearance = clearance_m
        self._object_rel = object_rel
        self._env = obstacle_points
        self._env_tree = cKDTree(obstacle_points)
        self._gap = 2 * self.radius + clearance_m  # centre distance at which two blobs touch
        self.queries = 0

    def clearance_at(self, rotation: np.ndarray, translation: np.ndarray) -> float:
        """Free distance between object and obstacles in metres; < 0 when fcl finds overlap.

        The overlap decision is fcl's; the reported margin is the nearest sample-centre
        distance minus the touching distance (two blob radii plus the clearance).
        """
        self.queries += 1
        centres = self._object_rel @ rotation.T + translation
        reach = 2 * self._gap
        d, _ = self._env_tree.query(centres, distance_upper_bound=reach)
        margin = float(d.min()) - self._gap if np.isfinite(d.min()) else reach
        near = centres[np.isfinite(d)]
        if len(near) == 0:
            return max(margin, 1e-5)
        env_idx = np.unique(np.concatenate(
            [np.asarray(i, dtype=np.int64) for i in self._env_tree.query_ball_point(near, reach)]))
        moving = fcl.CollisionObject(blob_model(near, self.radius))
        fixed = fcl.CollisionObject(blob_model(self._env[env_idx], self.radius + self.clearance))
        if fcl.collide(moving, fixed, fcl.CollisionRequest(), fcl.CollisionResult()):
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
        # Grow by one cell (6 neighbours): two points in neighbouring cells can be closer than a
        # voxel, which the exact fcl check calls an overlap; the broad phase should not pass them.
        core = (slice(pad - 1, -pad + 1),) * 3  # the padding is empty: dilate only the middle
        occupied[core] = binary_dilation(occupied[core], generate_binary_structure(3, 1))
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
        step = max(1, len(cells) // 128)
        for part in (lin_cells[::step], lin_cells):
            todo = np.nonzero(~hit)[0]
            if len(todo) == 0:
                break
            lin = np.clip(lin_off[todo, None] + part[None, :], 0, n - 1)
            hit[todo] = self.flat[lin].any(axis=1)
        return hit

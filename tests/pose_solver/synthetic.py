"""Procedural mug and L-hook meshes, and depth views of them, for the pose solver tests.

The meshes are built with trimesh; depth images are ray cast with open3d, so the clouds the
solver sees come from the same back-projection path as sim frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh
from scipy.spatial.transform import Rotation

from hanging.schema import CameraIntrinsics, Frame, MaskSet, ObjectMask, Pose


@dataclass
class Mug:
    body: trimesh.Trimesh  # in the mug frame: bottom centre at the origin, z up
    handle: trimesh.Trimesh
    radius: float
    height: float
    handle_centre: np.ndarray  # centre of the handle's ring, mug frame (ring in the x-z plane)
    handle_major: float
    handle_minor: float

    @property
    def mesh(self) -> trimesh.Trimesh:
        return trimesh.util.concatenate([self.body, self.handle])


def make_mug(radius=0.04, height=0.10, wall=0.005, major=0.028, minor=0.006) -> Mug:
    shell = trimesh.creation.annulus(r_min=radius - wall, r_max=radius, height=height)
    shell.apply_translation([0, 0, height / 2])
    bottom = trimesh.creation.cylinder(radius=radius, height=wall)
    bottom.apply_translation([0, 0, wall / 2])
    centre = np.array([radius + 0.006, 0.0, 0.55 * height])  # ring centre a little outside the wall
    torus = trimesh.creation.torus(major_radius=major, minor_radius=minor)
    torus.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    torus.apply_translation(centre)
    keep = torus.triangles_center[:, 0] > radius - wall
    handle = torus.submesh([np.nonzero(keep)[0]], append=True)
    return Mug(trimesh.util.concatenate([shell, bottom]), handle, radius, height, centre, major, minor)


@dataclass
class Hook:
    mesh: trimesh.Trimesh  # plate + peg, world frame
    peg_start: np.ndarray  # where the peg leaves the plate
    peg_dir: np.ndarray  # unit, toward the free end
    peg_length: float
    peg_radius: float


def make_hook(height=0.45, length=0.12, radius=0.004, rise_deg=12.0, x=0.0, y=0.0) -> Hook:
    plate = trimesh.creation.box([0.012, 0.08, 0.16])
    plate.apply_translation([x - 0.006, y, height])
    d = np.array([np.cos(np.deg2rad(rise_deg)), 0.0, np.sin(np.deg2rad(rise_deg))])
    peg = trimesh.creation.cylinder(radius=radius, segment=[[x, y, height], list(np.array([x, y, height]) + d * length)])
    return Hook(trimesh.util.concatenate([plate, peg]), np.array([x, y, height]), d, length, radius)


def floor_mesh(size=1.5) -> trimesh.Trimesh:
    floor = trimesh.creation.box([size, size, 0.02])
    floor.apply_translation([0.2, 0.0, -0.01])
    return floor


def pose_of(matrix: np.ndarray) -> Pose:
    x, y, z, w = Rotation.from_matrix(matrix[:3, :3]).as_quat()
    return Pose(tuple(map(float, matrix[:3, 3])), (float(w), float(x), float(y), float(z)))


def look_at(eye, target) -> np.ndarray:
    """Camera-to-world matrix, OpenCV optical axes (x right, y down, z forward)."""
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, :3] = np.column_stack([x, y, z])
    m[:3, 3] = eye
    return m


def render(meshes: dict[str, trimesh.Trimesh], cam: np.ndarray, width=160, height=120, fov_deg=60.0,
           frame_id=0) -> tuple[Frame, dict[str, np.ndarray]]:
    """Depth frame and one boolean mask per named mesh, by ray casting."""
    scene = o3d.t.geometry.RaycastingScene()
    ids = {}
    for name, mesh in meshes.items():
        t = o3d.t.geometry.TriangleMesh()
        t.vertex.positions = o3d.core.Tensor(np.asarray(mesh.vertices, np.float32))
        t.triangle.indices = o3d.core.Tensor(np.asarray(mesh.faces, np.int32))
        ids[scene.add_triangles(t)] = name
    f = width / 2 / np.tan(np.deg2rad(fov_deg) / 2)
    k = CameraIntrinsics(width, height, f, f, width / 2, height / 2)
    v, u = np.mgrid[0:height, 0:width]
    dirs_cam = np.stack([(u - k.cx) / f, (v - k.cy) / f, np.ones_like(u, float)], -1).reshape(-1, 3)
    dirs = dirs_cam @ cam[:3, :3].T
    rays = np.concatenate([np.broadcast_to(cam[:3, 3], dirs.shape), dirs], 1).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    t_hit = hit["t_hit"].numpy().reshape(height, width)
    geom = hit["geometry_ids"].numpy().reshape(height, width)
    depth = np.where(np.isfinite(t_hit), t_hit, 0.0).astype(np.float32)  # dirs have unit z
    masks = {name: (geom == gid) & (depth > 0) for gid, name in ids.items()}
    frame = Frame(frame_id, 0.0, "cam", np.zeros((height, width, 3), np.uint8), depth, k, pose_of(cam))
    return frame, masks


def hook_scene_views(mug: Mug, mug_pose: np.ndarray, hook: Hook, eyes, width=160, height=120):
    """Frames and MaskSets of a mug (pose in world), a hook and the floor, one per eye."""
    body = mug.body.copy().apply_transform(mug_pose)
    handle = mug.handle.copy().apply_transform(mug_pose)
    meshes = {"body": body, "handle": handle, "hook": hook.mesh, "floor": floor_mesh()}
    frames, sets = [], []
    for i, eye in enumerate(eyes):
        target = (np.asarray(mug_pose[:3, 3]) + hook.peg_start) / 2
        frame, m = render(meshes, look_at(np.asarray(eye, float), target), width, height, frame_id=i)
        objs = (
            ObjectMask("mug_1", "Mug", m["body"] | m["handle"]),
            ObjectMask("mug_1", "MugSuppByHook", m["handle"]),
            ObjectMask("hook_1", "Hook", m["hook"]),
        )
        frames.append(frame)
        sets.append(MaskSet(i, 0.0, objs))
    return frames, sets


def peg_through_handle(mug: Mug, mug_pose: np.ndarray, hook: Hook) -> bool:
    """Does the peg's axis pass through the handle's hole (ground truth for the tests)?

    Intersect the peg axis with the handle's ring plane (mug frame y = 0) and ask whether that
    point lies inside the ring's hole, on the peg segment, and outside the body.
    """
    inv = np.linalg.inv(mug_pose)
    a = inv[:3, :3] @ hook.peg_start + inv[:3, 3]
    d = inv[:3, :3] @ hook.peg_dir
    if abs(d[1]) < 1e-6:
        return False
    s = -a[1] / d[1]
    if not 0.0 <= s <= hook.peg_length:
        return False
    p = a + s * d
    r = np.hypot(p[0] - mug.handle_centre[0], p[2] - mug.handle_centre[2])
    return bool(r < mug.handle_major - mug.handle_minor and p[0] > mug.radius)

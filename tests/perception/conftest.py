"""A tiny vectorised ray caster for synthetic RGB-D frames: a floor plane z = 0,
axis-aligned boxes and upright cylinders with a texture fixed to each (so optical flow sees
it move)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from hanging.schema import CameraIntrinsics, Frame, Pose


def look_at_pose(eye, target) -> Pose:
    """Camera-to-world pose in OpenCV axes (x right, y down, z forward), world z up."""
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z], axis=1)
    # rotation matrix -> wxyz quaternion (r is proper and well away from 180 deg here)
    w = np.sqrt(max(1e-12, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    q = (w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w),
         (r[1, 0] - r[0, 1]) / (4 * w))
    return Pose(tuple(eye), q)


@dataclass
class Box:
    lo: np.ndarray  # world min corner
    hi: np.ndarray  # world max corner
    seed: int = 0


@dataclass
class Cylinder:
    """Upright (axis along world z), closed at the top."""

    centre: np.ndarray  # world (x, y) of the axis
    radius: float
    z0: float
    z1: float
    seed: int = 0

    def hit(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Ray parameter of the first hit per ray (inf: none)."""
        q = o[:2] - self.centre
        a = d[..., 0] ** 2 + d[..., 1] ** 2
        b = 2 * (d[..., 0] * q[0] + d[..., 1] * q[1])
        c = q @ q - self.radius ** 2
        disc = b * b - 4 * a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-b - np.sqrt(disc)) / (2 * a)
            z = o[2] + t * d[..., 2]
            side = np.where((disc >= 0) & (t > 0) & (z >= self.z0) & (z <= self.z1), t, np.inf)
            t_top = (self.z1 - o[2]) / d[..., 2]
            p = o[:2] + t_top[..., None] * d[..., :2] - self.centre
            top = np.where((t_top > 0) & ((p ** 2).sum(-1) <= self.radius ** 2), t_top, np.inf)
        return np.minimum(side, top)


def _texture(local: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    g = np.full(local.shape[:-1], 120.0)
    for _ in range(6):
        k = rng.normal(size=3)
        k *= rng.uniform(40, 120) / np.linalg.norm(k)  # wavelengths of 5-15 cm
        g += 25 * np.sin(local @ k + rng.uniform(0, 6.28))
    return g


@dataclass
class Caster:
    width: int = 160
    height: int = 120
    f: float = 150.0

    # tests reach the helpers through the fixture (conftest modules are not importable)
    Box = Box
    Cylinder = Cylinder
    look_at = staticmethod(look_at_pose)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics(self.width, self.height, self.f, self.f,
                                self.width / 2 - 0.5, self.height / 2 - 0.5)

    def render(self, pose: Pose, boxes: list[Box | Cylinder], stamp: float = 0.0, frame_id: int = 0):
        """Returns (Frame, labels) with labels 0 = nothing, 1 = floor, 2 + i = boxes[i]."""
        from services.perception.geometry import pose_to_matrix

        k = self.intrinsics
        m = pose_to_matrix(pose)
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(float)
        d_cam = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], -1)
        d = d_cam @ m[:3, :3].T  # world ray per pixel, scaled so t = camera depth
        o = m[:3, 3]
        t_best = np.full(u.shape, np.inf)
        labels = np.zeros(u.shape, np.int32)
        gray = np.zeros(u.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -o[2] / d[..., 2]
            hit = (t > 0) & np.isfinite(t)
            t_best[hit] = t[hit]
            labels[hit] = 1
            p = o + d * t[..., None]
            gray[hit] = (60 + 40 * ((np.floor(p[..., 0] / 0.2) + np.floor(p[..., 1] / 0.2)) % 2))[hit]
            for i, b in enumerate(boxes):
                if isinstance(b, Cylinder):
                    tn = b.hit(o, d)
                    hit = np.isfinite(tn) & (tn < t_best)
                    corner = np.array([*b.centre, b.z0])
                else:
                    t1 = (b.lo - o) / d
                    t2 = (b.hi - o) / d
                    tn = np.nanmax(np.minimum(t1, t2), axis=-1)
                    tf = np.nanmin(np.maximum(t1, t2), axis=-1)
                    hit = (tn <= tf) & (tn > 0) & (tn < t_best)
                    corner = b.lo
                t_best[hit] = tn[hit]
                labels[hit] = 2 + i
                local = o + d * np.where(hit, tn, 0.0)[..., None] - corner
                gray[hit] = _texture(local[hit], b.seed)
        depth = np.where(np.isfinite(t_best), t_best, 0.0).astype(np.float32)
        rgb = np.repeat(np.clip(gray, 0, 255).astype(np.uint8)[..., None], 3, axis=-1)
        frame = Frame(frame_id, stamp, "head_cam", rgb, depth, k, pose)
        return frame, labels


@pytest.fixture
def caster() -> Caster:
    return Caster()

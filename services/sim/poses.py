"""Pose arithmetic on ``hanging.schema.Pose`` (position + wxyz quaternion), via scipy."""

from __future__ import annotations

import numpy as np
from hanging.schema import Pose
from scipy.spatial.transform import Rotation, Slerp

# columns: OpenCV optical axes (x right, y down, z forward) expressed in SAPIEN's camera entity
# frame (x forward, y left, z up)
CV_TO_SAPIEN_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rotation(pose: Pose) -> Rotation:
    w, x, y, z = pose.orientation
    return Rotation.from_quat([x, y, z, w])


def wxyz(rot: Rotation) -> tuple[float, float, float, float]:
    x, y, z, w = rot.as_quat()
    if w < 0:  # one canonical sign keeps poses comparable
        x, y, z, w = -x, -y, -z, -w
    return (float(w), float(x), float(y), float(z))


def make_pose(position, rot: Rotation) -> Pose:
    return Pose(position=tuple(float(v) for v in position), orientation=wxyz(rot))


def to_matrix(pose: Pose) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rotation(pose).as_matrix()
    m[:3, 3] = pose.position
    return m


def from_matrix(m: np.ndarray) -> Pose:
    return make_pose(m[:3, 3], Rotation.from_matrix(m[:3, :3]))


def compose(a: Pose, b: Pose) -> Pose:
    """a * b: b expressed in a's frame, mapped to a's parent frame."""
    return from_matrix(to_matrix(a) @ to_matrix(b))


def inverse(a: Pose) -> Pose:
    return from_matrix(np.linalg.inv(to_matrix(a)))


def transform_points(pose: Pose, points: np.ndarray) -> np.ndarray:
    m = to_matrix(pose)
    return np.asarray(points) @ m[:3, :3].T + m[:3, 3]


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> Pose:
    """Camera-to-world pose in the OpenCV optical convention, looking from eye at target."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    if np.linalg.norm(z) < 1e-9:
        raise ValueError("look_at: eye and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:  # looking straight up or down: pick any right vector
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_pose(eye, Rotation.from_matrix(np.stack([x, y, z], axis=1)))


def interpolate_path(a: Pose, b: Pose, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The poses k / n of the way from ``a`` to ``b``, k = 1..n (linear in position, slerp in
    rotation): positions (n, 3) and wxyz quaternions (n, 4), with ``wxyz``'s sign. All at once:
    a motion advances every physics step, and one scipy Slerp per step cost most of the
    simulation's time while the robot moved (session 37)."""
    f = np.arange(1, n + 1, dtype=float) / n
    pos = (1 - f)[:, None] * np.asarray(a.position) + f[:, None] * np.asarray(b.position)
    xyzw = Slerp([0.0, 1.0], Rotation.concatenate([rotation(a), rotation(b)]))(f).as_quat()
    xyzw[xyzw[:, 3] < 0] *= -1.0
    return pos, xyzw[:, [3, 0, 1, 2]]


def is_finite(pose: Pose) -> bool:
    """All seven numbers finite and a quaternion that can be normalised."""
    values = np.asarray([*pose.position, *pose.orientation], dtype=float)
    if values.shape != (7,) or not np.all(np.isfinite(values)):
        return False
    return bool(np.linalg.norm(values[3:]) > 1e-6)


def inside_box(point, lo, hi) -> bool:
    """Whether ``point`` lies in the axis-aligned box ``lo``-``hi`` (its own frame)."""
    p = np.asarray(point, dtype=float)
    return bool(np.all(p >= lo) and np.all(p <= hi))


def segment_crosses_box(a, b, lo, hi) -> bool:
    """Whether the segment ``a``-``b`` passes through the axis-aligned box ``lo``-``hi``
    (slab test: the parameter ranges in which the segment is inside each pair of faces
    must overlap within [0, 1])."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = b - a
    t0, t1 = 0.0, 1.0
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if not lo[k] <= a[k] <= hi[k]:
                return False
            continue
        u, v = sorted(((lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]))
        t0, t1 = max(t0, u), min(t1, v)
        if t0 > t1:
            return False
    return True

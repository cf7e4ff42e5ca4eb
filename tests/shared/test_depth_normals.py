"""Normals from a depth image, and the axis a body of revolution's normals give."""

import numpy as np

from hanging.depth_normals import facing_normals, normals_axes
from hanging.schema import CameraIntrinsics, Pose

K = CameraIntrinsics(320, 240, 300.0, 300.0, 160.0, 120.0)
IDENTITY = Pose((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))  # world = camera frame


def _cylinder_depth(axis: np.ndarray, centre=(0.0, 0.0, 0.5), radius=0.04, half_length=0.05):
    """Depth of a capless cylinder about ``axis`` (unit) through ``centre``, ray-cast from
    the origin (camera frame: z forward), and its mask."""
    u, v = np.meshgrid(np.arange(320.0), np.arange(240.0))
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1)  # z = 1: t is depth
    c = np.asarray(centre)
    across = d - (d @ axis)[..., None] * axis  # the ray and the centre, square to the axis
    c_across = c - (c @ axis) * axis
    a = (across**2).sum(-1)
    b = -2 * (across @ c_across)
    cc = c_across @ c_across - radius**2
    disc = b * b - 4 * a * cc
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2 * a)
        along = (t[..., None] * d - c) @ axis
    t[~(np.abs(along) <= half_length)] = np.nan
    depth = np.where(np.isfinite(t), t, 0.0).astype(np.float32)
    return depth, depth > 0


def test_the_normals_of_a_cylinder_face_the_camera_and_give_its_axis():
    for axis in (np.array([1.0, 0, 0]), np.array([0.3, 0.2, 0.93]), np.array([0.0, 0.8, 0.6])):
        axis = axis / np.linalg.norm(axis)
        depth, mask = _cylinder_depth(axis)
        assert mask.sum() > 500
        normals = facing_normals(depth, K, IDENTITY, mask)
        ok = np.isfinite(normals).all(1)
        assert ok.mean() > 0.6  # but for the outline and steep sides: a neighbour 1 cm off
        assert np.allclose(np.linalg.norm(normals[ok], axis=1), 1.0)
        assert (normals[ok, 2] < 0).all()  # towards the camera, which looks along +z
        assert np.abs(normals[ok] @ axis).max() < 0.05  # a side's normals are square to its axis
        square_to, _along = normals_axes(normals)
        assert abs(square_to @ axis) > 0.999


def test_a_base_seen_head_on_gives_its_axis_as_the_normals_direction():
    # A mug hanging on a hook with its base to the camera: most of what is seen is the base,
    # whose normals lie along the axis
    u, v = np.meshgrid(np.arange(320.0), np.arange(240.0))
    n = np.array([0.2, -0.1, -1.0]) / np.linalg.norm([0.2, -0.1, -1.0])  # facing the camera
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1)
    t = (np.array([0.0, 0.0, 0.5]) @ n) / (d @ n)  # the plane through (0, 0, 0.5)
    disc = np.linalg.norm(t[..., None] * d - [0.0, 0.0, 0.5], axis=-1) < 0.04
    depth = np.where(disc, t, 0.0).astype(np.float32)
    normals = facing_normals(depth, K, IDENTITY, disc)
    assert np.isfinite(normals).all(1).mean() > 0.8
    square_to, along = normals_axes(normals)
    assert abs(along @ n) > 0.999 and abs(square_to @ n) < 0.05


def test_too_few_normals_give_no_axis():
    assert normals_axes(np.full((100, 3), np.nan)) == ()
    assert normals_axes(np.tile([0.0, 0.0, -1.0], (10, 1))) == ()

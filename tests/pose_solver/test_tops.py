"""Where a handle may rest on a supporter: its top surface, never its underside.

A coat-rack arm sloping up towards the head, seen by ray-cast depth cameras (open3d): from
low in front only its underside shows (live, the head looked at one so, the solver rested
handles there, inside the arm, and the mugs fell), from above its top."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hanging.schema import MaskSet, ObjectMask, Pose
from services.pose_solver.config import PoseSolverConfig
from services.pose_solver.core import _Search
from services.pose_solver.geometry import clouds_from_views, facing_normals

RADIUS, LENGTH, SLOPE = 0.008, 0.15, np.radians(35.0)
BASE = np.array([1.1, 0.45, 1.2])
AXIS = np.array([-np.cos(SLOPE), 0.0, np.sin(SLOPE)])  # from the wall to the free end
LOW_EYE, HIGH_EYE = (0.69, 0.22, 1.31), (0.75, 0.45, 1.75)


def arm_mesh() -> trimesh.Trimesh:
    rod = trimesh.creation.cylinder(radius=RADIUS, height=LENGTH, sections=48)
    turn = trimesh.geometry.align_vectors([0, 0, 1.0], AXIS)
    rod.apply_transform(turn)
    rod.apply_translation(BASE + AXIS * LENGTH / 2)
    return rod


def views(synth, eyes):
    arm, mug = arm_mesh(), trimesh.creation.icosphere(radius=0.04)
    mug.apply_translation([1.0, 0.33, 1.12])
    frames, masks = [], []
    for i, eye in enumerate(eyes):
        frame, m = synth.render({"arm": arm, "mug": mug}, synth.look_at(np.array(eye), BASE + AXIS * 0.07),
                                320, 240, frame_id=i)
        frames.append(frame)
        masks.append(MaskSet(i, 0.0, (ObjectMask("hook_1", "Hook", m["arm"]),
                                      ObjectMask("mug_1", "Mug", m["mug"]))))
    return frames, masks


def height_above_top(points: np.ndarray) -> np.ndarray:
    """Height of each point above (+) or below (-) the arm's top line where it is."""
    centre_z = BASE[2] + ((points - BASE) @ AXIS) * AXIS[2]
    return points[:, 2] - (centre_z + RADIUS / np.cos(SLOPE))


def tops_seen(synth, eyes) -> np.ndarray:
    frames, masks = views(synth, eyes)
    clouds = clouds_from_views(frames, masks, "mug_1", "hook_1", voxel_m=0.003, need_part=False)
    obj = clouds.object_points
    s = _Search(obj, obj[obj[:, 0] > obj[:, 0].mean()], clouds.supporter_points, {}, Pose(),
                "part", PoseSolverConfig(), sup_normals=clouds.supporter_normals)
    sup = clouds.supporter_points
    s.use_region(sup.min(0) - 0.2, sup.max(0) + 0.2, [sup])
    return np.array([t["point"] for t in s.supporter_tops()]).reshape(-1, 3)


@pytest.mark.parametrize("eyes", [(LOW_EYE,), (LOW_EYE, HIGH_EYE)], ids=["from below", "and above"])
def test_handles_rest_only_on_the_top_of_a_sloping_arm(synth, eyes):
    tops = tops_seen(synth, eyes)
    if len(eyes) > 1:
        assert len(tops) >= 4
    # above its centre line (on its upper half): the underside is 2 cm below the top
    err = height_above_top(tops)
    assert np.all((err > -RADIUS) & (err < 0.004)), np.round(err * 1000)


def test_normals_face_the_camera_that_saw_them(synth):
    (frame,), (masks,) = views(synth, (LOW_EYE,))
    mask = masks.objects[0].mask
    normals = facing_normals(frame, mask)
    known = ~np.isnan(normals[:, 0])
    assert known.mean() > 0.5
    assert np.allclose(np.linalg.norm(normals[known], axis=1), 1.0, atol=1e-6)
    from services.pose_solver.geometry import back_project
    pts = back_project(frame, mask)[known]
    eye = np.array(LOW_EYE)
    assert np.all(np.einsum("ij,ij->i", normals[known], eye - pts) > 0)
    # seen from low in front, an arm sloping up towards the camera shows its underside
    assert np.mean(normals[known, 2] < 0) > 0.5

"""Setting down a mug whose perceived mask held some of what it hung on: it stands on its base.

Live (runs full168-172), a mug on the demo's coat-rack arm was seen with the arm and its knob
in its mask. Fitted over all those points its axis was 6-20 mm off, and the robot laid 20 of
25 such mugs on their side or stood them on their rim. Here the same thing on ray-cast views:
a tilted mug with a rod through its handle and a knob at the rod's end, all in the mug's mask.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hanging.schema import MaskSet, ObjectMask, SolveRequest
from services.pose_solver.core import PoseSolver
from services.pose_solver.geometry import pose_matrix


def _hanging_mug_request(synth, tilt_deg: float):
    mug = synth.make_mug()
    pose = np.eye(4)  # hanging from its handle (on top): the axis 12-25 degrees off level, rim up
    turn = trimesh.transformations.rotation_matrix(-np.radians(90 - tilt_deg), [0, 1, 0])
    pose[:3, :3] = turn[:3, :3]
    pose[:3, 3] = [0.9, 0.3, 1.2]
    centre = mug.handle_centre
    rod = trimesh.creation.cylinder(radius=0.008,
                                    segment=[centre - [0, 0.05, 0], centre + [0, 0.15, 0]])
    knob = trimesh.creation.icosphere(radius=0.025).apply_translation(centre + [0, 0.16, 0])
    held = {k: m.copy().apply_transform(pose) for k, m in
            (("body", mug.body), ("handle", mug.handle), ("rod", rod), ("knob", knob))}
    table = trimesh.creation.box([0.6, 0.5, 0.04]).apply_translation([0.75, -0.55, 0.70])
    meshes = {**held, "table": table}
    frames, sets = [], []
    for i, (eye, target) in enumerate((((0.45, 0.05, 1.35), pose[:3, 3]),
                                       ((0.25, -0.2, 1.25), (0.75, -0.55, 0.72)))):
        frame, m = synth.render(meshes, synth.look_at(np.array(eye), np.array(target)), 320, 240,
                                frame_id=i)
        seen = m["body"] | m["handle"] | m["rod"] | m["knob"]  # what perception took for the mug
        objs = [ObjectMask("mug_1", "Mug", seen), ObjectMask("mug_1", "MugSuppByHook", m["handle"]),
                ObjectMask("table_1", "Table", m["table"])]
        frames.append(frame)
        sets.append(MaskSet(i, 0.0, tuple(o for o in objs if o.mask.any())))
    req = SolveRequest("r1", "set_down", "mug_1", "table_1", "part", tuple(frames), tuple(sets),
                       time_limit_s=30.0, object_pose=synth.pose_of(pose))
    return req, pose


@pytest.mark.parametrize("tilt_deg", [12.0, 25.0])
def test_a_mug_seen_with_the_rod_it_hung_on_is_set_down_standing_on_its_base(synth, tilt_deg):
    req, pose = _hanging_mug_request(synth, tilt_deg)
    reply = PoseSolver().handle(req)
    assert reply.ok, reply.reason
    # the pose is of the mug's own frame (object_pose), whose z points from its base to its rim
    up = pose_matrix(reply.candidates[0].pose)[:3, 2]
    assert up[2] > np.cos(np.radians(15)), up


def test_of_the_mask_only_the_mug_within_a_handles_reach_of_its_body_is_kept(synth):
    """``body_reach_m``: the knob (16 cm out along the rod) is left out, the handle is kept."""
    from services.pose_solver.geometry import clouds_from_views
    req, pose = _hanging_mug_request(synth, 25.0)
    kw = dict(voxel_m=0.003, workspace_margin_m=0.6, part_from_contact_m=0.01)
    cut = clouds_from_views(req.frames, req.masks, "mug_1", "table_1", body_reach_m=0.05, **kw)
    whole = clouds_from_views(req.frames, req.masks, "mug_1", "table_1", **kw)
    knob_centre = pose[:3, :3] @ (synth.make_mug().handle_centre + [0, 0.16, 0]) + pose[:3, 3]

    def near_knob(pts):
        return int((np.linalg.norm(pts - knob_centre, axis=1) < 0.03).sum())
    assert near_knob(whole.object_points) > 50 and near_knob(cut.object_points) == 0
    handle = cut.part_points
    gaps = np.linalg.norm(cut.object_points[:, None] - handle[None, ::10], axis=2).min(0)
    assert (gaps < 0.003).all()

"""An object named by an old id is found where it was seen, under its new id, of its class."""

import numpy as np

from hanging.schema import CameraIntrinsics, Frame, MaskSet, ObjectMask, Pose
from services.pose_solver.sightings import Sightings, renamed

K = CameraIntrinsics(80, 60, 100.0, 100.0, 40.0, 30.0)


def view(stamp, objects):
    """A frame 1 m in front of a flat scene; objects: (id, class, (row0, row1, col0, col1))."""
    depth = np.ones((60, 80), np.float32)
    frame = Frame(int(stamp * 10), stamp, "cam", np.zeros((60, 80, 3), np.uint8), depth, K, Pose())
    masks = []
    for oid, cls, (r0, r1, c0, c1) in objects:
        m = np.zeros((60, 80), bool)
        m[r0:r1, c0:c1] = True
        masks.append(ObjectMask(oid, cls, m))
    return frame, MaskSet(frame.frame_id, stamp, tuple(masks))


def test_a_hook_with_a_new_id_in_the_same_place_is_the_named_hook():
    s = Sightings("MugSuppByHook")
    s.remember(*view(1.0, [("hook_1", "Hook", (10, 14, 10, 20)), ("hook_2", "Hook", (10, 14, 50, 60))]))
    s.remember(*view(2.0, [("hook_7", "Hook", (10, 14, 11, 21)), ("mug_3", "Mug", (10, 20, 10, 20))]))
    assert s.alias("hook_1", {"hook_7", "mug_3"}) == "hook_7"  # same place, same class
    assert s.alias("hook_2", {"hook_7", "mug_3"}) is None  # 30 cm away: another hook
    assert s.alias("hook_1", {"hook_1", "hook_7"}) is None  # still in view under its own id
    assert s.alias("never_seen", {"hook_7"}) is None


def test_renamed_views_call_the_object_and_its_part_by_the_named_id():
    _, ms = view(1.0, [("mug_9", "Mug", (0, 5, 0, 5)), ("mug_9_mugsuppbyhook", "MugSuppByHook", (0, 2, 0, 2)),
                       ("hook_1", "Hook", (8, 9, 0, 5))])
    out = renamed(ms, "mug_9", "mug_3", "MugSuppByHook")
    assert [m.object_id for m in out.objects] == ["mug_3", "mug_3_mugsuppbyhook", "hook_1"]

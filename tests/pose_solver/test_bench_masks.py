"""The hanging bench's perceived masks: perception's masks, the goal's arguments named."""

from types import SimpleNamespace

import numpy as np

from hanging.ids import part_id
from hanging.schema import MaskSet, ObjectMask
from services.pose_solver.bench import perceived_masks

PART = "MugSuppByHook"


def box(r0, r1, c0, c1):
    m = np.zeros((20, 30), bool)
    m[r0:r1, c0:c1] = True
    return m


class SeenOnce:
    def __init__(self, objects):
        self.objects = objects

    def see_all(self, frame):
        return MaskSet(frame.frame_id, 0.0, tuple(self.objects))


def test_targets_take_the_perceived_object_that_covers_them_most():
    instance = np.zeros((20, 30), np.int32)
    instance[box(2, 10, 2, 10)] = 1   # sim mug_a
    instance[box(2, 10, 15, 25)] = 2  # sim hook_b
    gt = SimpleNamespace(instance=instance, object_ids=("mug_a", "hook_b"))
    seen = SeenOnce([
        ObjectMask("mug_1", "Mug", box(2, 4, 2, 10)),       # a sliver of the mug
        ObjectMask("mug_2", "Mug", box(4, 10, 2, 10)),      # most of it
        ObjectMask(part_id("mug_2", PART), PART, box(4, 6, 8, 10)),
        ObjectMask(part_id("mug_1", PART), PART, box(2, 3, 2, 4)),
        ObjectMask("hook_1", "Hook", box(2, 10, 15, 25)),
    ])
    out = perceived_masks(seen, SimpleNamespace(frame_id=7), gt, ("mug_a", "hook_b"), PART)
    ids = {m.object_id: m.class_name for m in out.objects}
    assert ids == {"p_mug_1": "Mug", "mug_a": "Mug", part_id("mug_a", PART): PART,
                   "p_" + part_id("mug_1", PART): PART, "hook_b": "Hook"}
    assert out.frame_id == 7


def test_a_target_perception_missed_is_not_named():
    instance = np.zeros((20, 30), np.int32)
    instance[box(2, 10, 2, 10)] = 1
    gt = SimpleNamespace(instance=instance, object_ids=("mug_a",))
    seen = SeenOnce([ObjectMask("table", "Table", box(12, 20, 0, 30))])
    out = perceived_masks(seen, SimpleNamespace(frame_id=1), gt, ("mug_a",), PART)
    assert [m.object_id for m in out.objects] == ["p_table"]

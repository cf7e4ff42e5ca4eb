import numpy as np

from services.perception.parts import attach_parts, related, split_parts
from services.perception.tracker import TrackedObject

CLASSES = ("background", "Mug", "Hook", "MugSuppByHook")
PART_OF = {"MugSuppByHook": "Mug"}


def test_part_pixels_count_as_their_whole_and_become_a_part_object():
    labels = np.zeros((20, 20), np.int64)
    labels[5:15, 5:12] = 1  # mug body
    labels[7:12, 12:15] = 3  # its handle, learned part class
    labels[0:3, 17:20] = 3  # a stray part blob touching no mug
    relabelled, parts = split_parts(labels, CLASSES, PART_OF)
    assert (relabelled[7:12, 12:15] == 1).all()  # the mug keeps its handle
    mug = TrackedObject("mug_1", "Mug", relabelled == 1)
    objs = attach_parts({"mug_1": mug}, parts, PART_OF, min_px=4)
    assert [o.object_id for o in objs] == ["mug_1_mugsuppbyhook"]
    assert objs[0].class_name == "MugSuppByHook"
    assert objs[0].mask[7:12, 12:15].all() and not objs[0].mask[0:3, 17:20].any()


def test_models_without_parts_are_untouched():
    labels = np.ones((4, 4), np.int64)
    out, parts = split_parts(labels, CLASSES, {})
    assert out is labels and parts == {}


def test_part_and_whole_are_related():
    assert related("mug_1", "mug_1_mugsuppbyhook") and related("mug_1_mugsuppbyhook", "mug_1")
    assert not related("mug_1", "mug_12") and not related("mug_1", "hook_1")

import numpy as np

from services.perception.segmentation import Segment, instances
from services.perception.tracker import Tracker, snake


def square(r, c, size=10, shape=(60, 80)):
    m = np.zeros(shape, bool)
    m[r : r + size, c : c + size] = True
    return m


def seg(mask, cls="Mug"):
    return Segment(cls, mask, int(mask.sum()))


def ids(objs):
    return {o.object_id: o for o in objs}


def test_ids_are_stable_under_small_motion_and_reordering():
    t = Tracker()
    a, b = square(10, 10), square(30, 50)
    first = t.update([seg(a), seg(b), seg(np.ones((60, 80), bool), "Floor")], [None] * 3)
    assert [o.object_id for o in first] == ["mug_1", "mug_2", "floor"]
    # next frame: both moved 2 px, listed in the other order
    second = t.update([seg(square(32, 52)), seg(square(12, 12))], [None, None])
    assert [o.object_id for o in second] == ["mug_2", "mug_1"]
    # a third mug appears
    third = t.update([seg(square(12, 12)), seg(square(32, 52)), seg(square(45, 5))], [None] * 3)
    assert {o.object_id for o in third} == {"mug_1", "mug_2", "mug_3"}


def test_occluded_object_keeps_its_id_by_world_centroid():
    t = Tracker()
    ca, cb = np.array([0.0, 0.0, 0.1]), np.array([0.3, 0.0, 0.1])
    t.update([seg(square(10, 10)), seg(square(30, 50))], [ca, cb])
    t.update([seg(square(10, 10))], [ca])  # mug_2 hidden for two frames
    t.update([seg(square(10, 10))], [ca])
    # the camera moved: mug_2 is back elsewhere in the image, same place in the world
    back = ids(t.update([seg(square(10, 10)), seg(square(5, 60))], [ca, cb + 0.01]))
    assert "mug_2" in back and back["mug_2"].mask[5, 60]


def test_ids_are_not_reused_after_a_track_expires():
    t = Tracker()
    t.update([seg(square(10, 10))], [None])
    for _ in range(t.params.max_missed + 1):
        t.update([], [])
    assert [o.object_id for o in t.update([seg(square(10, 10))], [None])] == ["mug_2"]


def test_classes_are_tracked_separately_and_named_in_snake_case():
    t = Tracker()
    out = t.update([seg(square(10, 10), "Hook"), seg(square(10, 10), "MugSuppByHook")], [None] * 2)
    assert [o.object_id for o in out] == ["hook_1", "mug_supp_by_hook_1"]
    assert snake("Mug") == "mug"


def test_instances_split_components_but_not_stuff():
    labels = np.zeros((60, 80), np.int64)
    labels[:, :] = 1  # floor everywhere...
    labels[5:15, 5:15] = 2  # ...two mugs
    labels[30:40, 50:60] = 2
    labels[0:2, 70:80] = 2  # a 20 px speck is kept, a smaller one is noise
    labels[50, 0] = 2
    segs = instances(labels, ("background", "Floor", "Mug"), min_area=20)
    assert sorted(s.class_name for s in segs) == ["Floor", "Mug", "Mug", "Mug"]

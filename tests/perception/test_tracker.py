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


def test_a_piece_of_an_object_seen_before_gets_its_id():
    """The tip of a hook seen alone: its centroid is far from the hook's, its points lie on it."""
    t = Tracker()
    bar = np.stack([np.linspace(0.0, 0.16, 60), np.zeros(60), np.full(60, 1.0)], axis=1)
    t.update([seg(square(10, 10), "Hook")], [np.median(bar, axis=0)], points=[bar])
    tip = bar[-10:]  # 6-8 cm from the whole bar's centroid... (0.16 - 0.08)
    tip = tip + [0.03, 0.0, 0.0]  # ...and a little beyond what was seen: 11 cm from it
    out = t.update([seg(square(10, 40), "Hook")], [np.median(tip, axis=0)], points=[tip])
    assert [o.object_id for o in out] == ["hook_1"]
    far = tip + [0.2, 0.0, 0.0]  # a piece of nothing seen before: a new object
    out = t.update([seg(square(10, 40), "Hook")], [np.median(far, axis=0)], points=[far])
    assert [o.object_id for o in out] == ["hook_2"]


def test_a_track_out_of_view_is_kept_and_one_in_view_but_unseen_expires():
    t = Tracker()
    c = np.array([0.0, 0.0, 1.0])
    t.update([seg(square(10, 10))], [c])
    for _ in range(t.params.max_missed + 5):  # the head looks elsewhere
        t.update([], [], visible=lambda x: False)
    assert t.known_ids() == {"mug_1"}
    assert [o.object_id for o in t.update([seg(square(30, 30))], [c], lambda x: True)] == ["mug_1"]
    for _ in range(t.params.max_missed + 1):  # looking at its place, it is not there
        t.update([], [], visible=lambda x: True)
    assert t.known_ids() == set()


def test_a_new_object_gets_an_id_only_once_seen_in_frames_running():
    from services.perception.tracker import TrackerParams
    t = Tracker(TrackerParams(min_hits=3))
    c = np.array([0.0, 0.0, 1.0])
    assert t.update([seg(square(10, 10))], [c]) == []
    assert t.update([seg(square(10, 10))], [c]) == []
    assert [o.object_id for o in t.update([seg(square(10, 10))], [c])] == ["mug_1"]
    # a blob seen for one frame, then gone: never an object, and it burns no id
    assert t.update([seg(square(10, 10)), seg(square(40, 60))], [c, c + 0.5])[0].object_id == "mug_1"
    t.update([seg(square(10, 10))], [c])
    assert t.known_ids() == {"mug_1"}
    for _ in range(3):
        out = t.update([seg(square(10, 10)), seg(square(40, 60))], [c, c + 0.5])
    assert [o.object_id for o in out] == ["mug_1", "mug_2"]


def test_two_pieces_of_one_object_in_a_frame_are_one_object():
    """A hook seen whole, then cut in two by the mug hanging on it: one id, both masks."""
    t = Tracker()
    bar = np.stack([np.linspace(0.0, 0.16, 60), np.zeros(60), np.full(60, 1.0)], axis=1)
    t.update([seg(square(10, 10), "Hook")], [np.median(bar, axis=0)], points=[bar])
    left, right = bar[:25], bar[-25:]
    out = t.update([seg(square(10, 10), "Hook"), seg(square(10, 40), "Hook")],
                   [np.median(left, axis=0), np.median(right, axis=0)], points=[left, right])
    assert [o.object_id for o in out] == ["hook_1"]
    assert out[0].mask.sum() == square(10, 10).sum() + square(10, 40).sum()
    # a second hook beside it (its points 5 cm away) stays an object of its own
    other = bar + [0.0, 0.05, 0.0]
    out = t.update([seg(square(10, 10), "Hook"), seg(square(30, 10), "Hook")],
                   [np.median(bar, axis=0), np.median(other, axis=0)], points=[bar, other])
    assert sorted(o.object_id for o in out) == ["hook_1", "hook_2"]


def _patch(x0, x1, y0, y1, step=0.01, z=0.72):
    """World points of a horizontal patch (a piece of a table top)."""
    xs, ys = np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step))
    return np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, z)], axis=1)


def test_a_piece_a_little_off_the_kept_points_is_still_a_piece():
    """Depth noise puts a hook seen from a new side 1-2 cm off what was seen: still the hook."""
    t = Tracker()
    bar = np.stack([np.linspace(0.0, 0.16, 60), np.zeros(60), np.full(60, 1.0)], axis=1)
    t.update([seg(square(10, 10), "Hook")], [np.median(bar, axis=0)], points=[bar])
    left, right = bar[:25], bar[-25:] + [0.0, 0.0, 0.013]
    out = t.update([seg(square(10, 10), "Hook"), seg(square(10, 40), "Hook")],
                   [np.median(left, axis=0), np.median(right, axis=0)], points=[left, right])
    assert [o.object_id for o in out] == ["hook_1"]
    # the piece's points are kept: seen alone next, that end is the hook too
    out = t.update([seg(square(10, 40), "Hook")], [np.median(right, axis=0)], points=[right])
    assert [o.object_id for o in out] == ["hook_1"]


def test_a_table_seen_end_by_end_keeps_its_id_but_a_mug_beside_another_does_not():
    t = Tracker()
    near_end, far_end = _patch(0.0, 0.35, 0.0, 0.5), _patch(0.33, 0.6, 0.0, 0.5)
    for pts in (near_end, far_end, near_end):  # centroids 30 cm apart, a 2 cm strip shared
        out = t.update([seg(square(10, 10), "Table")], [np.median(pts, axis=0)], points=[pts])
        assert [o.object_id for o in out] == ["table_1"]
    # everything seen of it is kept, evenly (a voxel sample), not only the last view
    kept = t.tracks[0].points
    assert kept[:, 0].min() < 0.01 and kept[:, 0].max() > 0.58
    assert len(kept) <= t.params.max_points
    # two mugs side by side: the second continues the first's points, and is another mug,
    # not a piece of it (continuation is for large things)
    mug_a, mug_b = _patch(0.0, 0.08, 0.0, 0.08, z=0.8), _patch(0.085, 0.165, 0.0, 0.08, z=0.8)
    t.update([seg(square(30, 10))], [np.median(mug_a, axis=0)], points=[mug_a])
    out = t.update([seg(square(30, 10)), seg(square(30, 50))],
                   [np.median(mug_a, axis=0), np.median(mug_b, axis=0)], points=[mug_a, mug_b])
    assert [o.object_id for o in out] == ["mug_1", "mug_2"]


def test_a_view_that_merged_two_hooks_does_not_take_the_second_hooks_id():
    """Live: one view merged two hooks 30 cm apart; the first hook's track kept all of its
    points, and from then on the second hook's views matched the first track."""
    t = Tracker()
    bar = np.stack([np.linspace(0.0, 0.12, 50), np.zeros(50), np.full(50, 1.3)], axis=1)
    first, second = bar, bar + [0.0, 0.3, 0.0]
    out = t.update([seg(square(10, 10), "Hook"), seg(square(10, 50), "Hook")],
                   [np.median(first, axis=0), np.median(second, axis=0)], points=[first, second])
    assert [o.object_id for o in out] == ["hook_1", "hook_2"]
    # one frame: both hooks in one segment, centroid nearer the first hook
    both = np.concatenate([first, first, first, second])
    out = t.update([seg(square(10, 10), "Hook")], [np.median(first, axis=0)], points=[both])
    assert [o.object_id for o in out] == ["hook_1"]
    assert np.abs(t.tracks[0].points[:, 1]).max() < 0.05  # the second hook's points left out
    # the second hook alone again: its own id, not the first's
    out = t.update([seg(square(10, 50), "Hook")], [np.median(second, axis=0)], points=[second])
    assert [o.object_id for o in out] == ["hook_2"]


def test_a_hook_track_does_not_follow_something_moving_past_it():
    """Hooks never move: a gripper taken for a hook, moving away from one in 4 cm steps, is
    not that hook (a mug's track follows the same steps), and the hook is its own id after."""
    bar = np.stack([np.linspace(0.0, 0.12, 50), np.zeros(50), np.full(50, 1.3)], axis=1)
    for cls, follows in (("Hook", False), ("Mug", True)):
        t = Tracker()
        t.update([seg(square(10, 10), cls)], [np.median(bar, axis=0)], points=[bar])
        for step in range(1, 8):
            moved = bar + [0.0, 0.04 * step, 0.0]
            out = t.update([seg(square(10, 10 + 5 * step), cls)], [np.median(moved, axis=0)],
                           points=[moved])
        assert (out[0].object_id == f"{snake(cls)}_1") == follows
        out = t.update([seg(square(10, 10), cls)], [np.median(bar, axis=0)], points=[bar])
        assert (out[0].object_id == f"{snake(cls)}_1") != follows
    # a hook seen from a side not seen before (its points 6 cm off the kept ones, its centroid
    # near where the hook is): the same hook
    t = Tracker()
    t.update([seg(square(10, 10), "Hook")], [np.median(bar, axis=0)], points=[bar])
    side = bar[:25] + [0.0, 0.0, 0.06]
    out = t.update([seg(square(10, 10), "Hook")], [np.median(side, axis=0)], points=[side])
    assert [o.object_id for o in out] == ["hook_1"]


def test_pieces_do_not_carry_a_hooks_points_along():
    """A piece half on a hook and half beyond it, further each frame (a strip of wall taken
    for hook, growing): the hook keeps only what continues it, near where it first was."""
    t = Tracker()
    bar = np.stack([np.linspace(0.0, 0.12, 50), np.zeros(50), np.full(50, 1.3)], axis=1)
    t.update([seg(square(10, 10), "Hook")], [np.median(bar, axis=0)], points=[bar])
    for step in range(1, 12):
        strip = np.stack([np.full(20, 0.06), np.linspace(0.0, 0.04 * step, 20), np.full(20, 1.3)], axis=1)
        piece = np.concatenate([bar[5:45], strip])
        out = t.update([seg(square(10, 10), "Hook"), seg(square(30, 10), "Hook")],
                       [np.median(bar, axis=0), np.median(piece, axis=0)], points=[bar, piece])
        assert [o.object_id for o in out] == ["hook_1"]  # a piece of it
    assert t.tracks[0].points[:, 1].max() <= t.params.max_thing_radius_m + 1e-6


def test_voxel_sample_keeps_the_extent_and_at_most_the_limit():
    from services.perception.tracker import voxel_sample
    pts = _patch(0.0, 1.0, 0.0, 1.0, step=0.005)  # 40 000 points
    kept = voxel_sample(pts, 0.01, 500)
    assert len(kept) <= 500
    assert np.ptp(kept[:, 0]) > 0.9 and np.ptp(kept[:, 1]) > 0.9
    few = pts[:10]
    assert len(voxel_sample(few, 0.01, 500)) == len(np.unique(np.floor(few / 0.01), axis=0))


def test_two_tracks_of_one_hook_become_one():
    """A hook first seen half hidden, then its other half beside it (too little of it on the
    first half's points to be a piece: a new track), then whole: once the first track's kept
    points have grown over the second's, the two are one hook, under the first id."""
    t = Tracker()
    bar = np.stack([np.linspace(0.0, 0.12, 50), np.zeros(50), np.full(50, 1.3)], axis=1)
    left, right = bar[:25], bar[25:]
    t.update([seg(square(10, 10), "Hook")], [np.median(left, axis=0)], points=[left])
    out = t.update([seg(square(10, 10), "Hook"), seg(square(10, 40), "Hook")],
                   [np.median(left, axis=0), np.median(right, axis=0)], points=[left, right])
    assert sorted(o.object_id for o in out) == ["hook_1", "hook_2"]
    for _ in range(8):
        out = t.update([seg(square(10, 10, size=20), "Hook")], [np.median(bar, axis=0)], points=[bar])
    assert t.known_ids() == {"hook_1"}
    out = t.update([seg(square(10, 10), "Hook"), seg(square(10, 40), "Hook")],
                   [np.median(left, axis=0), np.median(right, axis=0)], points=[left, right])
    assert [o.object_id for o in out] == ["hook_1"]
    # two hooks 30 cm apart stay two
    other = bar + [0.0, 0.3, 0.0]
    out = t.update([seg(square(10, 10, size=20), "Hook"), seg(square(40, 10, size=20), "Hook")],
                   [np.median(bar, axis=0), np.median(other, axis=0)], points=[bar, other])
    assert sorted(o.object_id for o in out) == ["hook_1", "hook_3"]

import dataclasses

import numpy as np
import pytest

from hanging.schema import Query, QuerySet
from services.perception.config import PerceptionConfig
from services.perception.core import FrameError, Perception

CLASSES = ("background", "Floor", "Mug")


class RayCastLabels:
    """Stands in for the network in these query-semantics tests: it returns the ray caster's
    exact labels (floor -> Floor, every box -> Mug) and counts its calls. The real network is
    exercised in test_training.py on simulated frames."""

    classes = CLASSES
    version = 1

    def __init__(self):
        self.labels: dict[int, np.ndarray] = {}
        self.calls = 0
        self.regions: list = []  # per call, the changed box perception asked about (or None)

    def predict(self, rgb, depth, min_confidence=None, reclaim=(), part_reclaim=(), known=None,
                near_view=(0.0, 1.0, ()), searched_out=None, memo=None, candidates_out=None,
                part_wholes=None):
        self.calls += 1
        self.part_wholes = part_wholes
        self.regions.append(None if memo is None else memo.region)
        return self.labels[self._current]

    def feed(self, frame, labels):
        self.labels[frame.frame_id] = np.minimum(labels, 2)
        self._current = frame.frame_id
        return frame


def boxes(caster, z_left=0.0, x_right=0.15, z_right=0.0):
    s = 0.12
    return [
        caster.Box(np.array([-0.2, 0.0, z_left]), np.array([-0.2 + s, s, z_left + s]), 1),
        caster.Box(np.array([x_right, 0.0, z_right]), np.array([x_right + s, s, z_right + s]), 2),
    ]


@pytest.fixture
def rig(caster):
    caster.width, caster.height, caster.f = 320, 240, 277.0
    seg = RayCastLabels()
    perception = Perception(seg, PerceptionConfig(track_min_hits=1))  # one frame per view
    pose = caster.look_at((0.0, -1.0, 0.7), (0.0, 0.0, 0.05))
    n = [0]

    def shoot(scene_boxes, stamp):
        n[0] += 1
        frame, labels = caster.render(pose, scene_boxes, stamp=stamp, frame_id=n[0])
        return perception.process(seg.feed(frame, labels))

    return perception, seg, shoot


def ask(perception, *queries, iteration=1):
    perception.set_queries(QuerySet(iteration, tuple(Query(*q) for q in queries)))


def texts(batch):
    return sorted(t.text() for t in batch.triples)


def test_no_queries_means_no_answer_and_no_network_run(rig, caster):
    perception, seg, shoot = rig
    assert shoot(boxes(caster), 0.0) is None
    assert seg.calls == 0


def test_unknown_object_gives_an_empty_answer_with_a_note(rig, caster):
    perception, seg, shoot = rig
    ask(perception, ("contact", "mug_9", ""), ("relative_movement", "kettle_1", "floor"))
    batch, masks = shoot(boxes(caster), 0.0)
    assert batch.triples == () and masks.objects == () and masks.contacts == ()
    assert any("unknown object 'mug_9'" in n for n in batch.notes)
    assert any("kettle_1" in n for n in batch.notes)


def test_contact_queries_answer_only_the_queried_pairs(rig, caster):
    perception, seg, shoot = rig
    ask(perception, ("objects", "", ""))
    batch, _ = shoot(boxes(caster, z_left=0.05), 0.0)  # left box floats 5 cm up
    assert texts(batch) == ["is_a floor Floor", "is_a mug_1 Mug", "is_a mug_2 Mug"]
    ask(perception, ("contact", "mug_1", ""), iteration=2)
    batch, masks = shoot(boxes(caster, z_left=0.05), 0.1)
    assert batch.iteration == 2
    assert texts(batch) == ["-contacts mug_1 floor", "-contacts mug_1 mug_2"]
    assert masks.contacts == ()
    ask(perception, ("contact", "mug_2", "floor"), iteration=3)
    batch, masks = shoot(boxes(caster, z_left=0.05), 0.2)
    # with the contact, its vertical order: the floor is below, the box's side is no support
    assert texts(batch) == ["-below mug_2 floor", "below floor mug_2", "contacts mug_2 floor"]
    (cm,) = masks.contacts
    assert (cm.subject, cm.object) == ("mug_2", "floor")
    assert cm.subject_mask.any() and cm.object_mask.any()
    assert {m.object_id for m in masks.objects} == {"mug_2", "floor"}


def test_movement_within_two_frames_in_metres_per_second(rig, caster):
    perception, seg, shoot = rig
    ask(perception, ("relative_movement", "mug_1", ""))
    batch, _ = shoot(boxes(caster, z_left=0.30), 0.0)
    # first frame ever: no movement can be measured yet, and it says so
    assert batch.triples == () and any("no previous frame" in n for n in batch.notes)
    batch, _ = shoot(boxes(caster, z_left=0.27, x_right=0.13), 0.1)  # falls 0.3 m/s; mug_2 comes closer
    assert "moves_down mug_1 floor" in texts(batch)
    assert "approaches mug_1 mug_2" in texts(batch)


def test_queries_arriving_late_still_answer_movement_at_the_next_frame(rig, caster):
    perception, seg, shoot = rig
    assert shoot(boxes(caster), 0.0) is None  # nobody asked: nothing run
    ask(perception, ("relative_movement", "mug_2", "floor"))
    # the previous frame is segmented on demand, so one frame suffices
    batch, _ = shoot(boxes(caster), 0.1)
    assert texts(batch) == ["-moves_down mug_2 floor", "stillness mug_2 floor"]


def test_see_all_gives_every_object_unasked_for_offline_tools(rig, caster):
    perception, seg, _ = rig
    pose = caster.look_at((0.0, -1.0, 0.7), (0.0, 0.0, 0.05))
    frame, labels = caster.render(pose, boxes(caster), stamp=0.0, frame_id=1)
    masks = perception.see_all(seg.feed(frame, labels))
    assert sorted((m.object_id, m.class_name) for m in masks.objects) == [
        ("floor", "Floor"), ("mug_1", "Mug"), ("mug_2", "Mug")]
    assert all(m.mask.any() for m in masks.objects) and masks.contacts == ()


def test_bad_frames_raise_typed_errors(rig, caster):
    perception, seg, shoot = rig
    ask(perception, ("objects", "", ""))
    frame, labels = caster.render(caster.look_at((0, -1, 0.7), (0, 0, 0)), boxes(caster))
    bad = {
        "dtype": dataclasses.replace(frame, depth=frame.depth.astype(np.float64)),
        "missing_depth": dataclasses.replace(frame, depth=np.zeros((0,), np.float32)),
        "shape": dataclasses.replace(frame, rgb=frame.rgb[:, :, :2]),
        "depth_values": dataclasses.replace(frame, depth=np.full_like(frame.depth, np.nan)),
        "camera": dataclasses.replace(frame, camera="wrist_cam"),
    }
    for kind, f in bad.items():
        with pytest.raises(FrameError) as err:
            perception.process(f)
        assert err.value.kind == kind
    with pytest.raises(ValueError, match="unknown query predicate"):
        ask(perception, ("colour", "mug_1", ""))


def test_swap_model_takes_effect_on_the_next_frame(rig, caster):
    perception, seg, shoot = rig
    ask(perception, ("objects", "", ""))
    shoot(boxes(caster), 0.0)
    other = RayCastLabels()
    perception.swap_model(other)
    _, labels = caster.render(caster.look_at((0.0, -1.0, 0.7), (0.0, 0.0, 0.05)), boxes(caster))
    frame, _ = caster.render(caster.look_at((0.0, -1.0, 0.7), (0.0, 0.0, 0.05)), boxes(caster),
                             stamp=0.1, frame_id=99)
    batch, _ = perception.process(other.feed(frame, labels))
    assert other.calls == 1 and seg.calls == 1
    assert "is_a mug_1 Mug" in texts(batch)  # ids survive the swap
    stages = dict(batch.stage_ms)  # what the frame cost travels with its answer
    assert {"network", "total"} <= stages.keys() and stages["total"] > 0 and stages["total"] >= stages["network"] >= 0


def test_core_modules_never_import_the_bus():
    import ast
    import pathlib

    import services.perception as pkg

    for path in pathlib.Path(pkg.__file__).parent.glob("*.py"):
        if path.name in ("node.py", "main.py"):
            continue
        tree = ast.parse(path.read_text())
        names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {(n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert not names & {"zenoh", "msgpack"}, path.name


def test_no_contact_seen_between_two_objects_both_cut_off_by_the_border_is_no_answer(rig, caster):
    perception, seg, shoot = rig
    s = 0.12
    cut = [caster.Box(np.array([-0.8, 0.0, 0.05]), np.array([-0.8 + s, s, 0.05 + s]), 1),  # floats
           caster.Box(np.array([0.15, 0.0, 0.05]), np.array([0.15 + s, s, 0.05 + s]), 2)]
    ask(perception, ("objects", "", ""))
    batch, masks = shoot(cut, 0.0)
    edge = {m.object_id: m.mask for m in masks.objects}
    assert edge["mug_1"][:, 0].any() and not edge["mug_2"][:, :3].any()  # mug_1 is cut off
    ask(perception, ("contact", "mug_1", "floor"), ("contact", "mug_2", "floor"), iteration=2)
    batch, _ = shoot(cut, 0.1)
    # the floor is cut off by the border too: mug_1 may touch it out of view; mug_2 is all in view
    assert texts(batch) == ["-contacts mug_2 floor"]
    assert any(n.startswith("contact mug_1 floor:") and "not denied" in n for n in batch.notes)
    # resting on the floor, the contact is seen, cut off or not
    on_floor = [dataclasses.replace(cut[0], lo=cut[0].lo - [0, 0, 0.05], hi=cut[0].hi - [0, 0, 0.05]), cut[1]]
    batch, _ = shoot(on_floor, 0.2)
    assert "contacts mug_1 floor" in texts(batch)
    # and with the rule off (0 px), every queried pair is answered
    perception.config = dataclasses.replace(perception.config, contact_cut_border_px=0)
    batch, _ = shoot(cut, 0.3)
    assert texts(batch) == ["-contacts mug_1 floor", "-contacts mug_2 floor"]


def test_a_pair_seen_touching_keeps_touching_until_the_looser_test_fails(rig, caster):
    """A Schmitt trigger on contact: a box lifted just past where a fresh look denies its
    contact with the floor still touches for a perception that saw it touch a moment ago; a
    box lifted well clear does not, and neither does one seen touching too long ago."""
    del rig  # (it sets the caster's camera)
    config = PerceptionConfig(track_min_hits=1)

    def answer(perception, seg, z, stamp, frame_id):
        pose = caster.look_at((0.0, -1.0, 0.7), (0.0, 0.0, 0.05))
        frame, labels = caster.render(pose, boxes(caster, z_left=z), stamp=stamp, frame_id=frame_id)
        perception.set_queries(QuerySet(frame_id, (Query("objects", ""), Query("contact", "mug_1", "floor"))))
        batch, _ = perception.process(seg.feed(frame, labels))
        return next((not t.negated for t in batch.triples if t.predicate == "contacts"), None)

    def fresh():
        seg = RayCastLabels()
        return Perception(seg, config), seg

    denied = next(z for z in np.arange(0.0, 0.06, 0.0025) if answer(*fresh(), z, 0.0, 1) is False)
    assert 0.0 < denied < 0.05
    p, seg = fresh()
    assert answer(p, seg, 0.0, 0.0, 1)  # on the floor
    assert answer(p, seg, denied, 0.1, 2)  # just past: still touching
    assert answer(p, seg, 0.07, 0.2, 3) is False  # well clear
    p, seg = fresh()
    assert answer(p, seg, 0.0, 0.0, 1)
    assert answer(p, seg, denied, config.contact_keep_s + 0.1, 2) is False  # too long ago
    off = Perception(RayCastLabels(), dataclasses.replace(config, contact_keep_factor=1.0))
    assert answer(off, off.model, 0.0, 0.0, 1) and answer(off, off.model, denied, 0.1, 2) is False


def test_a_still_picture_from_a_still_head_reuses_the_network_labels(rig, caster):
    perception, seg, shoot = rig
    ask(perception, ("contact", "mug_1", ""))
    shoot(boxes(caster), 0.0)
    shoot(boxes(caster), 0.1)  # the same picture: the labels of the frame before
    assert (seg.calls, perception.labels_reused) == (1, 1)
    batch, _ = shoot(boxes(caster, x_right=0.16), 0.2)  # a box moved 1 cm: run again
    assert (seg.calls, perception.labels_reused) == (2, 1)
    assert texts(batch)  # still answered


def test_a_still_picture_reuses_the_contact_answers_of_the_frame_before(rig, caster):
    perception, seg, shoot = rig
    ask(perception, ("contact", "mug_1", ""), ("contact", "mug_2", ""))
    first, masks = shoot(boxes(caster), 0.0)
    assert perception.contacts_reused == 0
    pairs = len({frozenset((t.subject, t.object)) for t in first.triples if t.predicate == "contacts"})
    again, masks_again = shoot(boxes(caster), 0.1)  # the same picture, the same masks
    assert perception.contacts_reused == pairs >= 2
    assert texts(again) == texts(first)
    assert [(c.subject, c.object) for c in masks_again.contacts] == \
        [(c.subject, c.object) for c in masks.contacts]
    moved, _ = shoot(boxes(caster, z_right=0.1), 0.2)  # a box lifted 10 cm: measured again
    # ... but for the other box on the floor, away from it, and the two boxes, too far apart
    # to touch (core.contact_window)
    assert perception.contacts_reused == pairs + 2
    assert "-contacts mug_2 floor" in texts(moved) and "contacts mug_2 floor" in texts(again)


def test_a_thing_moved_before_a_still_head_asks_the_network_for_its_box_alone(rig, caster):
    from services.perception.core import mask_box, changed_pixels
    perception, seg, shoot = rig
    ask(perception, ("contact", "mug_1", ""))
    shoot(boxes(caster), 0.0)
    first = perception._segmented[0]
    shoot(boxes(caster, x_right=0.16), 0.1)  # the right box moved 1 cm
    moved = changed_pixels(first, perception._segmented[0], 0.002, 8)
    y0, y1, x0, x1 = mask_box(moved)
    assert seg.regions == [None, (y0, y1, x0, x1)]
    assert moved[y0:y1, x0:x1].any() and not moved[:y0].any() and not moved[:, x1:].any()
    assert (y1 - y0) * (x1 - x0) < 0.5 * moved.size  # one box's edge, not the frame


def test_a_pair_away_from_what_moved_keeps_its_contact_answer(rig, caster):
    perception, seg, shoot = rig
    s = 0.12

    def scene(x_far, x_second=0.0):
        return [caster.Box(np.array([-0.2, 0.0, 0.0]), np.array([-0.2 + s, s, s]), 1),
                caster.Box(np.array([x_second, 0.0, 0.0]), np.array([x_second + s, s, s]), 2),
                caster.Box(np.array([x_far, 0.0, 0.0]), np.array([x_far + 0.06, 0.06, 0.06]), 3)]

    ask(perception, ("contact", "mug_1", "mug_2"))
    first, _ = shoot(scene(0.25), 0.0)
    assert texts(first) == ["-contacts mug_1 mug_2"]
    again, _ = shoot(scene(0.26), 0.1)  # the far box moved 1 cm; the pair did not
    assert seg.calls == 2 and perception.labels_reused == 0  # the picture changed
    assert perception.contacts_reused == 1 and texts(again) == texts(first)
    beyond, _ = shoot(scene(0.135), 0.2)  # within 1.5 cm of the pair, but beyond its gap
    assert perception.contacts_reused == 2 and texts(beyond) == texts(first)
    near, _ = shoot(scene(-0.07), 0.3)  # in the gap between the pair
    assert perception.contacts_reused == 2 and texts(near) == texts(first)  # measured again
    shoot(scene(-0.07, x_second=0.01), 0.4)  # the second box of the pair moved 1 cm
    assert perception.contacts_reused == 2


def test_changed_pixels_are_those_recoloured_or_moved_in_depth_from_the_same_pose(caster):
    from services.perception.core import mask_box, changed_pixels

    caster.width, caster.height, caster.f = 64, 48, 60.0
    pose = caster.look_at((0.0, -1.0, 0.7), (0.0, 0.0, 0.05))
    a, _ = caster.render(pose, boxes(caster), stamp=0.0, frame_id=1)
    b = dataclasses.replace(a, frame_id=2, rgb=a.rgb.copy(), depth=a.depth.copy())
    assert not changed_pixels(a, b, 0.002, 8).any()
    b.rgb[0, :5] = 255 - b.rgb[0, :5]  # 5 pixels recoloured
    b.rgb[3, 7] = np.clip(b.rgb[3, 7].astype(int) + 8, 0, 255)  # within the colour tolerance
    assert np.count_nonzero(changed_pixels(a, b, 0.002, 8)) == 5
    b.depth[1, :3] += 0.01  # 3 more moved in depth
    b.depth[2, 9] += 0.001  # within the depth tolerance
    moved = changed_pixels(a, b, 0.002, 8)
    assert np.count_nonzero(moved) == 8 and mask_box(moved) == (0, 2, 0, 5)
    assert mask_box(np.zeros_like(moved)) is None
    turned = caster.look_at((0.0, -1.0, 0.71), (0.0, 0.0, 0.05))
    c, _ = caster.render(turned, boxes(caster), stamp=0.0, frame_id=3)
    assert changed_pixels(a, c, 1.0, 255) is None  # the camera moved: anything may have


class RayCastLabelsWithPart(RayCastLabels):
    """... and marks the top third of each box's pixels as a learned part of the mug."""

    classes = CLASSES + ("MugSuppByHook",)
    part_of = (("MugSuppByHook", "Mug"),)

    def feed(self, frame, labels):
        frame = super().feed(frame, labels)
        lab = self.labels[frame.frame_id].copy()
        rows = np.flatnonzero((lab == 2).any(axis=1))
        top = rows[: max(1, len(rows) // 3)]
        lab[top] = np.where(lab[top] == 2, 3, lab[top])
        self.labels[frame.frame_id] = lab
        return frame


def test_a_still_picture_reuses_the_refined_parts_of_the_frame_before(caster, monkeypatch):
    """A frame that reuses the network's labels also reuses each whole's refined part (cut to
    its protrusion), as long as the part's region and the whole's mask are the same."""
    import services.perception.core as core

    cuts = []

    def counting_cut(region, *args, **kwargs):
        cuts.append(int(region.sum()))
        return region, None  # boxes have no body of revolution: the region stands

    monkeypatch.setattr(core, "cut_to_protrusion", counting_cut)
    caster.width, caster.height, caster.f = 320, 240, 277.0
    seg = RayCastLabelsWithPart()
    perception = Perception(seg, PerceptionConfig(track_min_hits=1))
    pose = caster.look_at((0.0, -1.0, 0.7), (0.0, 0.0, 0.05))

    def shoot(scene_boxes, stamp, frame_id):
        frame, labels = caster.render(pose, scene_boxes, stamp=stamp, frame_id=frame_id)
        ask(perception, ("objects", "", ""), iteration=frame_id)
        _batch, masks = perception.process(seg.feed(frame, labels))
        return {m.object_id: m.mask for m in masks.objects if m.class_name == "MugSuppByHook"}

    first = shoot(boxes(caster), 0.0, 1)
    assert len(first) == 2 and len(cuts) == 2
    again = shoot(boxes(caster), 0.1, 2)  # the same picture: the parts of the frame before
    assert len(cuts) == 2 and seg.calls == 1
    assert first.keys() == again.keys() and all(np.array_equal(first[k], again[k]) for k in first)
    shoot(boxes(caster, z_right=0.1), 0.2, 3)  # a box lifted: the network and the cuts again
    assert seg.calls == 2 and len(cuts) > 2


def test_a_thing_on_the_floor_keeps_its_contact_answer_while_the_floor_changes_far_away(rig, caster):
    perception, seg, shoot = rig
    s = 0.12

    def scene(x_far):
        return [caster.Box(np.array([-0.2, 0.0, 0.0]), np.array([-0.2 + s, s, s]), 1),
                caster.Box(np.array([x_far, 0.0, 0.0]), np.array([x_far + 0.06, 0.06, 0.06]), 2)]

    ask(perception, ("contact", "mug_1", "floor"))
    first, _ = shoot(scene(0.25), 0.0)
    assert "contacts mug_1 floor" in texts(first)
    def floor():
        return next(t.mask for t in perception.tracker.tracks if t.object_id == "floor").copy()
    floor_before = floor()
    again, _ = shoot(scene(0.27), 0.1)  # the far box moved 2 cm: the floor's mask changed there
    assert not np.array_equal(floor_before, floor())
    assert perception.contacts_reused == 1 and texts(again) == texts(first)
    near, _ = shoot(scene(-0.06), 0.2)  # now beside the first box: measured again
    assert perception.contacts_reused == 1 and texts(near) == texts(first)


class RayCastLabelsWithUnsurePart(RayCastLabelsWithPart):
    """... and says how sure its head was of them: ``prob`` on every part pixel, against a
    calibrated threshold of 0.5 (what a real head's candidates carry)."""

    def __init__(self, prob):
        super().__init__()
        self.prob = prob

    def predict(self, *args, candidates_out=None, **kwargs):
        labels = super().predict(*args, **kwargs)
        if candidates_out is not None:
            from services.perception.part_head import PartCandidates
            part = labels == 3
            candidates_out["MugSuppByHook"] = PartCandidates(part, np.where(part, self.prob, 0.0).astype(np.float32),
                                                             1.0, sure=0.5)
        return labels


@pytest.mark.parametrize("prob", [0.3, 0.9])
def test_a_whole_cut_by_the_frame_keeps_a_part_only_where_its_head_was_sure(caster, monkeypatch, prob):
    """The body fitted to what the frame leaves of a whole is no check on its head: a whole
    a fifth of whose outline is the frame's edge keeps a part only where the head was as
    sure as its calibrated threshold somewhere on it; a whole seen whole keeps it anyway."""
    import services.perception.core as core
    from services.perception.parts import outline_on_frame_edge

    monkeypatch.setattr(core, "cut_to_protrusion", lambda region, *a, **k: (region, None))
    caster.width, caster.height, caster.f = 320, 240, 277.0
    seg = RayCastLabelsWithUnsurePart(prob)
    perception = Perception(seg, PerceptionConfig(track_min_hits=1))
    frame, labels = caster.render(caster.look_at((0.0, -1.0, 0.7), (0.0, 0.0, 0.05)),
                                  boxes(caster, x_right=0.62), stamp=0.0, frame_id=1)
    ask(perception, ("objects", "", ""), iteration=1)
    _batch, masks = perception.process(seg.feed(frame, labels))
    mugs = [m for m in masks.objects if m.class_name == "Mug"]
    parts = {m.object_id for m in masks.objects if m.class_name == "MugSuppByHook"}
    cut = {m.object_id: outline_on_frame_edge(m.mask) > 0.2 for m in mugs}
    assert sorted(cut.values()) == [False, True]  # one box in view, one the frame's edge cuts
    expected = {w for w, c in cut.items() if not c or prob >= 0.5}
    assert parts == {f"{w}_mugsuppbyhook" for w in expected}


def test_the_outline_share_on_the_frames_edge():
    from services.perception.parts import outline_on_frame_edge
    m = np.zeros((20, 30), bool)
    m[5:15, 5:15] = True
    assert outline_on_frame_edge(m) == 0.0
    m[:] = False
    m[10:, 20:] = True  # the frame's corner: 19 of its 36 outline pixels on the frame.s edge
    assert outline_on_frame_edge(m) == 19 / 36
    assert outline_on_frame_edge(np.zeros((4, 4), bool)) == 0.0


def test_a_whole_the_frame_cuts_beyond_the_set_share_has_no_part_however_sure(caster, monkeypatch):
    """``part_none_when_cut_by_frame``: a whole more of whose outline is the frame's edge
    than this loses its part even where the head was sure of it; one seen whole keeps it."""
    import services.perception.core as core
    from services.perception.parts import outline_on_frame_edge

    monkeypatch.setattr(core, "cut_to_protrusion", lambda region, *a, **k: (region, None))
    caster.width, caster.height, caster.f = 320, 240, 277.0
    seg = RayCastLabelsWithUnsurePart(0.9)
    frame, labels = caster.render(caster.look_at((0.0, -1.0, 0.7), (0.0, 0.0, 0.05)),
                                  boxes(caster, x_right=0.62), stamp=0.0, frame_id=1)
    found = {}
    for share in (1.0, 0.1):
        perception = Perception(seg, PerceptionConfig(track_min_hits=1, part_none_when_cut_by_frame=share))
        ask(perception, ("objects", "", ""), iteration=1)
        _batch, masks = perception.process(seg.feed(frame, labels))
        edge = {m.object_id: outline_on_frame_edge(m.mask) for m in masks.objects if m.class_name == "Mug"}
        found[share] = {m.object_id for m in masks.objects if m.class_name == "MugSuppByHook"}
    cut = [w for w, e in edge.items() if e > 0.1]
    assert len(cut) == 1 and len(edge) == 2  # one box seen whole, one the frame's edge cuts
    assert found[1.0] == {f"{w}_mugsuppbyhook" for w in edge}
    assert found[0.1] == {f"{w}_mugsuppbyhook" for w in edge if w not in cut}


def test_the_share_of_a_cut_whole_without_a_part_is_checked():
    with pytest.raises(ValueError, match="part_none_when_cut_by_frame"):
        PerceptionConfig(part_none_when_cut_by_frame=1.5)


def test_part_heads_are_given_the_wholes_split_as_perception_splits_its_objects(caster):
    """Two boxes overlapping in the picture, one 25 cm behind the other, are one piece of the
    network's labels and two objects of perception's: the heads look at those two, each on
    its own (``part_wholes_split``; off: the network's piece as it is)."""
    from services.perception.segmentation import instances

    caster.width, caster.height, caster.f = 320, 240, 277.0
    s = 0.12
    scene = [caster.Box(np.array([-0.1, 0.0, 0.0]), np.array([-0.1 + s, s, s]), 1),
             caster.Box(np.array([-0.02, 0.25, 0.0]), np.array([-0.02 + s, 0.25 + s, s]), 2)]
    frame, labels = caster.render(caster.look_at((0.0, -1.0, 0.3), (0.0, 0.0, 0.05)), scene,
                                  stamp=0.0, frame_id=1)
    for split in (True, False):
        seg = RayCastLabels()
        perception = Perception(seg, PerceptionConfig(track_min_hits=1, part_wholes_split=split))
        ask(perception, ("objects", "", ""))
        _batch, masks = perception.process(seg.feed(frame, labels))
        mugs = [m.mask for m in masks.objects if m.class_name == "Mug"]
        pieces = instances(seg.labels[1], CLASSES)
        pieces = [p for p in pieces if p.class_name == "Mug"]
        assert len(pieces) == 1
        if split:
            assert len(mugs) == 2
            given = sorted((p.mask for p in seg.part_wholes(pieces)), key=lambda m: m.sum())
            assert len(given) == 2
            assert all(np.array_equal(g, m) for g, m in zip(given, sorted(mugs, key=lambda m: m.sum())))
        else:
            assert seg.part_wholes is None

"""The part learner's core on synthetic observations, with a real exemplar store on disk."""

import numpy as np

from hanging.schema import (BeliefState, CameraIntrinsics, ConceptEvent, ContactMask, Frame,
                            MaskSet, ObjectMask, Situation)
from services.part_learning.config import PartLearningConfig
from services.part_learning.core import PartLearner
from services.part_learning.store import ExemplarStore

from .test_labels_store import _level_camera

K = CameraIntrinsics(80, 60, 100.0, 100.0, 40.0, 30.0)


def _observation(frame_id: int, contact_row: int, shift: int = 0):
    """A bar (hook) across rows 30-31 and a mug around it; the contact pixels are one row."""
    rng = np.random.default_rng(frame_id)
    rgb = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)  # distinct views: no dedup
    depth = np.full((60, 80), 1.0, np.float32)
    hook = np.zeros((60, 80), bool)
    hook[30:32, 10:70] = True
    mug = np.zeros((60, 80), bool)
    mug[20:30, 20 + shift:40 + shift] = True
    mug[32:45, 20 + shift:40 + shift] = True
    contact = np.zeros_like(mug)
    contact[contact_row, 25 + shift:35 + shift] = True
    frame = Frame(frame_id, float(frame_id), "head_cam", rgb, depth, K, _level_camera())
    masks = MaskSet(frame_id, float(frame_id), (ObjectMask("mug_1", "Mug", mug), ObjectMask("hook_1", "Hook", hook)),
                    (ContactMask("mug_1", "hook_1", contact, hook & np.roll(contact, 2, axis=0)),))
    return frame, masks


def _learner(tmp_path):
    learner = PartLearner(ExemplarStore(tmp_path / "store"), PartLearningConfig(min_part_px=4, settle_s=0.0))
    learner.on_concept(ConceptEvent("MugSuppByHook", "Mug", "Hook", "Mug and ...", 0, ""))
    learner.on_beliefs(BeliefState(1, 1.0, (Situation("support(mug_1,hook_1)", "Support",
                                                       (("Supportee", "mug_1"), ("Supporter", "hook_1"))),)))
    return learner


def test_an_exemplar_is_stored_where_the_hook_holds_the_mug_up(tmp_path):
    learner = _learner(tmp_path)
    frame, masks = _observation(1, contact_row=29)  # the mug's pixels resting on the bar
    learner.on_frame(frame)
    stored = learner.on_masks(masks)
    assert len(stored) == 1
    item = learner.store.list("MugSuppByHook")[0]
    d = learner.store.load(item)
    ys, _ = np.nonzero(d["part_mask"])
    assert d["part_mask"][29, 25:35].all() and ys.max() < 30  # grown over the mug above the bar
    assert learner.due_for_training(0.0) == []  # 1 < min_exemplars


def test_a_contact_from_below_the_hook_is_not_the_part(tmp_path):
    learner = _learner(tmp_path)
    frame, masks = _observation(2, contact_row=32)  # the mug touches the bar from underneath
    learner.on_frame(frame)
    assert learner.on_masks(masks) == []
    assert learner.skipped["no_load_bearing"] == 1 and learner.store.count("MugSuppByHook") == 0


def _support_beliefs(*more: Situation) -> BeliefState:
    return BeliefState(1, 1.0, (Situation("support(mug_1,hook_1)", "Support",
                                          (("Supportee", "mug_1"), ("Supporter", "hook_1"))),) + more)


def test_no_exemplar_while_the_gripper_holds_the_mug_or_it_moves(tmp_path):
    """The hook holds the mug up alone only once the agent's hand let go and it came to rest."""
    learner = _learner(tmp_path)
    frame, masks = _observation(3, contact_row=29)
    gripper = np.zeros_like(masks.objects[0].mask)
    gripper[40:45, 20:25] = True
    held = MaskSet(masks.frame_id, masks.stamp, masks.objects + (ObjectMask("gripper_1", "Gripper", gripper),),
                   masks.contacts + (ContactMask("gripper_1", "mug_1", gripper, masks.objects[0].mask & gripper),))
    learner.on_frame(frame)
    assert learner.on_masks(held) == []
    learner.on_beliefs(_support_beliefs(Situation("movement(mug_1)", "Movement", (("Mover", "mug_1"),))))
    assert learner.on_masks(masks) == []
    assert learner.skipped["unsettled"] == 2 and learner.store.count("MugSuppByHook") == 0
    learner.on_beliefs(_support_beliefs())  # at rest, let go
    assert len(learner.on_masks(masks)) == 1


def test_with_whole_in_view_no_exemplar_of_a_mug_cut_off_by_the_edge_of_the_picture(tmp_path):
    learner = _learner(tmp_path)
    learner.cfg = PartLearningConfig(min_part_px=4, settle_s=0.0, whole_in_view=True)
    frame, masks = _observation(5, contact_row=29)
    mug = masks.objects[0].mask.copy()
    mug[32:45, 0:20] = True  # the mug's lower part runs off the left edge
    cut_off = MaskSet(masks.frame_id, masks.stamp, (ObjectMask("mug_1", "Mug", mug),) + masks.objects[1:],
                      masks.contacts)
    learner.on_frame(frame)
    assert learner.on_masks(cut_off) == [] and learner.skipped["cut_off"] == 1
    assert len(learner.on_masks(masks)) == 1


def test_a_support_is_watched_for_settle_s_before_its_first_exemplar(tmp_path):
    learner = PartLearner(ExemplarStore(tmp_path / "store"), PartLearningConfig(min_part_px=4, settle_s=1.0))
    learner.on_concept(ConceptEvent("MugSuppByHook", "Mug", "Hook", "Mug and ...", 0, ""))
    learner.on_beliefs(_support_beliefs())
    for k, stamp, stored in ((1, 10.0, False), (2, 10.6, False), (3, 11.0, True)):
        frame, masks = _observation(k, contact_row=29, shift=k)
        masks = MaskSet(masks.frame_id, stamp, masks.objects, masks.contacts)
        learner.on_frame(frame)
        assert bool(learner.on_masks(masks)) == stored, k
    learner.on_beliefs(BeliefState(2, 2.0))  # the support ended...
    learner.on_beliefs(_support_beliefs())  # ... and formed again: watched anew
    frame, masks = _observation(4, contact_row=29, shift=4)
    learner.on_frame(frame)
    assert learner.on_masks(MaskSet(masks.frame_id, 11.5, masks.objects, masks.contacts)) == []


def test_masks_without_their_frame_or_beliefs_store_nothing(tmp_path):
    learner = _learner(tmp_path)
    frame, masks = _observation(3, contact_row=29)
    assert learner.on_masks(masks) == []  # the frame never arrived
    learner.on_frame(frame)
    learner.on_beliefs(BeliefState(2, 2.0))  # the support ended
    assert learner.on_masks(masks) == []


def test_a_first_training_starts_when_collection_settles_short_of_the_target(tmp_path):
    """min_exemplars 4 is not reached; with 2 (quiet_min_exemplars) and none new for
    quiet_s, the concept is due once; a trained concept is not due again that way."""
    cfg = PartLearningConfig(min_part_px=4, min_exemplars=4, quiet_min_exemplars=2, quiet_s=10.0,
                             settle_s=0.0)
    learner = PartLearner(ExemplarStore(tmp_path / "store"), cfg)
    learner.on_concept(ConceptEvent("MugSuppByHook", "Mug", "Hook", "Mug and ...", 0, ""))
    learner.on_beliefs(BeliefState(1, 1.0, (Situation("support(mug_1,hook_1)", "Support",
                                                       (("Supportee", "mug_1"), ("Supporter", "hook_1"))),)))
    frame, masks = _observation(1, contact_row=29)
    learner.on_frame(frame)
    learner.on_masks(masks)
    assert learner.due_for_training(0.0) == []
    assert learner.due_for_training(20.0) == []  # quiet, but 1 < 2
    frame, masks = _observation(2, contact_row=29, shift=5)
    learner.on_frame(frame)
    assert learner.on_masks(masks)
    assert learner.due_for_training(21.0) == []  # a new one just came
    assert learner.due_for_training(30.0) == []
    (due,) = learner.due_for_training(31.0)
    assert due.concept == "MugSuppByHook"
    # the trainer is told it may train on that few (it used to refuse: "need at least 4")
    assert cfg.least_exemplars == 2 <= learner.store.count("MugSuppByHook")
    assert PartLearningConfig(min_exemplars=24, quiet_min_exemplars=12).least_exemplars == 24
    learner.mark_trained("MugSuppByHook", 2)
    assert learner.due_for_training(100.0) == []


def _learner_and_adder(tmp_path, cfg: PartLearningConfig):
    """A learner that knows MugSuppByHook, and ``add(k, situation, camera_pose)`` that stores
    a distinct exemplar of it directly."""
    from services.part_learning.store import Exemplar

    learner = PartLearner(ExemplarStore(tmp_path / "store"), cfg)
    learner.on_concept(ConceptEvent("MugSuppByHook", "Mug", "Hook", "Mug and ...", 0, ""))
    frame, masks = _observation(1, contact_row=29)
    mug, contact = masks.objects[0].mask, masks.contacts[0].subject_mask

    def add(k, situation="support(mug_1,hook_1)", camera_pose=None):
        rgb = np.random.default_rng(k).integers(0, 255, (60, 80, 3), dtype=np.uint8)
        learner.store.add(Exemplar("MugSuppByHook", "mug_1", "hook_1", situation, k, float(k),
                                   rgb, frame.depth, mug, contact, contact, camera_pose))
    return learner, add


def test_a_first_training_waits_for_exemplars_from_several_situations(tmp_path):
    learner, add = _learner_and_adder(tmp_path, PartLearningConfig(min_exemplars=3, min_situations=2,
                                                                   min_views=1))
    for k in range(4):  # one mug on one hook, watched at length
        add(k)
    assert learner.store.situations("MugSuppByHook") == 1
    assert learner.due_for_training(0.0) == []
    add(9, "support(mug_2,hook_3)")
    (due,) = learner.due_for_training(1.0)
    assert due.concept == "MugSuppByHook"


def test_a_concept_is_retrained_when_its_exemplars_come_from_twice_the_situations(tmp_path):
    """Trained on 4 exemplars of 2 situations: 2 more of those two are not enough (count
    rule: 8), 2 of new mugs (4 situations) are; with the situation rule off they are not."""
    def learner_after_first_training(path, growth):
        learner, add = _learner_and_adder(path, PartLearningConfig(
            min_exemplars=3, min_situations=2, min_views=1, retrain_situation_growth=growth))
        for k in range(4):
            add(k, f"support(mug_{k % 2},hook_1)")
        assert learner.due_for_training(0.0)
        learner.mark_trained("MugSuppByHook", 4, learner.store.situations("MugSuppByHook"))
        return learner, add

    learner, add = learner_after_first_training(tmp_path / "on", 2.0)
    add(10, "support(mug_0,hook_1)")
    add(11, "support(mug_1,hook_1)")
    assert learner.due_for_training(1.0) == []
    add(12, "support(mug_7,hook_4)")
    assert learner.due_for_training(2.0) == []  # 3 situations of 4
    add(13, "support(mug_8,hook_4)")
    (due,) = learner.due_for_training(3.0)
    assert due.concept == "MugSuppByHook"

    learner, add = learner_after_first_training(tmp_path / "off", 0.0)
    for k, sit in enumerate(("support(mug_7,hook_4)", "support(mug_8,hook_4)")):
        add(20 + k, sit)
    assert learner.due_for_training(1.0) == []
    # a training whose situations are unknown (a model from before they were recorded) is
    # retrained by count alone
    learner.mark_trained("MugSuppByHook", 4, 0)
    learner.cfg = PartLearningConfig(min_exemplars=3, min_views=1)
    assert learner.due_for_training(2.0) == []


def _pose_at(x: float, turn_deg: float = 0.0):
    """A camera at (x, 0, 1) whose optical axis (OpenCV z) is turned ``turn_deg`` about world x."""
    from hanging.schema import Pose

    half = np.radians(turn_deg) / 2
    return Pose((x, 0.0, 1.0), (float(np.cos(half)), float(np.sin(half)), 0.0, 0.0))


def test_distinct_views_counts_camera_poses_apart_in_place_or_direction():
    from services.part_learning.core import distinct_views

    same = [_pose_at(0.0), _pose_at(0.02), _pose_at(0.0, turn_deg=5)]
    assert distinct_views(same, apart_m=0.1, apart_deg=15) == 1
    assert distinct_views(same + [_pose_at(0.2)], 0.1, 15) == 2
    assert distinct_views(same + [_pose_at(0.0, turn_deg=30)], 0.1, 15) == 2
    assert distinct_views([], 0.1, 15) == 0


def test_a_first_training_waits_for_exemplars_from_several_camera_views(tmp_path):
    learner, add = _learner_and_adder(tmp_path, PartLearningConfig(min_exemplars=3, min_situations=1,
                                                                   min_views=2))
    for k in range(5):  # many exemplars, all from one look
        add(k, camera_pose=_pose_at(0.01 * k))
    assert learner.due_for_training(0.0) == []
    add(9, camera_pose=_pose_at(0.3))
    (due,) = learner.due_for_training(1.0)
    assert due.concept == "MugSuppByHook"
    assert learner.store.camera_poses("MugSuppByHook")[-1].position == (0.3, 0.0, 1.0)


def test_a_store_written_before_camera_poses_were_kept_opens_and_counts_none(tmp_path):
    import sqlite3

    from services.part_learning.store import SCHEMA

    root = tmp_path / "store"
    root.mkdir()
    db = sqlite3.connect(root / "index.sqlite")
    db.executescript(SCHEMA.replace(",\n    camera_pose TEXT NOT NULL DEFAULT ''", ""))
    assert "camera_pose" not in {r[1] for r in db.execute("PRAGMA table_info(exemplars)")}
    db.close()
    store = ExemplarStore(root)
    assert store.camera_poses("MugSuppByHook") == []
    learner = PartLearner(store, PartLearningConfig(min_part_px=4, min_situations=1, min_views=1,
                                                     settle_s=0.0))
    learner.on_concept(ConceptEvent("MugSuppByHook", "Mug", "Hook", "Mug and ...", 0, ""))
    learner.on_beliefs(BeliefState(1, 1.0, (Situation("support(mug_1,hook_1)", "Support",
                                                       (("Supportee", "mug_1"), ("Supporter", "hook_1"))),)))
    frame, masks = _observation(1, contact_row=29)
    learner.on_frame(frame)
    assert learner.on_masks(masks)  # stored, with the frame's camera pose
    assert store.camera_poses("MugSuppByHook")[0].position == tuple(frame.camera_pose.position)

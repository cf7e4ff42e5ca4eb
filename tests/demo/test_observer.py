"""The demo's observer ranks what the agent saw: steady, large sightings first (pure)."""

import numpy as np

from hanging.schema import MaskSet, ObjectMask
from services.demo.observer import Observer


def masks(frame_id, **sizes):
    objs = []
    for oid, px in sizes.items():
        m = np.zeros((20, 40), bool)
        m.ravel()[:px] = True
        objs.append(ObjectMask(oid, "Hook", m))
    return MaskSet(frame_id, 0.0, tuple(objs), ())


def beliefs(iteration, support=(), contact=()):
    from hanging.schema import BeliefState, Situation
    sits = [Situation(f"support({e},{r})", "Support", (("Supportee", e), ("Supporter", r)))
            for e, r in support]
    sits += [Situation(f"contact({a},{b})", "Contact",
                       (("ContactParticipant", a), ("ContactParticipant", b))) for a, b in contact]
    return BeliefState(iteration, 0.0, tuple(sits))


def test_supports_and_contacts_believed_lately_count_though_they_flickered_off():
    obs = Observer(rt=None)
    touching = [("hook_2", "mug_2"), ("hook_1", "mug_5")]
    obs._on_beliefs(beliefs(1, support=[("mug_1", "table_1"), ("mug_5", "hook_3")], contact=touching), None)
    obs._on_beliefs(beliefs(2, support=[("mug_1", "table_1")], contact=touching[:1]), None)
    assert obs.recent_pairs("Contact", 0.0) == [("hook_2", "mug_2")]  # believed now
    assert obs.recent_pairs("Contact") == sorted(touching)
    assert obs.recent_supports() == [("mug_1", "table_1"), ("mug_5", "hook_3")]


def test_a_hook_seen_in_many_frames_beats_one_that_was_larger_once():
    obs = Observer(rt=None)
    for k in range(20):
        obs._on_masks(masks(k, hook_1=300))  # the real hook, every frame
    obs._on_masks(masks(20, hook_1=300, hook_9=600))  # a gripper that looked like a hook, once
    assert obs.seen_lately("Hook", window_s=60.0) == ["hook_1", "hook_9"]
    assert obs.seen_lately("Mug", window_s=60.0) == []


def test_after_a_reset_only_objects_seen_since_are_candidates():
    import time
    from collections import deque

    from services.demo.scenario import Scenario, ScenarioConfig

    obs = Observer(rt=None)
    sc = Scenario(None, obs, ScenarioConfig(), say=lambda *_: None)
    obs.sightings["hook_1"] = deque([(time.monotonic() - 5.0, 300)])  # the old scene's hook
    obs.classes["hook_1"] = "Hook"
    assert obs.seen_lately("Hook", window_s=sc._window(60.0)) == ["hook_1"]
    sc.reset_at = time.monotonic() - 2.0
    obs._on_masks(masks(1, hook_2=300))
    assert obs.seen_lately("Hook", window_s=sc._window(60.0)) == ["hook_2"]


def test_parts_are_scored_against_the_true_handle_split_by_the_simulations_hooked():
    from hanging.ids import part_id
    from hanging.schema import GroundTruthFrame, Pose

    instance = np.zeros((20, 40), np.int32)
    instance[:, :20], instance[:, 20:] = 1, 2  # sim mug_1 left, sim mug_2 right
    part = np.zeros((20, 40), np.uint8)
    part[:5, :20] = part[:5, 20:] = 1  # each mug's handle: its top rows
    gt = GroundTruthFrame(3, 0.0, "head_cam", instance, ("mug_1", "mug_2"), ("Mug", "Mug"), part,
                          (Pose((0, 0, 0)), Pose((0, 0, 0))), hooked=("mug_1",))
    left, right = instance == 1, instance == 2
    on_left = left & (np.arange(20)[:, None] < 5)  # the predicted part: exactly the handle
    ms = MaskSet(3, 0.0, (ObjectMask("mug_4", "Mug", left), ObjectMask("mug_7", "Mug", right),
                          ObjectMask(part_id("mug_4", "MugSuppByHook"), "MugSuppByHook", on_left)), ())
    obs = Observer(rt=None)
    obs.gt[3] = gt
    obs._on_masks(ms)
    assert obs.part_scores()["frames_scored"] == 0  # not before the part model is live
    obs.part_concept = "MugSuppByHook"
    obs._on_masks(ms)
    s = obs.part_scores()
    assert s["on_hook"]["precision"] == 1.0 and s["on_hook"]["detection_rate"] == 1.0
    assert s["off_hook"]["detection_rate"] == 0.0 and s["off_hook"]["precision"] is None
    assert s["frames_scored"] == 1
    views = {v["mug"]: v for v in obs.part_views}  # one record per mug view, for diagnosis
    assert views["mug_1"]["where"] == "on_hook" and views["mug_1"]["on_handle_px"] == 100
    assert views["mug_2"]["part_px"] == 0 and views["mug_2"]["handle_px"] == 100
    assert views["mug_1"]["tilt_deg"] == 0.0
    assert views["mug_1"]["false_on"] == {}  # every predicted pixel on the handle


def test_a_part_view_says_what_its_false_pixels_lie_on():
    from hanging.ids import part_id
    from hanging.schema import GroundTruthFrame, Pose

    instance = np.zeros((20, 40), np.int32)
    instance[:, :20], instance[:, 20:30] = 1, 2  # sim mug_1, sim hook_1 beside it, then background
    part = np.zeros((20, 40), np.uint8)
    part[:5, :20] = 1
    gt = GroundTruthFrame(3, 0.0, "head_cam", instance, ("mug_1", "hook_1"), ("Mug", "Hook"), part,
                          (Pose((0, 0, 0)), Pose((0, 0, 0))), hooked=("mug_1",))
    pred = np.zeros((20, 40), bool)
    pred[0, :] = True  # 20 px of handle, 10 of hook, 10 of background
    pred[10, :4] = True  # 4 px of the mug's body
    ms = MaskSet(3, 0.0, (ObjectMask("mug_4", "Mug", instance == 1),
                          ObjectMask(part_id("mug_4", "MugSuppByHook"), "MugSuppByHook", pred)), ())
    obs = Observer(rt=None, part_concept="MugSuppByHook")
    obs.gt[3] = gt
    obs._on_masks(ms)
    (view,) = obs.part_views
    assert view["on_handle_px"] == 20
    assert view["false_on"] == {"own body": 4, "hook_1": 10, "background": 10}
    assert view["edge_share"] == round(58 / 76, 3)  # all its outline but its right column is the frame's edge
    assert "camera" not in view  # no frame seen, so nothing to say where the camera stood
    from services.demo.observer import score_parts
    (view,) = score_parts(obs.part_acc, ms, gt, "MugSuppByHook", Pose((1, 2, 3), (0, 1, 0, 0)))
    assert view["camera"] == [1, 2, 3, 0, 1, 0, 0]  # to look from there again


def test_a_mug_on_its_side_is_recorded_tilted_by_90_degrees():
    from hanging.schema import Pose
    from services.demo.observer import _tilt_deg
    s = np.sqrt(0.5)
    assert abs(_tilt_deg(Pose((0, 0, 0), (s, s, 0.0, 0.0))) - 90.0) < 1e-6
    assert abs(_tilt_deg(Pose((0, 0, 0), (s, 0.0, 0.0, s)))) < 1e-6  # turned about z only


def test_the_reverse_goal_takes_off_the_mug_the_agent_has_just_hung():
    from services.demo.scenario import Scenario, ScenarioConfig, TrialResult

    obs = Observer(rt=None)
    sc = Scenario(None, obs, ScenarioConfig(), say=lambda *_: None)
    for k in range(10):  # mug_47 (stale, from long ago) is seen larger than mug_58
        obs._on_masks(MaskSet(k, 0.0, tuple(
            ObjectMask(o, c, np.ones((20, 40), bool) if o == "mug_47" else np.eye(20, 40, dtype=bool))
            for o, c in (("mug_47", "Mug"), ("mug_58", "Mug"), ("hook_1", "Hook"), ("hook_5", "Hook"))), ()))
    obs._on_beliefs(beliefs(1, support=[("mug_47", "hook_5"), ("mug_58", "hook_1")]), None)
    assert sc._hanging_to_take_off()[0] == ("mug_47", "hook_5")  # the most clearly seen
    sc.trials.append(TrialResult("hang", "part", "mug_44", "hook_1", "succeeded", "", 1.0, {}, "mug_58"))
    assert sc._hanging_to_take_off() == [("mug_58", "hook_1"), ("mug_47", "hook_5")]


def test_a_perceived_object_keeps_the_simulation_object_it_was_last_seen_as():
    from hanging.schema import GroundTruthFrame, Pose

    instance = np.zeros((20, 40), np.int32)
    instance[:, :20], instance[:, 20:] = 1, 2
    gt = GroundTruthFrame(5, 0.0, "head_cam", instance, ("gripper", "mug_2"), ("Gripper", "Mug"),
                          np.zeros((20, 40), np.uint8), (Pose((0, 0, 0)), Pose((0, 0, 0))))
    held = np.zeros((20, 40), bool)
    held[:, 12:24] = True  # mostly over the gripper, partly the mug behind it
    obs = Observer(rt=None)
    obs.gt[5] = gt
    obs._on_masks(MaskSet(5, 0.0, (ObjectMask("mug_9", "Mug", held),)))
    assert obs.sim_of["mug_9"] == "mug_2"  # its own class wins
    obs._on_masks(MaskSet(6, 0.0, ()))  # out of view since: still known
    assert obs.sim_of["mug_9"] == "mug_2"


def test_after_a_scene_reset_a_perceived_id_is_scored_as_what_it_is_seen_as_since():
    """Live (full164): a mug set down in one trial kept its id across the reset, and another
    mug stood there next; the old votes scored the mug the agent then hung as the other."""
    from hanging.schema import GroundTruthFrame, Pose

    def gt(fid, sim_mug):
        instance = np.zeros((20, 40), np.int32)
        instance[:, 20:] = 1
        return GroundTruthFrame(fid, 0.0, "head_cam", instance, (sim_mug,), ("Mug",),
                                np.zeros((20, 40), np.uint8), (Pose((0, 0, 0)),))
    seen = np.zeros((20, 40), bool)
    seen[:, 22:30] = True
    obs = Observer(rt=None)
    for k in range(8):  # before the reset: the mug set down there
        obs.gt[k] = gt(k, "mug_4")
        obs._on_masks(MaskSet(k, 0.0, (ObjectMask("mug_9", "Mug", seen),)))
    obs.scene_reset()
    assert "mug_9" not in obs.sim_of
    for k in range(8, 11):  # since: the mug the reset stood there
        obs.gt[k] = gt(k, "mug_3")
        obs._on_masks(MaskSet(k, 0.0, (ObjectMask("mug_9", "Mug", seen),)))
    assert obs.sim_of["mug_9"] == "mug_3"


def test_a_perceived_mug_last_seen_only_on_its_hook_is_still_the_mug_it_mostly_was():
    """Live (full97): a hanging mug's last sighting was a sliver on its hook, with no mug
    pixel under it; scored as the hook, a set-down that worked was counted as failed."""
    from hanging.schema import GroundTruthFrame, Pose

    instance = np.zeros((20, 40), np.int32)
    instance[:, :20], instance[:, 20:] = 1, 2
    gt = GroundTruthFrame(0, 0.0, "head_cam", instance, ("hook_4", "mug_3"), ("Hook", "Mug"),
                          np.zeros((20, 40), np.uint8), (Pose((0, 0, 0)), Pose((0, 0, 0))))
    on_mug, on_hook = np.zeros((20, 40), bool), np.zeros((20, 40), bool)
    on_mug[:, 22:30], on_hook[:, 2:6] = True, True
    obs = Observer(rt=None)
    for k in range(5):
        obs.gt[k] = gt
        obs._on_masks(MaskSet(k, 0.0, (ObjectMask("mug_23", "Mug", on_mug if k < 4 else on_hook),)))
    assert obs.sim_of["mug_23"] == "mug_3"
    obs2 = Observer(rt=None)  # only ever seen on the hook: the hook, as before
    obs2.gt[0] = gt
    obs2._on_masks(MaskSet(0, 0.0, (ObjectMask("mug_23", "Mug", on_hook),)))
    assert obs2.sim_of["mug_23"] == "hook_4"


def test_stage_timings_travel_with_each_answer_and_are_summarised_per_span():
    import time

    from hanging.schema import BeliefState, TripleBatch

    obs = Observer(rt=None)
    for k in range(100):  # network 10..109 ms; contact only on every other frame
        stages = (("network", 10.0 + k),) + ((("contact", 5.0),) if k % 2 else ())
        obs._on_triples(TripleBatch(k, 0.0, k, stage_ms=stages))
    obs._on_beliefs(BeliefState(1, 0.0, stage_ms=(("step", 3.0),)), None)
    summary = obs.stage_summary()
    assert summary["perception.network"] == {"p50_ms": 59.5, "p99_ms": 108.01, "n": 100}
    assert summary["perception.contact"]["n"] == 50  # skipped stages are not zeros
    assert summary["reasoning.step"]["p50_ms"] == 3.0
    assert obs.stage_summary(time.monotonic() + 1.0) == {}  # nothing after now


def test_a_trial_on_a_mug_that_already_was_where_the_goal_wants_it_is_no_success():
    from services.demo.scenario import TrialResult

    hung = {"hooked": True, "touching": True, "on_floor": False}
    assert TrialResult("hang", "part", "mug_1", "hook_1", "failed", "", 1.0, hung).success
    already = {**hung, "hooked_at_start": True}  # the agent never moved it
    assert not TrialResult("hang", "part", "mug_1", "hook_1", "failed", "", 1.0, already).success
    off = {"touching": True, "on_floor": False, "hooked_before_still": False,
           "hooked_anywhere": False, "hooked_at_start": True}
    assert TrialResult("unhook", "part", "mug_1", "table_1", "failed", "", 1.0, off).success
    never = {**off, "hooked_at_start": False}  # it stood on the table all along
    assert not TrialResult("unhook", "part", "mug_1", "table_1", "succeeded", "", 1.0, never).success
    elsewhere = {**off, "hooked_anywhere": True}  # moved onto another hook
    assert not TrialResult("unhook", "part", "mug_1", "table_1", "succeeded", "", 1.0, elsewhere).success


def test_parts_on_mugs_in_full_view_are_also_scored_apart():
    """``parts.in_full_view``: the same scores for the mugs the frame's edge does not cut off
    (FULL_VIEW_EDGE_MAX); a mug against the frame's edge counts in the whole scores only."""
    from hanging.ids import part_id
    from hanging.schema import GroundTruthFrame, Pose

    instance = np.zeros((40, 60), np.int32)
    instance[:20, :20], instance[10:30, 30:50] = 1, 2  # sim mug_1 in the corner, mug_2 in view
    part = np.zeros((40, 60), np.uint8)
    part[:5, :20] = part[10:15, 30:50] = 1  # each mug's handle: its top rows
    gt = GroundTruthFrame(3, 0.0, "head_cam", instance, ("mug_1", "mug_2"), ("Mug", "Mug"), part,
                          (Pose((0, 0, 0)), Pose((0, 0, 0))), hooked=("mug_1", "mug_2"))
    corner, inside = instance == 1, instance == 2
    wrong = corner & (np.arange(40)[:, None] >= 15)  # the corner mug's part: on its body
    right = inside & (part > 0)
    ms = MaskSet(3, 0.0, (ObjectMask("mug_4", "Mug", corner), ObjectMask("mug_7", "Mug", inside),
                          ObjectMask(part_id("mug_4", "MugSuppByHook"), "MugSuppByHook", wrong),
                          ObjectMask(part_id("mug_7", "MugSuppByHook"), "MugSuppByHook", right)), ())
    obs = Observer(rt=None, part_concept="MugSuppByHook")
    obs.gt[3] = gt
    obs._on_masks(ms)
    s = obs.part_scores()
    assert s["on_hook"]["precision"] == 100 / 200 and s["on_hook"]["detection_rate"] == 0.5
    assert s["in_full_view"]["on_hook"]["precision"] == 1.0
    assert s["in_full_view"]["on_hook"]["detection_rate"] == 1.0
    assert s["in_full_view"]["off_hook"]["precision"] is None
    views = {v["mug"]: v for v in obs.part_views}
    assert views["mug_1"]["edge_share"] > 0.2 and views["mug_2"]["edge_share"] == 0.0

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

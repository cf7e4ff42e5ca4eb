"""Perception on real SAPIEN frames: contact on rendered depth, and a tiny real training run."""

import json

import numpy as np
import pytest

from hanging.schema import Action, Query, QuerySet

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def sim():
    from services.sim.core import SimWorld, rendering_available

    ok, why = rendering_available()
    if not ok:
        pytest.skip(f"no Vulkan rendering device: {why}")
    return SimWorld


def test_contact_on_rendered_depth_matches_the_sims_contacts(sim):
    """Mugs on the table and on the floor, seen through the sim's own masks (ground truth is
    fine here: this tests the contact geometry, not the network)."""
    from services.perception.contact import contact
    from services.sim import poses
    from services.sim.scene import random_scene

    w = sim(random_scene(5), render=True)
    w.step(100)
    truth = w.true_contacts()
    checked = 0
    for mug in ("mug_3", "mug_4", "mug_5"):  # two on the table, one on the floor
        target = np.asarray(w.object_pose(mug).position)
        w.apply(Action("v", "move_camera", pose=poses.look_at(target + [-0.7, -0.2, 0.6], target)))
        frame, gt = w.render("head_cam")
        ids = gt.object_ids
        m = gt.instance == ids.index(mug) + 1
        for other in ("table_1", "floor"):
            o = gt.instance == ids.index(other) + 1
            if m.sum() < 50 or o.sum() < 50:
                continue
            said = contact(m, o, frame.depth, frame.intrinsics).in_contact
            assert said == (frozenset((mug, other)) in truth), (mug, other)
            checked += 1
    assert checked >= 4


def test_tiny_training_run_saves_a_loadable_model_that_perception_uses(sim, tmp_path):
    from services.perception.config import PerceptionConfig
    from services.perception.core import Perception
    from services.perception.model_store import load_latest
    from services.perception.train import TrainConfig, run_training
    from services.sim.scene import random_scene

    cfg = TrainConfig(model_root=str(tmp_path / "models"), cache_dir=str(tmp_path / "data"),
                      train_scenes=1, lift_scenes=1, val_scenes=1, views_per_scene=2,
                      resolution=(160, 120),
                      crop=64, batch=2, steps=3, base_channels=4)
    manifest = run_training(cfg)
    assert manifest.version == 1 and manifest.arch == "unet3-half"
    assert manifest.metrics["train_frames"] == 4  # 2 views of a static and 2 of a lift scene
    saved = json.loads((tmp_path / "models" / "seg-v0001" / "manifest.json").read_text())
    assert saved["classes"][:2] == ["background", "Floor"] and saved["input_size"] == [160, 120]
    assert len(saved["train_data_hash"]) == 64 and "Wall" in saved["metrics"]["val_iou"]
    assert np.isfinite(saved["metrics"]["final_loss"])
    model, _, skipped = load_latest(tmp_path / "models")
    assert skipped == []
    # the loaded model drives the real core on a real frame (whatever it predicts after 3 steps)
    w = sim(random_scene(7, resolution=(160, 120)), render=True)
    frame, _ = w.render("head_cam")
    p = Perception(model, PerceptionConfig(track_min_hits=1))  # one frame per view
    p.set_queries(QuerySet(1, (Query("objects", ""),)))
    batch, masks = p.process(frame)
    assert batch.frame_id == frame.frame_id and batch.iteration == 1
    assert {t.subject for t in batch.triples} == {m.object_id for m in masks.objects}


def test_lift_scenes_hold_a_mug_in_the_air(sim):
    from services.perception.dataset import _lift_a_mug
    from services.sim.scene import random_scene

    scene = random_scene(500_000, resolution=(160, 120))
    w = sim(scene, render=False)
    w.step(60)
    before = {o.id: np.asarray(w.object_pose(o.id).position) for o in scene.objects if o.cls == "Mug"}
    at = _lift_a_mug(w, scene, np.random.default_rng(0), "t")
    assert at is not None and w.held_object in before
    assert at[2] > before[w.held_object][2] + 0.1  # lifted at least 15 cm, less a little sag


def test_agent_looks_turn_the_head_to_a_mug_hook_or_table_from_nearby(sim):
    """The training views the agent's goals take (dataset.agent_look): the sim's look_at at a
    mug, hook or table from 0.4-0.9 m (or a little nearer where that is out of reach)."""
    from services.perception.dataset import AGENT_LOOK_M, agent_look
    from services.sim import poses
    from services.sim.scene import random_scene

    scene = random_scene(1000, resolution=(160, 120), robot_base=(0.0, 0.0, 0.0))
    w = sim(scene, render=False)
    w.step(30)
    focus = [o.id for o in scene.objects if o.cls in ("Mug", "Hook", "Table")]
    rng = np.random.default_rng(3)
    looked = 0
    for _ in range(10):
        before = np.asarray(w.camera_pose("head_cam").position)
        if not agent_look(rng, w, scene):
            continue
        looked += 1
        m = poses.to_matrix(w.camera_pose("head_cam"))
        eye, axis = m[:3, 3], m[:3, 2]
        assert not np.allclose(eye, before)
        # some focus object lies on the optical axis, at the look's distance (its pose is not
        # its centroid: a few centimetres of slack)
        def on_axis(oid):
            d = np.asarray(w.object_pose(oid).position) - eye
            along = float(d @ axis)
            return (0.7 * AGENT_LOOK_M[0] - 0.15 <= along <= AGENT_LOOK_M[1] + 0.15
                    and np.linalg.norm(d - along * axis) < 0.15)
        assert any(on_axis(o) for o in focus)
    assert looked >= 5

"""The part-learning service over real Zenoh: a model it trained is announced again and again,
so a service killed between saving a model and announcing it, or a router restart that ate
the one announcement, still ends with perception told (CI run of session 24: the demo under
kills waited 5 minutes for a model that was on disk)."""

from __future__ import annotations

import pytest
import torch

from hanging import keys
from hanging.bus import Runtime
from hanging.schema import ModelAnnouncement
from hanging.testing import wait_until
from services.part_learning.config import PartLearningConfig
from services.part_learning.node import PartLearningNode
from services.part_learning.trainer import FinetuneConfig, finetune
from services.perception.model_store import save_model
from services.perception.segmentation import SegModel, UNet

from .test_trainer import CLASSES, make_store

pytestmark = pytest.mark.bus


def test_a_restarted_service_announces_the_model_it_had_saved(peer_factory, tmp_path):
    store = make_store(tmp_path, 6)
    store.save_concept("MugSuppByHook", "Mug", "Hook", "(a definition)", "grown.owl")
    torch.manual_seed(0)
    base = SegModel(UNet(len(CLASSES), base=4), CLASSES, (160, 120))
    save_model(tmp_path / "models", base, train_data_hash="base", metrics={})
    learned, metrics = finetune(store, "MugSuppByHook", "Mug", base,
                                FinetuneConfig(min_exemplars=5, steps=5, base_channels=8))
    save_model(tmp_path / "models", learned, train_data_hash="parts", metrics=metrics, parent_version=1)
    store.close()

    cfg = PartLearningConfig(store_dir=str(tmp_path / "exemplars"), model_root=str(tmp_path / "models"),
                             announce_s=0.2)
    node_rt = Runtime(peer_factory(), "sim_0", "part_learning")
    node = PartLearningNode(node_rt, cfg)  # as after a restart: nothing new to train
    heard: list[ModelAnnouncement] = []
    listener = Runtime(peer_factory(), "sim_0", "perception")  # joins after the node started
    listener.subscribe(keys.models("sim_0"), ModelAnnouncement, lambda m, _e: heard.append(m))
    try:
        assert wait_until(lambda: len(heard) >= 2, timeout=10.0), heard
        assert {m.version for m in heard} == {2}
        assert "MugSuppByHook" in heard[0].classes and heard[0].path.endswith("seg-v0002")
        assert dict(heard[0].metrics)["part_iou"] == pytest.approx(metrics["val_part"]["iou"])
    finally:
        node_rt.close()
        node.close()
        listener.close()


def test_nothing_is_announced_before_a_concept_is_learned(peer_factory, tmp_path):
    save_model(tmp_path / "models", SegModel(UNet(len(CLASSES), base=4), CLASSES, (160, 120)),
               train_data_hash="base", metrics={})
    cfg = PartLearningConfig(store_dir=str(tmp_path / "exemplars"), model_root=str(tmp_path / "models"),
                             announce_s=0.2)
    node_rt = Runtime(peer_factory(), "sim_0", "part_learning")
    node = PartLearningNode(node_rt, cfg)
    heard: list[ModelAnnouncement] = []
    listener = Runtime(peer_factory(), "sim_0", "perception")
    listener.subscribe(keys.models("sim_0"), ModelAnnouncement, lambda m, _e: heard.append(m))
    try:
        assert not wait_until(lambda: heard, timeout=1.5)  # the base model is no news
    finally:
        node_rt.close()
        node.close()
        listener.close()

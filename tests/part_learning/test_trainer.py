"""Part-head training on the agent's own labels: it learns a part's shape (here a synthetic
handle that sticks out of a body, at any orientation and scale) and finds it on new views."""

import multiprocessing
import os

import numpy as np
import pytest
import torch

from services.part_learning.store import Exemplar, ExemplarStore, StoredExemplar
from services.part_learning.trainer import (FinetuneConfig, PartExample, TooFewExemplars,
                                            finetune, label_share_limit, scores_at,
                                            split_exemplars, training_crop)
from services.perception.part_head import CROP, PartHead
from services.perception.segmentation import SegModel, UNet

CLASSES = ("background", "Floor", "Mug", "Hook")


def synthetic_mug(rng, h=120, w=160):
    """A body (a disc of depth bulging towards the camera) and a handle ring beside it, a bit
    nearer; returns depth, object mask, handle mask. Angle and size vary."""
    yy, xx = np.mgrid[:h, :w]
    cy, cx = rng.uniform(45, 75), rng.uniform(60, 100)
    r = rng.uniform(14, 24)
    angle = rng.uniform(0, 2 * np.pi)
    body = (yy - cy) ** 2 + (xx - cx) ** 2 <= r ** 2
    hy, hx = cy + 1.25 * r * np.sin(angle), cx + 1.25 * r * np.cos(angle)
    dist = np.sqrt((yy - hy) ** 2 + (xx - hx) ** 2)
    handle = (dist <= 0.5 * r) & (dist >= 0.3 * r) & ~body
    depth = np.full((h, w), 1.5, np.float32)
    depth[body] = 0.8 - 0.03 * np.sqrt(np.clip(1 - ((yy - cy) ** 2 + (xx - cx) ** 2) / r ** 2, 0, 1))[body]
    depth[handle] = 0.79
    return depth, body | handle, handle


def make_store(tmp_path, n, seed=0):
    rng = np.random.default_rng(seed)
    store = ExemplarStore(tmp_path / "exemplars")
    for i in range(n):
        depth, obj, handle = synthetic_mug(rng)
        rgb = rng.integers(0, 255, (*depth.shape, 3), dtype=np.uint8)  # not used by the head
        store.add(Exemplar("MugSuppByHook", f"mug_{i}", "hook_1", f"sit-{i}", i, float(i), rgb,
                           depth, obj & ~handle, handle, handle))
    return store


def test_head_learns_the_handle_and_finds_it_on_new_views(tmp_path):
    store = make_store(tmp_path, 10)
    torch.manual_seed(0)
    base = SegModel(UNet(len(CLASSES), base=4), CLASSES, (160, 120), version=3)
    model, metrics = finetune(store, "MugSuppByHook", "Mug", base,
                              FinetuneConfig(min_exemplars=5, steps=150, base_channels=8))
    assert model.classes == CLASSES + ("MugSuppByHook",) and model.net is base.net
    assert metrics["parent_version"] == 3 and metrics["val_on"] == "held-out situations"
    rng = np.random.default_rng(99)  # views never trained on
    views = [PartExample(*synthetic_mug(rng)) for _ in range(8)]
    head = model.parts[0]
    learnt = scores_at(head, views)
    untrained = scores_at(PartHead("MugSuppByHook", "Mug", type(head.net)(8), head.threshold), views)
    assert learnt["iou"] > 0.5, learnt
    assert learnt["iou"] > untrained["iou"] + 0.3


def test_some_training_crops_are_seen_as_from_farther():
    """A mug farther away is fewer pixels, blocky in its crop; the agent watches hanging mugs
    from near, so some crops are sampled on a coarser grid. The part stays on the object."""
    ex = PartExample(*synthetic_mug(np.random.default_rng(3)))

    def crops(cfg):
        rng = np.random.default_rng(0)
        return [training_crop(ex, rng, cfg) for _ in range(30)]

    def changing_rows(mask):  # rows of the crop's mask unlike the row above
        return int((mask[1:] != mask[:-1]).any(axis=1).sum())

    fine = crops(FinetuneConfig(coarsen_share=0.0))
    coarse = crops(FinetuneConfig(coarsen_share=1.0, coarsen_max=3.0))
    for x, part, labelled in fine + coarse:
        assert x.shape == (2, CROP, CROP) and part.shape == labelled.shape == (CROP, CROP)
        assert not (part & ~labelled).any() and not (labelled & (x[1] == 0)).any()
    # (a thin handle may be lost to a pixel's erosion on the coarse grid, as from far away)
    assert sum(p.any() for _x, p, _l in coarse) >= 0.8 * len(coarse)
    rows = [np.mean([changing_rows(x[1]) for x, _p, _l in cs]) for cs in (fine, coarse)]
    assert rows[1] < 0.8 * rows[0], rows


def items(*situations):
    return [StoredExemplar(k, "MugSuppByHook", "mug_1", sit, k, None, "")
            for k, sit in enumerate(situations)]


def test_validation_holds_out_whole_situations_when_there_are_enough():
    train, val, how = split_exemplars(items(*"aabbccddee" * 2), 0.2, seed=0)
    assert how == "held-out situations" and len({i.situation_id for i in val}) == 1
    assert not {i.situation_id for i in val} & {i.situation_id for i in train}


def test_one_watched_situation_is_validated_on_its_latest_views_not_on_training_frames():
    train, val, how = split_exemplars(items(*"a" * 20 + "b" * 10), 0.2, seed=0)
    assert how.startswith("later views")
    assert [i.id for i in val] == [16, 17, 18, 19, 28, 29]  # each situation's last fifth
    assert not {i.id for i in val} & {i.id for i in train} and len(train) + len(val) == 30
    train, val, how = split_exemplars(items(*"aaa"), 0.2, seed=0)
    assert val is train and how.startswith("training frames")  # said, not hidden


def test_too_few_exemplars_is_a_clear_refusal(tmp_path):
    store = make_store(tmp_path, 2)
    base = SegModel(UNet(len(CLASSES), base=4), CLASSES, (160, 120))
    with pytest.raises(TooFewExemplars, match="2 exemplars, need at least 5"):
        finetune(store, "MugSuppByHook", "Mug", base, FinetuneConfig(min_exemplars=5))


def test_training_in_its_own_process_saves_a_model_and_reports_steps(tmp_path):
    """The service's path: a spawned process trains from the store (opened without recovery,
    beside the service's own handle) and writes the next model version."""
    from services.part_learning.training_process import TrainJob, train_in_process
    from services.perception.model_store import load_model, save_model
    store = make_store(tmp_path, 6)
    save_model(tmp_path / "models", SegModel(UNet(len(CLASSES), base=4), CLASSES, (160, 120)),
               train_data_hash="base", metrics={})
    steps = []
    job = TrainJob(str(tmp_path / "exemplars"), str(tmp_path / "models"), "MugSuppByHook", "Mug",
                   min_exemplars=5, steps=12, threads=1)
    result = train_in_process(job, lambda step, loss: steps.append(step))
    assert result.ok, result.error
    assert steps == list(range(1, 13)) and result.version == 2
    model, manifest = load_model(result.path)
    assert "MugSuppByHook" in model.classes and manifest.metrics["exemplars"] == 6
    # what a restarted service's situation rule compares with (core.due_for_training)
    assert manifest.metrics["situations"] == store.situations("MugSuppByHook") >= 1
    assert store.count("MugSuppByHook") == 6  # the service's handle still works

    too_few = train_in_process(TrainJob(job.store_dir, job.model_root, "MugSuppByHook", "Mug",
                                        min_exemplars=50, steps=12, threads=1))
    assert not too_few.ok and too_few.too_few and "6 exemplars, need at least 50" in too_few.error

    # a time budget the steps would overrun: the schedule ends on the clock, and says so;
    # the training yields the CPU to the services (a higher niceness than this process's)
    steps.clear()
    budgeted = train_in_process(TrainJob(job.store_dir, job.model_root, "MugSuppByHook", "Mug",
                                         min_exemplars=5, steps=100_000, threads=1, budget_s=1.0,
                                         nice=5), lambda step, loss: steps.append(step))
    assert budgeted.ok, budgeted.error
    assert budgeted.metrics["niceness"] == min(19, os.nice(0) + 5)
    assert result.metrics["niceness"] == os.nice(0)
    assert steps[-1] == 100_000 and 0 < budgeted.metrics["steps_run"] < 100_000
    assert budgeted.metrics["loss_curve"][-1][0] == budgeted.metrics["steps_run"]

    # a training process stopped by a signal (as when the services stop) says it was killed
    def stop_it(step, loss):
        for child in multiprocessing.active_children():
            if child.name.startswith("train:"):
                child.terminate()
    stopped = train_in_process(TrainJob(job.store_dir, job.model_root, "MugSuppByHook", "Mug",
                                        min_exemplars=5, steps=100_000, threads=1), stop_it)
    assert not stopped.ok and stopped.killed and not stopped.too_few
    assert "without a result" in stopped.error
    assert not result.killed and not too_few.killed


def test_the_part_may_be_as_large_as_its_labels_were():
    obj = np.zeros((30, 30), bool)
    obj[5:15, 5:25] = True  # 200 pixels, clear of the picture's edges
    labels = []
    for px in list(range(5, 15)) + [40]:  # shares 2.5-7 %, one outlier of 20 %
        part = np.zeros_like(obj)
        part.ravel()[np.flatnonzero(obj)[:px]] = True
        labels.append(PartExample(np.ones((30, 30), np.float32), obj, part))
    limit = label_share_limit(labels, 1.0)
    assert 0.06 < limit < 0.2  # the 95th percentile of the usual ones: the outlier does not set it
    # views of mugs cut off by the frame's edge, their labels a third of what is seen: left out
    cut_off = np.zeros_like(obj)
    cut_off[0:6, 5:25] = True  # runs off the top edge
    big = np.zeros_like(obj)
    big[0:2, 5:25] = True
    assert label_share_limit(labels + [PartExample(np.ones((30, 30), np.float32), cut_off, big)] * 5,
                             1.0) == limit
    # ... unless every one runs off: then they set the limit, not "no limit"
    assert label_share_limit([PartExample(np.ones((30, 30), np.float32), cut_off, big)], 1.0) < 0.5
    assert label_share_limit(labels, 0.0) == 1.0 and label_share_limit([], 1.0) == 1.0


def test_a_few_views_with_labels_far_larger_than_the_rest_do_not_set_the_limit():
    obj = np.zeros((30, 30), bool)
    obj[5:15, 5:25] = True  # 200 pixels
    depth = np.ones((30, 30), np.float32)

    def label(px):
        part = np.zeros_like(obj)
        part.ravel()[np.flatnonzero(obj)[:px]] = True
        return PartExample(depth, obj, part)
    usual = [label(px) for px in range(5, 15)] * 3  # shares 2.5-7 %
    wrong = [label(60)] * 3  # one episode's labels over 30 % of the mug (as in a demo's store)
    assert np.percentile([0.3] * 3 + [0.05] * 30, 95) > 0.25  # what a plain percentile gives
    assert 0.06 < label_share_limit(usual + wrong, 1.0) < 0.08

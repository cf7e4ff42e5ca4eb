"""Teach the segmentation network a new functional-part class from stored exemplars.

Labels come from the agent's own observations, never from simulation ground truth:

* the exemplar's part mask (grown from perception's contact mask, see labels.py) -> the new
  class, the rest of that object's mask -> its whole-object class (e.g. Mug);
* every other pixel -> what the current model already predicts there (self-distillation, so
  old classes are not forgotten);
* pixels the current model calls the whole-object class *outside* the exemplar's object are
  ignored: other mugs in the frame have handles too, but nobody has shown us where;
* frames the whole-object network was trained on are replayed (their whole-class pixels
  ignored), so fine-tuning on a few exemplars does not wash out the old classes.

The network is extended by one output (``extend_classes``: old weights kept, the new output
starts silent) and fine-tuned. Exemplars are split by situation into train and validation, so
frames of one hanging episode never sit on both sides.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.perception.dataset import Dataset
from services.perception.segmentation import SegModel, extend_classes
from services.perception.train import IGNORE, TrainConfig, fit

from .store import ExemplarStore


class TooFewExemplars(ValueError):
    pass


@dataclass(frozen=True, slots=True)
class FinetuneConfig:
    min_exemplars: int = 12
    steps: int = 250
    batch: int = 8
    crop: int = 128
    lr: float = 2e-3
    val_share: float = 0.2
    replay_dir: str = "var/datasets"  # the whole-object training frames, replayed to keep old classes
    replay_frames: int = 12
    start_gap: float = 3.0  # logits between the new part's and its whole's bias at the start
    threads: int = 2
    seed: int = 0


def build_dataset(store: ExemplarStore, concept: str, whole_class: str, base: SegModel,
                  situations: set[str] | None = None) -> Dataset:
    items = [i for i in store.list(concept) if situations is None or i.situation_id in situations]
    classes = base.classes if concept in base.classes else base.classes + (concept,)
    part_idx, whole_idx = classes.index(concept), classes.index(whole_class)
    rgbs, depths, labels = [], [], []
    for item in items:
        d = store.load(item)
        pseudo = base.predict(d["rgb"], d["depth"])
        lab = pseudo.astype(np.uint8)
        if concept in base.classes:  # a retrain: the old model's part guesses are not labels
            lab[pseudo == part_idx] = whole_idx
        lab[(lab == whole_idx) & ~d["object_mask"]] = IGNORE
        lab[d["object_mask"]] = whole_idx
        lab[d["part_mask"]] = part_idx
        rgbs.append(d["rgb"])
        depths.append(d["depth"])
        labels.append(lab)
    if not items:
        return Dataset(np.zeros((0, 1, 1, 3), np.uint8), np.zeros((0, 1, 1), np.float32),
                       np.zeros((0, 1, 1), np.uint8), classes, ())
    return Dataset(np.stack(rgbs), np.stack(depths), np.stack(labels), classes,
                   tuple(i.id for i in items))


def start_near_whole(model: SegModel, concept: str, whole_class: str, gap: float) -> None:
    """Lift the new output's bias to ``gap`` logits below its whole's (weights stay zero).

    ``extend_classes`` starts the new output silent, far below every old class: measured on
    the same exemplars and 150 steps, part IoU on the training frames was 0.32 from silent and
    0.43 from a gap of 3 logits (copying the whole's weights too was far worse, 0.006).
    """
    import torch
    head = model.net.head
    with torch.no_grad():
        head.bias[model.classes.index(concept)] = head.bias[model.classes.index(whole_class)] - gap


def replay_frames(replay_dir: str, classes: tuple[str, ...], whole_class: str, n: int,
                  seed: int) -> Dataset | None:
    """Frames the whole-object network was trained on, replayed so old classes are kept.

    Their labels know nothing of the new part, so the whole class (whose pixels include the
    part there) is ignored in them; exemplars teach it.
    """
    from services.perception.dataset import load_dataset

    files = sorted(Path(replay_dir).glob("train-*.npz"), key=lambda p: p.stat().st_mtime)
    if not files or n <= 0:
        return None
    ds = load_dataset(files[-1])
    if tuple(ds.classes) != tuple(classes[: len(ds.classes)]):
        return None  # another class list: not comparable
    pick = np.random.default_rng(seed).permutation(len(ds))[:n]
    labels = ds.labels[pick].copy()
    labels[labels == classes.index(whole_class)] = IGNORE
    return Dataset(ds.rgb[pick], ds.depth[pick], labels, classes, tuple(int(i) for i in pick))


def _concat(a: Dataset, b: Dataset | None) -> Dataset:
    if b is None or len(b) == 0 or b.rgb.shape[1:] != a.rgb.shape[1:]:
        return a
    return Dataset(np.concatenate([a.rgb, b.rgb]), np.concatenate([a.depth, b.depth]),
                   np.concatenate([a.labels, b.labels]), a.classes, a.scene_seeds + b.scene_seeds)


def split_situations(store: ExemplarStore, concept: str, val_share: float,
                     seed: int) -> tuple[set[str], set[str]]:
    sits = sorted({i.situation_id for i in store.list(concept)})
    rng = np.random.default_rng(seed)
    rng.shuffle(sits)
    n_val = int(round(len(sits) * val_share)) if len(sits) >= 3 else 0
    return set(sits[n_val:]), set(sits[:n_val])


def part_scores(model: SegModel, ds: Dataset, part_idx: int) -> dict[str, float]:
    """Part IoU / precision / recall against the exemplar labels of ``ds``."""
    inter = pred_n = true_n = 0
    for i in range(len(ds)):
        pred = model.predict(ds.rgb[i], ds.depth[i]) == part_idx
        truth = ds.labels[i] == part_idx
        inter += int(np.count_nonzero(pred & truth))
        pred_n += int(pred.sum())
        true_n += int(truth.sum())
    union = pred_n + true_n - inter
    return {"iou": inter / union if union else 0.0,
            "precision": inter / pred_n if pred_n else 0.0,
            "recall": inter / true_n if true_n else 0.0}


def finetune(store: ExemplarStore, concept: str, whole_class: str, base: SegModel,
             cfg: FinetuneConfig = FinetuneConfig(), on_step=None) -> tuple[SegModel, dict]:
    """Return the extended, fine-tuned model and its metrics; raise TooFewExemplars."""
    import torch

    n = store.count(concept)
    if n < cfg.min_exemplars:
        raise TooFewExemplars(f"{concept}: {n} exemplars, need at least {cfg.min_exemplars}")
    torch.set_num_threads(cfg.threads)
    t0 = time.time()
    train_sits, val_sits = split_situations(store, concept, cfg.val_share, cfg.seed)
    train = build_dataset(store, concept, whole_class, base, train_sits)
    val = build_dataset(store, concept, whole_class, base, val_sits) if val_sits else train
    if concept in base.classes:
        model = base
    else:
        model = extend_classes(base, (concept,))
        start_near_whole(model, concept, whole_class, cfg.start_gap)
    replay = replay_frames(cfg.replay_dir, model.classes, whole_class, cfg.replay_frames, cfg.seed)
    mixed = _concat(train, replay)
    tc = TrainConfig(steps=cfg.steps, batch=cfg.batch, crop=min(cfg.crop, train.rgb.shape[1]),
                     lr=cfg.lr, seed=cfg.seed, threads=cfg.threads)
    losses = fit(model, mixed, tc, on_step)
    part_idx = model.classes.index(concept)
    metrics = {
        "concept": concept,
        "part_of": {concept: whole_class},
        "exemplars": n,
        "train_frames": len(train),
        "replay_frames": len(mixed) - len(train),
        "val_frames": len(val),
        "val_on": "held-out situations" if val_sits else "training frames (too few situations)",
        "val_part": {k: round(v, 4) for k, v in part_scores(model, val, part_idx).items()},
        "final_loss": round(float(np.mean(losses[-20:])), 4) if losses else None,
        "train_seconds": round(time.time() - t0, 1),
        "parent_version": base.version,
    }
    return model, metrics

"""Teach the segmentation network a new functional-part class from stored exemplars.

Labels come from the agent's own observations, never from simulation ground truth:

* in an exemplar frame, the exemplar's part mask (grown from perception's contact mask, see
  labels.py) is the part and the rest of that object's mask is known *not* to be the part;
  nothing else in the frame is labelled (see ``_object_only`` for why);
* frames the whole-object network was trained on are replayed with their own labels, so a few
  exemplars do not wash out the old classes; the exemplar object is pasted into some of them
  (augment.py), so the part is also seen far from any supporter.

A part is part *of* its whole, and the loss says so. The network gets one more output (the
part). The old classes are learnt on the old outputs alone, as before; a second term, over the
exemplar object's pixels only, decides part against whole. Where nobody has shown us (another
mug in the frame) it is silent. Inference decides the same way (perception/segmentation.py,
``decode_labels``): first the whole-object class from the old outputs, then, on the whole's
pixels, part or not. Only the top of the network learns (``trainable``), the rest is frozen.

Exemplars are split by situation into train and validation, so frames of one hanging episode
never sit on both sides.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from services.perception.dataset import Dataset
from services.perception.segmentation import SegModel, extend_classes, to_input

from .augment import IGNORE, Sample, crop, paste_object, photometric, rotated_crop
from .store import ExemplarStore


class TooFewExemplars(ValueError):
    pass


@dataclass(frozen=True, slots=True)
class FinetuneConfig:
    min_exemplars: int = 12
    steps: int = 300
    batch: int = 8
    crop: int = 96
    lr: float = 5e-4
    val_share: float = 0.2
    replay_dir: str = "var/datasets"  # the whole-object training frames, replayed to keep old classes
    replay_frames: int = 64
    paste_share: float = 0.3  # share of crops that are replay frames with an exemplar pasted in
    replay_share: float = 0.3  # share of crops that are plain replay frames (old classes only)
    rotate_share: float = 0.5  # share of exemplar crops turned by a random angle
    part_weight: float = 1.0  # weight of the part-against-whole term
    # part vs not-part pixel weights ~ (1/frequency) ** balance_part: 1 = equal weight in all
    # (most handles found, a tenth of the found pixels right), 0 = none (no handle found)
    balance_part: float = 1.0
    start_gap: float = 3.0  # logits between the new part's and its whole's bias at the start
    # Only these top modules of the network learn (by name prefix); the encoder and the deeper
    # decoder stay the whole-object network's, so what it knows of old classes is kept.
    trainable: tuple[str, ...] = ("dec1", "refine", "head")
    threads: int = 2
    seed: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class Exemplars:
    samples: list[Sample]
    object_masks: list[np.ndarray]
    ids: tuple[int, ...]


def load_exemplars(store: ExemplarStore, concept: str, whole_idx: int,
                   situations: set[str] | None = None) -> Exemplars:
    """Exemplar frames with their label planes (see augment.py): the object is its whole,
    its part mask the part; every other pixel is IGNORE (old classes learn from replay)."""
    items = [i for i in store.list(concept) if situations is None or i.situation_id in situations]
    samples, masks = [], []
    for item in items:
        d = store.load(item)
        obj = d["object_mask"] | d["part_mask"]
        whole = np.full(obj.shape, IGNORE, np.uint8)
        whole[obj] = whole_idx
        part = np.full(obj.shape, IGNORE, np.uint8)
        part[obj] = 0
        part[d["part_mask"]] = 1
        samples.append(Sample(d["rgb"], d["depth"], whole, part))
        masks.append(obj)
    return Exemplars(samples, masks, tuple(i.id for i in items))


def start_near_whole(model: SegModel, concept: str, whole_class: str, gap: float) -> None:
    """Lift the new output's bias to ``gap`` logits below its whole's (weights stay zero).

    ``extend_classes`` starts the new output silent, far below every old class; measured last
    on the same exemplars and 150 steps, part IoU on the training frames was 0.32 from silent
    and 0.43 from a gap of 3 logits.
    """
    import torch
    head = model.net.head
    with torch.no_grad():
        head.bias[model.classes.index(concept)] = head.bias[model.classes.index(whole_class)] - gap


def replay_frames(replay_dir: str, classes: tuple[str, ...], n: int, seed: int) -> Dataset | None:
    """``n`` frames the whole-object network was trained on (newest cached dataset), or None."""
    from services.perception.dataset import load_dataset

    files = sorted(Path(replay_dir).glob("train-*.npz"), key=lambda p: p.stat().st_mtime)
    if not files or n <= 0:
        return None
    ds = load_dataset(files[-1])
    if tuple(ds.classes) != tuple(classes[: len(ds.classes)]):
        return None  # another class list: not comparable
    pick = np.random.default_rng(seed).permutation(len(ds))[:n]
    return Dataset(ds.rgb[pick], ds.depth[pick], ds.labels[pick], classes, tuple(int(i) for i in pick))


def split_situations(store: ExemplarStore, concept: str, val_share: float,
                     seed: int) -> tuple[set[str], set[str]]:
    sits = sorted({i.situation_id for i in store.list(concept)})
    rng = np.random.default_rng(seed)
    rng.shuffle(sits)
    n_val = int(round(len(sits) * val_share)) if len(sits) >= 3 else 0
    return set(sits[n_val:]), set(sits[:n_val])


def part_scores(model: SegModel, ex: Exemplars, part_idx: int) -> dict[str, float]:
    """Part IoU / precision / recall against the exemplars' own part labels."""
    inter = pred_n = true_n = 0
    for s in ex.samples:
        pred = model.predict(s.rgb, s.depth) == part_idx
        truth = s.part == 1
        inter += int(np.count_nonzero(pred & truth))
        pred_n += int(pred.sum())
        true_n += int(truth.sum())
    union = pred_n + true_n - inter
    return {"iou": inter / union if union else 0.0,
            "precision": inter / pred_n if pred_n else 0.0,
            "recall": inter / true_n if true_n else 0.0}


def _object_only(s: Sample) -> Sample:
    """Keep the whole-class labels of the exemplar object only. Old classes learn from the
    replayed frames: learning them on exemplar crops (the model's own guesses, all of them
    mugs on hooks, some turned or pasted) cost the hooks 0.15-0.4 IoU in 150-300 steps, replay
    alone 0.03. The part, and that the object is its whole, are still learnt there."""
    return Sample(s.rgb, s.depth, np.where(s.part != IGNORE, s.whole, IGNORE).astype(np.uint8), s.part)


class _Batches:
    """Random crops: exemplars (often turned), and replay frames with an exemplar pasted in."""

    def __init__(self, ex: Exemplars, replay: Dataset | None, whole_idx: int, cfg: FinetuneConfig):
        self.ex, self.replay, self.whole_idx, self.cfg = ex, replay, whole_idx, cfg
        self.rng = np.random.default_rng(cfg.seed)

    def _replay_sample(self) -> Sample:
        r, i = self.replay, int(self.rng.integers(len(self.replay)))
        return Sample(r.rgb[i], r.depth[i], r.labels[i], np.full(r.labels[i].shape, IGNORE, np.uint8))

    def one(self) -> Sample:
        rng, cfg, size = self.rng, self.cfg, self.cfg.crop
        k = int(rng.integers(len(self.ex.samples)))
        src = self.ex.samples[k]
        pick = rng.random()
        if self.replay is not None and len(self.replay) and pick < cfg.paste_share + cfg.replay_share:
            target = self._replay_sample()
            h, w = target.depth.shape
            y0, x0 = int(rng.integers(h - size + 1)), int(rng.integers(w - size + 1))
            s = crop(target, y0, x0, size)
            if pick < cfg.paste_share:
                s = _object_only(paste_object(s, src, self.ex.object_masks[k], self.whole_idx, rng,
                                              float(rng.uniform(0, 360)), float(rng.uniform(0.8, 1.25))))
        else:
            turned = rng.random() < cfg.rotate_share
            s = rotated_crop(src, rng, size, float(rng.uniform(0, 360)) if turned else 0.0)
        rgb = photometric(s.rgb, rng)
        if rng.random() < 0.5:
            return Sample(rgb[:, ::-1], s.depth[:, ::-1], s.whole[:, ::-1], s.part[:, ::-1])
        return Sample(rgb, s.depth, s.whole, s.part)

    def next(self):
        import torch
        xs, wholes, parts = [], [], []
        for _ in range(self.cfg.batch):
            s = self.one()
            xs.append(to_input(np.ascontiguousarray(s.rgb), np.ascontiguousarray(s.depth)))
            wholes.append(torch.from_numpy(np.ascontiguousarray(s.whole).astype(np.int64)))
            parts.append(torch.from_numpy(np.ascontiguousarray(s.part).astype(np.int64)))
        return torch.cat(xs), torch.stack(wholes), torch.stack(parts)


def part_loss(logits, whole_labels, part_labels, part_idx: int, whole_idx: int, part_weight: float,
              class_weights=None, balance: float = 0.0):
    """Old classes on the old outputs only, plus part against whole on the object's pixels.

    The old-class term is the whole-object training's own loss (class-weighted cross-entropy
    plus soft Dice, perception/train.py) over every output but the part's: the part never
    competes with a table or a hook, only with its whole (``decode_labels`` decides the same
    way). Without the class weights thin hooks lose their edges to the wall behind them within
    a few hundred steps (measured: Hook IoU 0.78 -> 0.44).
    """
    from torch.nn import functional as F
    from services.perception.train import soft_dice_loss
    keep = [c for c in range(logits.shape[1]) if c != part_idx]
    old_logits = logits[:, keep]
    old = F.cross_entropy(old_logits, whole_labels, weight=class_weights, ignore_index=IGNORE)
    old = old + soft_dice_loss(old_logits, whole_labels)
    known = part_labels != IGNORE
    if not known.any():
        return old
    import torch
    w = None
    if balance:  # weigh the two sides equally: a handle is a small share of a mug
        n_part = (part_labels == 1).sum().clamp(min=1)
        n_not = (part_labels == 0).sum().clamp(min=1)
        w = torch.stack([(n_part + n_not) / (2 * n_not), (n_part + n_not) / (2 * n_part)]).float() ** balance
    pair = logits[:, [whole_idx, part_idx]]
    return old + part_weight * F.cross_entropy(pair, part_labels, weight=w, ignore_index=IGNORE)


def fit_part(model: SegModel, batches: _Batches, part_idx: int, whole_idx: int,
             cfg: FinetuneConfig, on_step=None) -> list[float]:
    import torch
    from services.perception.train import class_weights, optimise
    torch.manual_seed(cfg.seed)
    weights = None
    if batches.replay is not None and len(batches.replay):
        old = batches.replay
        merged_classes = tuple(c for i, c in enumerate(old.classes) if i != part_idx)  # replay labels know no parts
        weights = class_weights(Dataset(old.rgb, old.depth, old.labels, merged_classes, ()))
    net = model.net
    net.train()
    # Batch-norm statistics stay the whole-object network's: these batches are mostly pasted
    # and turned mugs, and re-estimating the statistics on them costs the old classes dearly.
    for m in net.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.eval()
    params = [p for name, p in net.named_parameters()
              if not cfg.trainable or name.split(".")[0] in cfg.trainable]
    for p in net.parameters():
        p.requires_grad_(False)
    for p in params:
        p.requires_grad_(True)

    def step_loss():
        x, whole, part = batches.next()
        return part_loss(net(x), whole, part, part_idx, whole_idx, cfg.part_weight, weights,
                         cfg.balance_part)

    losses = optimise(params, cfg.steps, cfg.lr, step_loss, on_step)
    for p in net.parameters():
        p.requires_grad_(True)
    net.eval()
    model.forget_inference_net()  # the folded copy holds the old weights
    return losses


def calibrate_margin(model: SegModel, samples: list[Sample], part_idx: int, whole_idx: int,
                     candidates=tuple(np.arange(-3.0, 8.01, 0.5))) -> tuple[float, float]:
    """The decision margin (part logit over whole logit) with the best IoU against the
    samples' own part labels, and that IoU. Scored on the exemplar object's pixels only: on
    other mugs nobody has shown where the part is. Measured without it: on held-out situations
    the part marked nearly whole mugs (recall 1.0, precision 0.02)."""
    import torch
    diffs, truths = [], []
    model.net.eval()
    for s in samples:
        with torch.inference_mode():
            lg = model.net(to_input(np.ascontiguousarray(s.rgb), np.ascontiguousarray(s.depth)))[0]
        old = lg.clone()
        old[part_idx] = float("-inf")
        on = ((old.argmax(0) == whole_idx).numpy()) & (s.part != IGNORE)
        diffs.append((lg[part_idx] - lg[whole_idx]).numpy()[on])
        truths.append((s.part == 1)[on])
    if not diffs:
        return 0.0, 0.0
    d, y = np.concatenate(diffs), np.concatenate(truths)
    best = (0.0, -1.0)
    for m in candidates:
        pred = d > m
        union = int((pred | y).sum())
        iou = int((pred & y).sum()) / union if union else 0.0
        if iou > best[1]:
            best = (float(m), iou)
    return best


def calibration_samples(val: Exemplars, replay: Dataset | None, whole_idx: int,
                        cfg: FinetuneConfig, pasted: int = 48) -> list[Sample]:
    """The validation exemplars as seen, and pasted alone into replayed scenes: the part must
    be found away from any supporter too, where its evidence is weaker (a margin fitted on
    hanging mugs only found no part on standing ones)."""
    out = list(val.samples)
    if replay is not None and len(replay) and val.samples:
        b = _Batches(val, replay, whole_idx, replace(cfg, paste_share=1.0, replay_share=0.0,
                                                     seed=cfg.seed + 1))
        out += [b.one() for _ in range(pasted)]
    return out


def finetune(store: ExemplarStore, concept: str, whole_class: str, base: SegModel,
             cfg: FinetuneConfig = FinetuneConfig(), on_step=None) -> tuple[SegModel, dict]:
    """Return the extended, fine-tuned model and its metrics; raise TooFewExemplars."""
    import torch

    n = store.count(concept)
    if n < cfg.min_exemplars:
        raise TooFewExemplars(f"{concept}: {n} exemplars, need at least {cfg.min_exemplars}")
    torch.set_num_threads(cfg.threads)
    t0 = time.time()
    if concept in base.classes:
        model = base
    else:
        model = extend_classes(base, (concept,))
        start_near_whole(model, concept, whole_class, cfg.start_gap)
    part_idx, whole_idx = model.classes.index(concept), model.classes.index(whole_class)
    train_sits, val_sits = split_situations(store, concept, cfg.val_share, cfg.seed)
    train = load_exemplars(store, concept, whole_idx, train_sits)
    val = load_exemplars(store, concept, whole_idx, val_sits) if val_sits else train
    replay = replay_frames(cfg.replay_dir, model.classes, cfg.replay_frames, cfg.seed)
    losses = fit_part(model, _Batches(train, replay, whole_idx, cfg), part_idx, whole_idx, cfg, on_step)
    margin, margin_iou = calibrate_margin(model, calibration_samples(val, replay, whole_idx, cfg),
                                          part_idx, whole_idx)
    model = replace(model, part_of=tuple(sorted({**dict(model.part_of), concept: whole_class}.items())),
                    part_margin=tuple(sorted({**dict(model.part_margin), concept: margin}.items())))
    metrics = {
        "concept": concept,
        "part_of": {concept: whole_class},
        "part_margin": {concept: margin},
        "margin_iou_on_own_labels": round(margin_iou, 4),
        "exemplars": n,
        "train_frames": len(train.samples),
        "replay_frames": 0 if replay is None else len(replay),
        "val_frames": len(val.samples),
        "val_on": "held-out situations" if val_sits else "training frames (too few situations)",
        "val_part": {k: round(v, 4) for k, v in part_scores(model, val, part_idx).items()},
        "final_loss": round(float(np.mean(losses[-20:])), 4) if losses else None,
        "train_seconds": round(time.time() - t0, 1),
        "parent_version": base.version,
    }
    return model, metrics

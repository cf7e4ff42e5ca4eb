"""Teach perception a new functional part from stored exemplars: train its part head.

Labels come from the agent's own observations, never from simulation ground truth. In an
exemplar, the part mask (grown from perception's contact mask, labels.py) is the part, and the
rest of that object's mask is known *not* to be the part; nothing outside the object is
labelled. The head (perception/part_head.py) sees the object alone, cropped and scaled, as
its mask and relative depth, so what it learns is the part's shape on its whole - not the hook
beside it, not the colour of the mugs it happened to watch.

The agent only ever sees the part where it does its job: a handle on a hook, on top of a
hanging mug. Training crops are therefore turned by any angle (a standing mug's handle is at
its side), flipped, zoomed and shifted, and the object mask is eroded or dilated by a pixel
(the mask at run time is the segmentation network's, never quite the same).

Exemplars are split into train and validation by situation, so frames of one hanging episode
never sit on both sides (by time within each, when fewer than three situations were
watched: ``split_exemplars``); the decision threshold is the one with the best IoU on validation,
at most 0.5 (FinetuneConfig.thresholds says why).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import cv2
import numpy as np

from services.perception.tracker import touches_border
from services.perception.part_head import (CROP, PAD, PartHead, PartNet, crop_input,
                                           crop_transform, object_depth, warp_crop)
from services.perception.segmentation import SegModel

from .store import ExemplarStore, StoredExemplar


SHARE_FENCE_IQR = 5.0  # label_share_limit: how far above the usual a label's share is wrong


class TooFewExemplars(ValueError):
    pass


@dataclass(frozen=True, slots=True)
class FinetuneConfig:
    min_exemplars: int = 12
    steps: int = 400
    budget_s: float = 0.0  # seconds the steps may take (0: no limit; perception.train.optimise)
    batch: int = 16
    lr: float = 2e-3
    val_share: float = 0.2
    base_channels: int = 16
    pad_range: tuple[float, float] = (1.15, 1.6)  # crop side / object side, drawn per crop
    shift: float = 0.1  # crop centre moved by up to this share of the object's side
    # Seen from farther (off: no steady gain; README, "Why off-hook handles are missed,
    # looked at"): this share of the crops is sampled on a grid up to ``coarsen_max`` times
    # coarser than the frame's, then scaled up to the crop as a far object's few pixels are.
    # The agent watches hanging mugs from 0.4-0.6 m; a mug 0.7 m away is half as many pixels.
    coarsen_share: float = 0.0
    coarsen_max: float = 2.0
    # Calibrated on validation exemplars, which are hanging mugs like the training ones: there
    # the best IoU came at 0.9, but on held-out mugs elsewhere the head is less sure (0.6-0.85
    # on the handle), and 0.9 found the part on 29 % of off-hook frames against 63 % at 0.5
    # (precision 0.53 -> 0.36; hanging bench with perceived masks 2/12 -> 4/12 hooked). The
    # head is for seeing the part where it was never shown it, so no threshold above 0.5.
    thresholds: tuple[float, ...] = (0.3, 0.4, 0.5)
    # The part may cover at most this many times the 95th percentile of its labels' share of
    # their objects (PartHead.max_share; 0: no limit). Labels are grown from contacts (2-5 %
    # of a mug, the handle 4-6 % of what is seen of it); live heads marked 16-50 % of mugs.
    max_share_factor: float = 1.0
    threads: int = 2
    seed: int = 0
    precision: str = "auto"  # perception/precision.py


@dataclass(frozen=True, slots=True, eq=False)
class PartExample:
    """One exemplar as the head needs it."""

    depth: np.ndarray  # (H, W) float32 metres
    object_mask: np.ndarray  # (H, W) bool: the whole object, part included
    part_mask: np.ndarray  # (H, W) bool
    situation: str = ""  # where it was watched (training draws situations evenly)


def load_examples(store: ExemplarStore, items: list[StoredExemplar]) -> list[PartExample]:
    out = []
    for item in items:
        d = store.load(item)
        obj = d["object_mask"] | d["part_mask"]
        if obj.any():
            out.append(PartExample(d["depth"], obj, d["part_mask"] & obj, item.situation_id))
    return out


def split_exemplars(items: list[StoredExemplar], val_share: float, seed: int
                    ) -> tuple[list[StoredExemplar], list[StoredExemplar], str]:
    """(train, validation, what validation is). Whole situations are held out when there are
    three or more, so frames of one hanging episode never sit on both sides. With fewer (one
    mug watched on one hook is common), each situation's latest exemplars are held out: the
    camera had moved on by then, so they are other views, though of the same mug. Validation
    on the training frames themselves (which cannot fail) only when there are too few."""
    sits = sorted({i.situation_id for i in items})
    if len(sits) >= 3:
        rng = np.random.default_rng(seed)
        rng.shuffle(sits)
        held = set(sits[:int(round(len(sits) * val_share))])
        return ([i for i in items if i.situation_id not in held],
                [i for i in items if i.situation_id in held], "held-out situations")
    train, val = [], []
    for sit in sits:
        mine = sorted((i for i in items if i.situation_id == sit), key=lambda i: i.id)
        n_val = int(round(len(mine) * val_share))
        if n_val < 2 or len(mine) - n_val < 2:
            train.extend(mine)
            continue
        train.extend(mine[:-n_val])
        val.extend(mine[-n_val:])
    if not val:
        return train, train, "training frames (too few exemplars to hold any out)"
    return train, val, "later views of the same situations (fewer than 3 situations)"


def training_crop(ex: PartExample, rng: np.random.Generator, cfg: FinetuneConfig):
    """(input (2, S, S), part target (S, S) bool, labelled (S, S) bool) of one random view."""
    m = crop_transform(ex.object_mask, float(rng.uniform(*cfg.pad_range)),
                       (float(rng.uniform(-cfg.shift, cfg.shift)), float(rng.uniform(-cfg.shift, cfg.shift))),
                       float(rng.uniform(0.0, 360.0)))
    coarse = float(rng.uniform(1.0, cfg.coarsen_max)) \
        if cfg.coarsen_share > 0 and rng.random() < cfg.coarsen_share else 1.0
    size = max(8, int(round(CROP / coarse)))
    depth, (obj, part) = warp_crop(m * (size / CROP), ex.depth, [ex.object_mask, ex.part_mask], size)
    # the segmentation's one-pixel errors are the frame's pixels: made on the coarse grid
    u, kernel = rng.random(), np.ones((3, 3), np.uint8)
    seen = cv2.erode(obj, kernel) if u < 0.25 else cv2.dilate(obj, kernel) if u < 0.5 else obj
    if size != CROP:
        depth, seen, obj, part = (cv2.resize(a, (CROP, CROP), interpolation=cv2.INTER_NEAREST)
                                  for a in (depth, seen, obj, part))
    if rng.random() < 0.5:
        depth, seen, obj, part = depth[:, ::-1], seen[:, ::-1], obj[:, ::-1], part[:, ::-1]
    x = crop_input(np.ascontiguousarray(depth), np.ascontiguousarray(seen),
                   object_depth(ex.depth, ex.object_mask))
    labelled = (obj > 0) & (seen > 0)
    return x, (part > 0) & labelled, labelled


def fit_head(net: PartNet, examples: list[PartExample], cfg: FinetuneConfig, on_step=None) -> list[float]:
    """Train ``net`` in place: per-pixel part-or-not on the object's pixels, the two sides
    weighted equally (a handle is a tenth of a mug: unweighted, "never the part" wins).
    Each crop comes from a situation drawn evenly, then one of its exemplars: a mug watched
    for 95 of 200 frames must not teach the head that mugs look like it."""
    import torch
    from torch.nn import functional as F

    from services.perception.train import optimise
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    # channels_last: oneDNN's convolutions run faster on NHWC (one thread, 40 steps on a
    # demo run's exemplars, alternated: 167-181 -> 142-146 ms a step)
    net.to(memory_format=torch.channels_last)
    net.train()

    groups: dict[str, list[PartExample]] = {}
    for ex in examples:
        groups.setdefault(ex.situation, []).append(ex)
    members = list(groups.values())

    def draw() -> PartExample:
        group = members[int(rng.integers(len(members)))]
        return group[int(rng.integers(len(group)))]

    def step_loss():
        crops = [training_crop(draw(), rng, cfg) for _ in range(cfg.batch)]
        x = torch.from_numpy(np.stack([c[0] for c in crops]))
        target = torch.from_numpy(np.stack([c[1] for c in crops])).float()
        known = torch.from_numpy(np.stack([c[2] for c in crops])).float()
        share = (target * known).sum() / known.sum().clamp(min=1.0)
        share = share.clamp(1e-3, 1 - 1e-3)
        weight = known * torch.where(target > 0, 0.5 / share, 0.5 / (1 - share))
        loss = F.binary_cross_entropy_with_logits(net(x).float(), target, reduction="none")
        return (loss * weight).sum() / known.sum().clamp(min=1.0)

    losses = optimise(list(net.parameters()), cfg.steps, cfg.lr, step_loss, on_step, cfg.precision,
                      cfg.budget_s)
    net.eval()
    return losses


def _probabilities(head: PartHead, examples: list[PartExample]) -> list[np.ndarray]:
    return [head.probabilities(ex.depth, [ex.object_mask])[0] for ex in examples]


def _scores(head: PartHead, probs: list[np.ndarray], examples: list[PartExample],
            threshold: float) -> dict[str, float]:
    """Scores of the head's answers at ``threshold``, its size limit applied as in use."""
    inter = pred_n = true_n = 0
    for p, ex in zip(probs, examples):
        found = head.limit((p > threshold) & ex.object_mask, p, ex.object_mask)
        inter += int(np.count_nonzero(found & ex.part_mask))
        pred_n += int(found.sum())
        true_n += int(ex.part_mask.sum())
    union = pred_n + true_n - inter
    return {"iou": inter / union if union else 0.0,
            "precision": inter / pred_n if pred_n else 0.0,
            "recall": inter / true_n if true_n else 0.0}


def scores_at(head: PartHead, examples: list[PartExample]) -> dict[str, float]:
    """Part IoU / precision / recall of ``head`` against the examples' own part labels."""
    return _scores(head, _probabilities(head, examples), examples, head.threshold)


def calibrate_threshold(head: PartHead, examples: list[PartExample],
                        thresholds: tuple[float, ...]) -> tuple[float, float]:
    """The threshold with the best IoU against the examples' own labels, and that IoU."""
    probs = _probabilities(head, examples)
    best = (head.threshold, -1.0)
    for th in thresholds:
        iou = _scores(head, probs, examples, th)["iou"]
        if iou > best[1]:
            best = (th, iou)
    return best


def finetune(store: ExemplarStore, concept: str, whole_class: str, base: SegModel,
             cfg: FinetuneConfig = FinetuneConfig(), on_step=None) -> tuple[SegModel, dict]:
    """``base`` with a trained part head for ``concept`` (replacing an older one) and its
    metrics; raise TooFewExemplars. The whole-object network is shared, not copied."""
    import torch

    from services.perception.train import loss_metrics
    n = store.count(concept)
    if n < cfg.min_exemplars:
        raise TooFewExemplars(f"{concept}: {n} exemplars, need at least {cfg.min_exemplars}")
    torch.set_num_threads(cfg.threads)
    t0 = time.time()
    train_items, val_items, val_on = split_exemplars(store.list(concept), cfg.val_share, cfg.seed)
    train = load_examples(store, train_items)
    val = train if val_items is train_items else load_examples(store, val_items)
    net = PartNet(cfg.base_channels)
    losses = fit_head(net, train, cfg, on_step)
    head = PartHead(concept, whole_class, net, max_share=label_share_limit(train, cfg.max_share_factor))
    threshold, _ = calibrate_threshold(head, val, cfg.thresholds)
    head = replace(head, threshold=threshold)
    model = base.with_part(head)
    metrics = {
        "concept": concept,
        "part_of": {concept: whole_class},
        "part_threshold": {concept: threshold},
        "part_max_share": {concept: round(head.max_share, 4)},
        "crop_pad": PAD,
        "exemplars": n,
        "situations": store.situations(concept),
        "train_frames": len(train),
        "val_frames": len(val),
        "val_on": val_on,
        "val_part": {k: round(v, 4) for k, v in scores_at(head, val).items()},
        **loss_metrics(losses),
        "steps": cfg.steps,  # configured; steps_run fewer where the time budget ended it
        "budget_s": cfg.budget_s,
        "train_seconds": round(time.time() - t0, 1),
        "parent_version": base.version,
    }
    return model, metrics


def label_share_limit(examples: list[PartExample], factor: float) -> float:
    """``factor`` times the 95th percentile of the labels' shares of their objects (at most 1;
    1 when ``factor`` is 0 or there are no labels). Objects that run off the picture are left
    out while any other is seen: what is seen of them is less than the object, so the label's
    share is too large (full115's store: limit 0.33 with them, 0.067 without; off-hook
    precision 0.30 -> 0.62). Where every one runs off, they set it (a limit, if a loose one)."""
    seen = [ex for ex in examples if ex.object_mask.any()]
    whole = [ex for ex in seen if not touches_border(ex.object_mask)]
    shares = np.array([ex.part_mask.sum() / ex.object_mask.sum() for ex in (whole or seen)])
    if factor <= 0 or not len(shares):
        return 1.0
    # Labels far above the rest are not what the part is: in full123's store six views of one
    # hung mug had labels over 29-36 % of it, the rest 2-12 %, and they took the limit from
    # 0.09 to 0.32 (a head trained on it: off-hook precision 0.65; with 0.09, 0.86). Left out
    # above Q3 + SHARE_FENCE_IQR interquartile ranges; Tukey's 1.5 or 3 also cut the limits of
    # live first trainings that had no such labels (full121's 0.058 -> 0.034), 5 only one.
    q1, q3 = np.percentile(shares, [25, 75])
    usual = shares[shares <= q3 + SHARE_FENCE_IQR * (q3 - q1)]
    return float(min(1.0, factor * np.percentile(usual, 95)))


def exemplar_hash(store: ExemplarStore, concept: str) -> str:
    """What a model was trained from: the hash of its concept's exemplar files' hashes."""
    import hashlib
    h = hashlib.sha256()
    for item in store.list(concept):
        h.update(item.sha256.encode())
    return h.hexdigest()

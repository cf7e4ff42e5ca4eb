"""``hang train perception``: render randomised sim scenes, train the U-Net, save a new version.

Training uses random crops (``crop``) of full-resolution frames, biased towards the small
classes (mugs, hooks), so a step costs what a 128x128 image costs while the network learns at
the resolution it runs at. Loss: class-weighted cross-entropy (weights ~ frequency^-1/2)
plus soft Dice.
Validation: IoU per class on full frames of held-out scenes (other seeds).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.nn import functional as F

from hanging.pixels import mask_pixels

from .dataset import AGENT_LOOK_P, CLASSES, FOCUS_CLASSES, Dataset, load_dataset, render_dataset, save_dataset
from .model_store import Manifest, save_model
from .precision import check_precision, compute
from .segmentation import ARCHITECTURES, DEFAULT_ARCH, SegModel, build_net, to_input


IGNORE = 255  # label value for pixels whose class is unknown: no loss there


@dataclass(frozen=True, slots=True)
class TrainConfig:
    model_root: str = "var/models"
    cache_dir: str = "var/datasets"  # rendered datasets are cached here by their parameters
    train_scenes: int = 32
    lift_scenes: int = 12  # more training scenes in which the gripper lifts a mug (dataset.py)
    val_scenes: int = 6
    views_per_scene: int = 8
    agent_look_p: float = AGENT_LOOK_P  # share of views that are the agent's own looks (dataset.py)
    first_train_seed: int = 1000  # train seeds 1000.., lift seeds 500000.., val seeds 900000..
    first_lift_seed: int = 500_000  # never overlap (the benchmark uses 950000..)
    first_val_seed: int = 900_000
    resolution: tuple[int, int] = (320, 240)
    crop: int = 128
    batch: int = 12
    steps: int = 1600  # val Hook IoU 0.896 at 1000 steps, 0.930 at 1600 (seg-v0003/4)
    lr: float = 3e-3
    base_channels: int = 16
    arch: str = DEFAULT_ARCH  # segmentation.ARCHITECTURES
    seed: int = 0
    threads: int = 2
    focus_crop_p: float = 0.6  # share of crops centred on a mug/hook/rack pixel
    meet_crop_p: float = 0.0  # ... of those, centred where two of them meet (meeting_pixels)
    dice_weight: float = 1.0  # loss = weighted cross-entropy + dice_weight * soft Dice
    edge_weight: float = 0.0  # cross-entropy weight of a pixel at a class edge: 1 + this
    hard_pixel_share: float = 1.0  # cross-entropy over this share of hardest pixels (1: all)
    precision: str = "auto"  # precision.py: bfloat16 where the CPU has it (step 0.28 -> 0.21 s)
    # Seconds the training steps may take (0: no limit): the schedule then ends with whichever
    # of ``steps`` and this comes first (``optimise``). 1600 steps took 336 s on a bfloat16
    # CPU and 8.5-18 minutes in a busy hour on a float32 one (session 45).
    budget_s: float = 0.0

    def __post_init__(self) -> None:
        if self.arch not in ARCHITECTURES:
            raise ValueError(f"TrainConfig.arch {self.arch!r} unknown; known: {sorted(ARCHITECTURES)}")
        w, h = self.resolution
        check_precision(self.precision)
        if not 0.0 < self.hard_pixel_share <= 1.0:
            raise ValueError(f"TrainConfig.hard_pixel_share {self.hard_pixel_share} must be in (0, 1]")
        if self.crop > min(w, h):
            raise ValueError(f"crop {self.crop} is larger than the {w}x{h} frames")
        if self.budget_s < 0:
            raise ValueError(f"TrainConfig.budget_s {self.budget_s} must be >= 0 (0: no limit)")


def meeting_pixels(lab: np.ndarray, focus_idx: list[int], reach: int = 2) -> np.ndarray:
    """Pixels of a focus class with a pixel of another focus class within ``reach`` (a
    square): where a hanging mug's handle meets its hook, or a mug its rack. Those are the
    pixels the network gives to the wrong one of the two."""
    kernel = np.ones((2 * reach + 1, 2 * reach + 1), np.uint8)
    near = {c: cv2.dilate((lab == c).astype(np.uint8), kernel).astype(bool) for c in focus_idx}
    out = np.zeros(lab.shape, bool)
    for c in focus_idx:
        others = np.zeros(lab.shape, bool)
        for d in focus_idx:
            if d != c:
                others |= near[d]
        out |= (lab == c) & others
    return out


def _batch(ds: Dataset, rng: np.random.Generator, cfg: TrainConfig, focus_idx: list[int],
           meeting: list | None = None):
    n, h, w = ds.labels.shape
    c = cfg.crop
    xs, ys = [], []
    for _ in range(cfg.batch):
        i = int(rng.integers(n))
        lab = ds.labels[i]
        cy, cx = rng.integers(h), rng.integers(w)
        if rng.random() < cfg.focus_crop_p:
            vv, uu = meeting[i] if meeting is not None and rng.random() < cfg.meet_crop_p else ((), ())
            if not len(vv):
                vv, uu = mask_pixels(np.isin(lab, focus_idx))
            if len(vv):
                k = int(rng.integers(len(vv)))
                cy, cx = vv[k], uu[k]
        y0 = int(np.clip(cy - c // 2 + rng.integers(-c // 4, c // 4 + 1), 0, h - c))
        x0 = int(np.clip(cx - c // 2 + rng.integers(-c // 4, c // 4 + 1), 0, w - c))
        rgb = ds.rgb[i, y0 : y0 + c, x0 : x0 + c].astype(np.float32)
        depth = ds.depth[i, y0 : y0 + c, x0 : x0 + c]
        lab = lab[y0 : y0 + c, x0 : x0 + c]
        # photometric jitter: gain, offset and per-channel tint
        rgb = rgb * rng.uniform(0.75, 1.25) + rng.uniform(-20, 20) + rng.normal(0, 6, 3)
        rgb = np.clip(rgb, 0, 255).astype(np.uint8)
        if rng.random() < 0.5:
            rgb, depth, lab = rgb[:, ::-1], depth[:, ::-1], lab[:, ::-1]
        xs.append(to_input(np.ascontiguousarray(rgb), np.ascontiguousarray(depth)))
        ys.append(torch.from_numpy(np.ascontiguousarray(lab).astype(np.int64)))
    return torch.cat(xs), torch.stack(ys)


def class_weights(ds: Dataset) -> torch.Tensor:
    flat = ds.labels.ravel()
    flat = flat[flat != IGNORE]  # pixels whose class is unknown carry no weight
    counts = np.bincount(flat, minlength=len(ds.classes)).astype(np.float64)
    freq = counts / counts.sum()
    w = np.where(counts > 0, 1.0 / np.sqrt(np.maximum(freq, 1e-6)), 0.0)
    w = w / w[counts > 0].mean()
    return torch.tensor(np.clip(w, 0.0, 10.0), dtype=torch.float32)


def soft_dice_loss(logits: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """1 - mean soft Dice over the classes present in the batch (IGNORE pixels left out).

    Cross-entropy alone is dominated by the large classes' interiors; Dice scores each class's
    overlap as a whole, which is what IoU measures on thin hooks and small mugs."""
    k = logits.shape[1]
    valid = (y != IGNORE).unsqueeze(1)
    probs = logits.softmax(1) * valid
    onehot = F.one_hot(torch.where(y == IGNORE, 0, y), k).permute(0, 3, 1, 2) * valid
    inter = (probs * onehot).sum((0, 2, 3))
    total = probs.sum((0, 2, 3)) + onehot.sum((0, 2, 3))
    present = onehot.sum((0, 2, 3)) > 0
    dice = (2 * inter + 1.0) / (total + 1.0)
    return 1.0 - dice[present].mean()


def pixel_cross_entropy(logits: torch.Tensor, y: torch.Tensor, weights: torch.Tensor,
                        edge_weight: float = 0.0, hard_share: float = 1.0) -> torch.Tensor:
    """Class-weighted cross-entropy (IGNORE pixels left out) in which a pixel whose 3x3
    neighbourhood holds another label counts ``1 + edge_weight`` times, over only the
    ``hard_share`` of the batch's pixels with the highest loss (bootstrapped cross-entropy;
    1: all of them). A mug's handle is a few pixels wide, all of it edge, and where a hanging
    mug meets its hook is edge too: those are the pixels the network gets wrong, and the
    interiors outnumber them. With every option at its default this is
    ``F.cross_entropy(logits, y, weight=weights, ignore_index=IGNORE)``."""
    valid = y != IGNORE
    scale = torch.ones_like(y, dtype=logits.dtype)
    if edge_weight > 0:
        yf = y.unsqueeze(1).float()
        edge = (F.max_pool2d(yf, 3, 1, 1) != -F.max_pool2d(-yf, 3, 1, 1))[:, 0]
        scale = scale + edge_weight * edge
    per_pixel = F.cross_entropy(logits, y, weight=weights, ignore_index=IGNORE, reduction="none") * scale
    w_pixel = weights[torch.where(valid, y, 0)] * valid * scale
    if hard_share < 1.0:
        n = int(valid.sum())
        k = max(1, int(round(hard_share * n)))
        if k < n:
            # the hardest by loss per unit of weight, so a rare class's weight does not
            # alone make its easy pixels "hard"
            hardness = torch.where(valid, per_pixel / w_pixel.clamp_min(1e-12), -1.0).flatten()
            keep = torch.zeros_like(hardness, dtype=torch.bool)
            keep[hardness.topk(k).indices] = True
            keep = keep.view_as(valid)
            per_pixel, w_pixel = per_pixel * keep, w_pixel * keep
    return per_pixel.sum() / w_pixel.sum().clamp_min(1e-6)


def optimise(params, steps: int, lr: float, step_loss, on_step=None,
             precision: str = "auto", budget_s: float = 0.0) -> list[float]:
    """AdamW with a one-cycle schedule over ``steps``; ``step_loss()`` gives each step's loss
    (it draws its own batch), computed at ``precision`` (precision.py; the weights and the
    optimiser stay float32). ``on_step(done, loss)`` after each step, ``done`` being how far
    the schedule has come, in steps (``steps`` at the end). Returns the losses, one a step.

    ``budget_s`` (0: none): the schedule also runs on the clock, and ends with whichever
    of ``steps`` and ``budget_s`` seconds comes first. Where a step takes longer than
    ``budget_s / steps`` (a slow or busy machine), the schedule is moved on to the clock's
    share of the budget, so the learning rate still warms up and anneals over the whole
    training and the last steps are taken at the schedule's end, not cut off at its peak. The
    budget counts from the end of the first step."""
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=max(steps, 1),
                                                pct_start=0.15)
    losses = []
    done = 0  # schedule steps taken: each step takes one, and the clock may take more
    t0 = None
    while done < steps:
        with compute(precision):
            loss = step_loss()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(loss.item())
        target = done + 1
        if budget_s > 0 and t0 is None:
            # the clock starts after the first step, whose one-off costs would move the
            # schedule on (AdamW's first step imports torch._dynamo: 2.0 s in a profile of a
            # part head's training, whose later steps took 0.1 s)
            t0 = time.perf_counter()
        elif budget_s > 0:
            on_clock = 1 + int(np.ceil((steps - 1) * (time.perf_counter() - t0) / budget_s))
            target = min(steps, max(target, on_clock))
        while done < target:
            sched.step()
            done += 1
        if on_step is not None:
            on_step(done, losses[-1])
    return losses


LOSS_CURVE_POINTS = 80  # a manifest's training curve: mean losses over this many windows


def loss_curve(losses: list[float], points: int = LOSS_CURVE_POINTS) -> list[list[float]]:
    """[last step, mean loss] of each of up to ``points`` equal windows of ``losses`` (step 1
    first): the training curve a manifest keeps and the demo's report draws."""
    edges = np.unique(np.linspace(0, len(losses), min(points, len(losses)) + 1).astype(int))
    return [[int(b), round(float(np.mean(losses[a:b])), 4)] for a, b in zip(edges[:-1], edges[1:])]


def loss_metrics(losses: list[float]) -> dict:
    """What a model's manifest keeps of its training's losses: the steps taken (``steps_run``:
    fewer than configured where a time budget ended the schedule), the mean of the last 20
    steps (``final_loss``; None for no step) and the curve (``loss_curve``)."""
    return {"steps_run": len(losses),
            "final_loss": round(float(np.mean(losses[-20:])), 4) if losses else None,
            "loss_curve": loss_curve(losses)}


def fit(model: SegModel, ds: Dataset, cfg: TrainConfig, on_step=None) -> list[float]:
    """Train ``model.net`` in place; ``on_step(step, loss)`` after each step. Returns losses."""
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    focus_idx = [ds.classes.index(c) for c in FOCUS_CLASSES if c in ds.classes]
    meeting = [mask_pixels(meeting_pixels(lab, focus_idx)) for lab in ds.labels] \
        if cfg.meet_crop_p > 0 else None
    weights = class_weights(ds)
    # channels_last: oneDNN's convolutions run faster on NHWC (about 18 % a step, session 9)
    net = model.net.to(memory_format=torch.channels_last)
    net.train()

    def step_loss():
        x, y = _batch(ds, rng, cfg, focus_idx, meeting)
        logits = net(x.contiguous(memory_format=torch.channels_last)).float()
        if cfg.edge_weight > 0 or cfg.hard_pixel_share < 1.0:
            loss = pixel_cross_entropy(logits, y, weights, cfg.edge_weight, cfg.hard_pixel_share)
        else:
            loss = F.cross_entropy(logits, y, weight=weights, ignore_index=IGNORE)
        return loss + cfg.dice_weight * soft_dice_loss(logits, y)

    losses = optimise(net.parameters(), cfg.steps, cfg.lr, step_loss, on_step, cfg.precision,
                      cfg.budget_s)
    net.eval()
    model.forget_inference_net()  # the folded copy holds the old weights
    return losses


def evaluate(model: SegModel, ds: Dataset) -> dict[str, float]:
    """IoU per class over all pixels of ``ds`` (classes absent from both truth and prediction
    are left out)."""
    k = len(model.classes)
    inter = np.zeros(k)
    union = np.zeros(k)
    for i in range(len(ds)):
        pred = model.predict(ds.rgb[i], ds.depth[i])
        truth = ds.labels[i]
        for c in range(1, k):
            p, t = pred == c, truth == c
            inter[c] += np.count_nonzero(p & t)
            union[c] += np.count_nonzero(p | t)
    return {model.classes[c]: round(float(inter[c] / union[c]), 4) for c in range(1, k) if union[c] > 0}


def cached_dataset(cfg: TrainConfig, seeds: range, tag: str, on_scene=None,
                   lift: bool = False) -> Dataset:
    """Rendered frames of ``seeds``, from ``cfg.cache_dir`` when rendered before. The file
    name holds every parameter of the rendering (``tag`` "lift" for lift scenes)."""
    looks = f"-a{cfg.agent_look_p:g}" if cfg.agent_look_p > 0 else ""
    name = (f"{tag}-s{seeds.start}-n{len(seeds)}-v{cfg.views_per_scene}{looks}"
            f"-{cfg.resolution[0]}x{cfg.resolution[1]}.npz")
    path = Path(cfg.cache_dir) / name
    if path.is_file():
        return load_dataset(path)
    ds = render_dataset(seeds, cfg.views_per_scene, resolution=cfg.resolution,
                        view_seed=seeds.start, on_scene=on_scene, lift=lift,
                        agent_look_p=cfg.agent_look_p)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_dataset(path, ds)
    return ds


def concat(a: Dataset, b: Dataset) -> Dataset:
    return Dataset(np.concatenate([a.rgb, b.rgb]), np.concatenate([a.depth, b.depth]),
                   np.concatenate([a.labels, b.labels]), a.classes, a.scene_seeds + b.scene_seeds)


def run_training(cfg: TrainConfig = TrainConfig(), console=None) -> Manifest:
    """Render (or reuse cached) data, train, validate and save the next model version."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    torch.set_num_threads(cfg.threads)
    console = console or Console(stderr=True)
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[info]}"), TimeRemainingColumn())
    t0 = time.time()
    with Progress(*columns, console=console) as bar:
        t_render = bar.add_task("render train scenes", total=cfg.train_scenes, info="")
        train = cached_dataset(cfg, range(cfg.first_train_seed, cfg.first_train_seed + cfg.train_scenes),
                               "train", lambda i, n: bar.update(t_render, completed=i))
        bar.update(t_render, completed=cfg.train_scenes)
        if cfg.lift_scenes > 0:
            t_lift = bar.add_task("render lift scenes", total=cfg.lift_scenes, info="")
            lift = cached_dataset(cfg, range(cfg.first_lift_seed, cfg.first_lift_seed + cfg.lift_scenes),
                                  "lift", lambda i, n: bar.update(t_lift, completed=i), lift=True)
            bar.update(t_lift, completed=cfg.lift_scenes)
            train = concat(train, lift)
        t_val = bar.add_task("render val scenes", total=cfg.val_scenes, info="")
        val = cached_dataset(cfg, range(cfg.first_val_seed, cfg.first_val_seed + cfg.val_scenes),
                             "val", lambda i, n: bar.update(t_val, completed=i))
        bar.update(t_val, completed=cfg.val_scenes)
        t_train = bar.add_task("train", total=cfg.steps, info="loss -")
        torch.manual_seed(cfg.seed)
        model = SegModel(build_net(cfg.arch, len(train.classes), cfg.base_channels),
                         train.classes, cfg.resolution)
        recent: list[float] = []

        def on_step(step, loss):
            recent.append(loss)
            bar.update(t_train, completed=step, info=f"loss {np.mean(recent[-20:]):.3f}")

        losses = fit(model, train, cfg, on_step)
    iou = evaluate(model, val)
    metrics = {
        "val_iou": iou,
        "train_frames": len(train),
        "val_frames": len(val),
        **loss_metrics(losses),
        "train_seconds": round(time.time() - t0, 1),
        "config": {k: v for k, v in asdict(cfg).items() if k not in ("model_root", "cache_dir")},
    }
    data_hash = train.content_hash()
    manifest = save_model(cfg.model_root, model, train_data_hash=data_hash, metrics=metrics,
                          created_unix=time.time())
    console.print(f"saved seg-v{manifest.version:04d} under {cfg.model_root}: val IoU {iou}")
    return manifest


def config_from_args(argv: list[str] | None = None) -> TrainConfig:
    p = argparse.ArgumentParser(prog="hang train perception", description=__doc__.splitlines()[0])
    for f in fields(TrainConfig):
        if f.name == "resolution":
            p.add_argument("--resolution", type=int, nargs=2, default=list(f.default),
                           metavar=("W", "H"))
        else:
            p.add_argument("--" + f.name.replace("_", "-"), type=type(f.default), default=f.default)
    ns = vars(p.parse_args(argv))
    ns["resolution"] = tuple(ns["resolution"])
    return TrainConfig(**ns)


def main(argv: list[str] | None = None) -> int:
    run_training(config_from_args(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

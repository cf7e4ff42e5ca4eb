"""`hang bench parts --out parts.json`: how well the learned part is seen, against the truth.

On held-out frames of new random scenes (seeds never used for training), rendered in
lock-step, the newest model that knows the concept runs through the perception core; its part
regions are scored against the simulation's ground-truth handle pixels (evaluation only):

* precision: share of predicted part pixels that lie on the true handle;
* detection rate: frames with a visible handle (>= 10 px) where a part is predicted on it;
* IoU with the handle; each for mugs hanging on hooks and mugs elsewhere;
* old-class IoU (whole-object classes) of the parent model and of the new one, same frames;
* the share of the visible true handle pixels that the parent model labels as the mug's own
  class, on and off hooks: a part head looks only inside its whole's mask, so a handle the
  whole-object network gave to the hook bounds what any head can find there;
* exemplars stored, and seconds from concept to live model (from the model's manifest);
* where each missed handle was lost (``misses``: ``MISS_CAUSES``), and a picture of them
  beside the output (``<out>_misses.png``: the mug, the head's probability, the true handle
  in green, the head's marks in red, both in yellow).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from hanging.files import write_json_atomic
from hanging.schema import Action, QuerySet, Query


# Where a visible handle with no part on it was lost, in the order perception loses it:
# no mug's mask holds it (the whole-object network gave it to another class), the part head
# gave it under its threshold on every pixel, or the head marked some of it and the share
# limit, the cut to the protrusion or the filters after it took that away.
MISS_CAUSES = ("not_in_whole", "head_under_threshold", "lost_to_limit_or_cut")
MISS_PICTURE_MAX = 24  # missed handles shown in the picture


def new_part_score(misses: bool = False) -> dict:
    """An empty tally; with ``misses``, also of where missed handles were lost (the bench
    counts them; the live demo has no part head's marks to tell)."""
    acc = {"pred": 0, "hit": 0, "true": 0, "frames": 0, "detected": 0}
    if misses:
        acc["misses"] = {c: 0 for c in MISS_CAUSES}
    return acc


def miss_cause(truth: np.ndarray, candidates) -> str:
    """Which of ``MISS_CAUSES`` lost the handle ``truth``, from what the head marked before
    its share limit (``part_head.PartCandidates``: probability 0 outside the wholes it
    searched; None: the model has no such head)."""
    if candidates is None or not (truth & (candidates.prob > 0)).any():
        return "not_in_whole"
    if not (truth & candidates.over).any():
        return "head_under_threshold"
    return "lost_to_limit_or_cut"


def add_part_score(acc: dict, pred: np.ndarray, truth: np.ndarray) -> bool:
    """Accumulate one mug's predicted part pixels against its true handle pixels; whether
    its handle was visible and missed."""
    acc["pred"] += int(pred.sum())
    acc["hit"] += int((pred & truth).sum())
    acc["true"] += int(truth.sum())
    if truth.sum() < 10:  # no visible handle
        return False
    detected = bool((pred & truth).any())
    acc["frames"] += 1
    acc["detected"] += int(detected)
    return not detected


def part_summary(acc: dict) -> dict:
    union = acc["pred"] + acc["true"] - acc["hit"]
    out = {"precision": acc["hit"] / acc["pred"] if acc["pred"] else None,
           "detection_rate": acc["detected"] / acc["frames"] if acc["frames"] else None,
           "iou": acc["hit"] / union if union else None,
           "frames_with_visible_handle": acc["frames"]}
    if "misses" in acc:
        out["misses"] = dict(acc["misses"])
    return out


def miss_tile(rgb: np.ndarray, obj: np.ndarray, truth: np.ndarray, candidates,
              caption: str) -> np.ndarray:
    """One missed handle for the picture: the mug, the head's probability, truth and marks."""
    import cv2
    ys, xs = np.nonzero(obj)
    y0, y1 = max(0, ys.min() - 8), min(obj.shape[0], ys.max() + 9)
    x0, x1 = max(0, xs.min() - 8), min(obj.shape[1], xs.max() + 9)
    box = (slice(y0, y1), slice(x0, x1))
    prob = np.zeros(obj.shape, np.float32) if candidates is None else candidates.prob
    over = np.zeros(obj.shape, bool) if candidates is None else candidates.over & obj
    heat = cv2.applyColorMap((np.clip(prob[box], 0, 1) * 255).astype(np.uint8),
                             cv2.COLORMAP_JET)[..., ::-1]
    marks = rgb[box] // 2
    marks[truth[box]] = (0, 255, 0)
    marks[over[box]] = (255, 0, 0)
    marks[over[box] & truth[box]] = (255, 255, 0)
    tile = np.hstack([rgb[box], heat, marks])
    scale = 96 / tile.shape[0]
    tile = cv2.resize(tile, (max(1, int(tile.shape[1] * scale)), 96), interpolation=cv2.INTER_NEAREST)
    cv2.putText(tile, caption, (2, 10), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (255, 255, 255), 1)
    return tile


def write_miss_picture(path: str, tiles: list[np.ndarray]) -> None:
    """The tiles one under another (left-aligned), as a PNG written atomically."""
    import cv2

    from hanging.files import write_atomic
    if not tiles:
        return
    width = max(t.shape[1] for t in tiles)
    sheet = np.vstack([np.pad(t, ((0, 2), (0, width - t.shape[1]), (0, 0))) for t in tiles])
    ok, buf = cv2.imencode(".png", sheet[..., ::-1])
    if ok:
        write_atomic(path, buf.tobytes())


def _handle_labelled_whole(model, frames_gt, handles, whole: str, near_view) -> dict:
    """Share of the true handle pixels (``handles``: per frame, (mask, "on_hook" |
    "off_hook") pairs) that ``model`` labels ``whole``; ``near_view`` as perception passes it."""
    hit = {"on_hook": 0, "off_hook": 0}
    total = dict(hit)
    for (frame, _gt), frame_handles in zip(frames_gt, handles):
        if not frame_handles:
            continue
        pred = model.predict(frame.rgb, frame.depth, near_view=near_view)
        for mask, key in frame_handles:
            hit[key] += int((pred[mask] == model.classes.index(whole)).sum())
            total[key] += int(mask.sum())
    return {k: round(hit[k] / total[k], 4) if total[k] else None for k in hit}


def _class_iou(model, frames_gt, classes, near_view, part_reclaim=()) -> dict:
    """IoU per old class; ``near_view`` and ``part_reclaim`` as perception passes them."""
    from services.perception.dataset import class_labels
    inter = {c: 0 for c in classes}
    union = {c: 0 for c in classes}
    for frame, gt in frames_gt:
        pred = model.predict(frame.rgb, frame.depth, part_reclaim=part_reclaim, near_view=near_view)
        # a learned part counts as its whole (a handle is part of the mug)
        for part, whole in dict(getattr(model, "part_of", ())).items():
            pred = np.where(pred == model.classes.index(part), model.classes.index(whole), pred)
        truth = class_labels(gt, tuple(model.classes))
        for c in classes:
            i = model.classes.index(c)
            p, t = pred == i, truth == i
            inter[c] += int((p & t).sum())
            union[c] += int((p | t).sum())
    return {c: round(inter[c] / union[c], 4) for c in classes if union[c]}


def run(out_path: str, model_root: str = "var/models", concept: str = "MugSuppByHook",
        scenes: int = 4, views: int = 6, first_seed: int = 700_000, exemplar_dir: str = "",
        **perception_config) -> dict:
    """Extra keyword arguments are ``PerceptionConfig`` fields (e.g. part_from_min_prob)."""
    from services.perception.config import PerceptionConfig
    from services.perception.core import Perception
    from services.perception.model_store import load_model, version_dir, versions
    from services.sim.core import SimWorld
    from services.sim.scene import random_scene

    root = Path(model_root)
    found = None
    for v in reversed(versions(root)):
        model, manifest = load_model(version_dir(root, v))
        if concept in model.classes:
            found = (model, manifest)
            break
    if found is None:
        raise SystemExit(f"no model under {root} knows {concept}; run the demo (or part learning) first")
    model, manifest = found
    # "before" is the whole-object model the concept was first learnt on (a retrain's parent
    # already knows the part)
    parent, v = None, manifest.parent_version
    while v:
        parent, parent_manifest = load_model(version_dir(root, v))
        if concept not in parent.classes:
            break
        v = parent_manifest.parent_version
    # one frame per view: scored per frame, so no multi-frame confirmation of new objects
    config = PerceptionConfig(**{"track_min_hits": 1, **perception_config})
    rng = np.random.default_rng(first_seed)
    acc = {k: new_part_score(misses=True) for k in ("on_hook", "off_hook")}
    frames_gt = []
    handles = []  # per frame: (true handle pixels, "on_hook" | "off_hook") of each mug
    miss_tiles = []
    for seed in range(first_seed, first_seed + scenes):
        scene = random_scene(seed)
        world = SimWorld(scene, render=True)
        world.settle(0.5)
        mugs = [i for i in world.object_ids if world.object_class(i) == "Mug"]
        hooks = [i for i in world.object_ids if world.object_class(i) == "Hook"]
        perception = Perception(model, config, world.robot_description())
        perception.set_queries(QuerySet(1, (Query("objects", ""),)))
        for k in range(views):
            target = mugs[int(rng.integers(len(mugs)))]
            world.apply(Action(f"v{k}", "look_at", target, params=(
                ("distance", float(rng.uniform(0.45, 0.8))), ("azimuth", float(rng.uniform(-40, 40))))))
            world.step(5)
            frame, gt = world.render()
            frames_gt.append((frame, gt))
            handles.append([])
            _batch, masks = perception.process(frame)
            parts = {m.object_id: m.mask for m in masks.objects if m.class_name == concept}
            # the network's last run: a frame that reused its segments showed the same picture
            candidates = perception.part_candidates(concept)
            placed = set()
            for idx, sim_id in enumerate(gt.object_ids, start=1):
                if world.object_class(sim_id) != "Mug":
                    continue
                true_handle = (gt.instance == idx) & (gt.part > 0)
                obj_px = gt.instance == idx
                pred = np.zeros_like(true_handle)
                for pid, m in parts.items():  # parts whose pixels fall on this mug
                    if (m & obj_px).sum() * 2 >= m.sum():
                        pred |= m
                        placed.add(pid)
                hooked = any(world.is_hooked(sim_id, h) for h in hooks)
                key = "on_hook" if hooked else "off_hook"
                if add_part_score(acc[key], pred, true_handle):  # a visible handle missed
                    cause = miss_cause(true_handle, candidates)
                    acc[key]["misses"][cause] += 1
                    if len(miss_tiles) < MISS_PICTURE_MAX:
                        miss_tiles.append(miss_tile(frame.rgb, obj_px, true_handle, candidates,
                                                    f"{seed} v{k} {key} {cause}"))
                if true_handle.any():
                    handles[-1].append((true_handle, "on_hook" if hooked else "off_hook"))
            # a part on no mug (a "mug" segmented on a hook or the wall) is wrong everywhere:
            # its pixels count against off-hook precision, as the live demo scores them
            acc["off_hook"]["pred"] += sum(int(m.sum()) for pid, m in parts.items() if pid not in placed)
    old = [c for c in model.classes[1:] if c != concept and "SuppBy" not in c]
    store_count = None
    if exemplar_dir:
        from .store import ExemplarStore
        store_count = ExemplarStore(exemplar_dir).count(concept)
    result = {
        "benchmark": "parts",
        "concept": concept,
        "model_version": manifest.version,
        "parent_version": manifest.parent_version,
        "before_version": parent.version if parent is not None else None,
        "held_out_frames": len(frames_gt),
        "scene_seeds": [first_seed, first_seed + scenes - 1],
        "on_hook": part_summary(acc["on_hook"]),
        "off_hook": part_summary(acc["off_hook"]),
        "old_class_iou_before": _class_iou(parent, frames_gt, old, config.near_view()) if parent else None,
        "old_class_iou_after": _class_iou(model, frames_gt, old, config.near_view(),
                                          config.part_reclaim_rules()),
        "handle_labelled_whole_before": _handle_labelled_whole(
            parent, frames_gt, handles, dict(model.part_of)[concept], config.near_view()) if parent else None,
        "exemplars": store_count if store_count is not None else manifest.metrics.get("exemplars"),
        "train_seconds": manifest.metrics.get("train_seconds"),
        "seconds_from_trigger_to_saved": manifest.metrics.get("seconds_from_trigger"),
        "validation_on_own_labels": manifest.metrics.get("val_part"),
        "aims": {"precision_min": 0.85, "detection_rate_min": 0.9, "old_class_iou_drop_max": 0.02,
                 "concept_to_live_s_max": 300},
        "perception_config": perception_config,
        "cpu_count": os.cpu_count(),
    }
    write_json_atomic(out_path, result)
    write_miss_picture(str(Path(out_path).with_suffix("")) + "_misses.png", miss_tiles)
    return result

"""``hang bench perception``: accuracy and latency on held-out randomised sim scenes.

Every frame is rendered in lock-step with the simulation and answered by the real
``Perception`` core (trained network, flow, contact); ground truth is used only to score:

* mask IoU per class (network output vs the sim's instance labels), also by kind of view:
  random views, the agent's own goal looks (at one object, then another from 0.45-0.55 m),
  a moving camera, carries;
* contact precision / recall over the queried pairs: each mug perception sees is queried
  with ("contact", mug, ""); a perception id is matched to the sim object that covers most of
  its mask; truth is the sim's contact set (touching collision shapes), and for two bodies
  physics never moves, between which it computes none, their shapes within 2 mm
  (``SimWorld.truly_touching``: a wall stands on the floor);
* movement accuracy for scripted moves (a mug carried towards / away from an object, a mug
  dropped, everything static while the camera moves): perception's triple vs the label the
  sim's own object velocities give with the same thresholds (truth speeds within 50 % of a
  threshold are counted as ambiguous and not scored);
* object identity over a tour (the head looks at each mug, hook and table in turn, twice, in
  a random order, with one Perception throughout): perception ids per sim object (ideal 1),
  share of objects that kept their id from the first round to the second, ids that were
  matched to more than one sim object (swaps), and ids never matched to a sim mug, hook or
  table (spurious: mislabelled blobs);
* per-frame latency by stage (network, flow, contact, total) p50 / p99.
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from hanging.schema import Action, Pose, Query, QuerySet

from .config import PerceptionConfig
from .core import NOT_DENIED, Perception
from .dataset import class_labels
from .model_store import load_latest

HELD_OUT_FIRST_SEED = 950_000  # train uses 1000.., validation 900000..
FRAME_DT = 0.1  # s of simulation between frames (10 Hz)
SETTLE_S = 1.5  # physics before the first frame, so hanging mugs have stopped swinging
# truth speeds within this fraction of a threshold are not scored: the sim's truth uses object
# origins, perception the visible surface, so their projections differ slightly
AMBIGUOUS = 0.5
TOUR_FRAMES_PER_STOP = 10  # frames the head dwells on each object of the identity tour (1 s)
# what the identity tour looks at: tables too, which are seen a part at a time (the agent's
# goals name the table to set a mug down on)
TOUR_CLASSES = ("Mug", "Hook", "Table")


def _match_ids(masks, gt) -> dict[str, str]:
    """Perception id -> sim object id covering most of its mask (at least half of it)."""
    out = {}
    for m in masks:
        vals = gt.instance[m.mask]
        if len(vals) == 0:
            continue
        counts = np.bincount(vals, minlength=len(gt.object_ids) + 1)
        best = int(counts.argmax())
        if best > 0 and counts[best] >= 0.5 * len(vals):
            out[m.object_id] = gt.object_ids[best - 1]
    return out


class _Scores:
    def __init__(self, classes):
        self.classes = classes
        self.inter = np.zeros(len(classes))
        self.union = np.zeros(len(classes))
        self.inter_by_kind = defaultdict(lambda: np.zeros(len(classes)))
        self.union_by_kind = defaultdict(lambda: np.zeros(len(classes)))
        # truth class -> predicted class pixel counts (where the masks go wrong)
        self.confusion = np.zeros((len(classes), len(classes)), np.int64)
        self.confusion_by_kind = defaultdict(lambda: np.zeros((len(classes), len(classes)), np.int64))
        self.contact = Counter()
        self.contact_by_pair = defaultdict(Counter)  # "Mug-Hook" -> tp/fp/fn/tn
        self.fp_gaps_m: list[float] = []  # the true gap of each false contact (sim true_gap)
        self.movement = Counter()
        self.movement_by_kind = defaultdict(Counter)
        self.stages = defaultdict(list)
        self.network_ms = {"whole": [], "region": []}  # the network stage by how it ran
        self.identity = Counter()

    def iou(self, pred: np.ndarray, truth: np.ndarray, kind: str) -> None:
        k = len(self.classes)
        for c in range(1, k):
            p, t = pred == c, truth == c
            i, u = np.count_nonzero(p & t), np.count_nonzero(p | t)
            self.inter[c] += i
            self.union[c] += u
            self.inter_by_kind[kind][c] += i
            self.union_by_kind[kind][c] += u
        confusion = np.bincount(truth.astype(np.int64).ravel() * k + pred.ravel(),
                                minlength=k * k).reshape(k, k)
        self.confusion += confusion
        self.confusion_by_kind[kind] += confusion

    def _ious(self, inter, union) -> dict:
        return {self.classes[i]: round(float(inter[i] / union[i]), 4)
                for i in range(1, len(self.classes)) if union[i] > 0}

    def confusions(self, focus=("Mug", "Hook", "Gripper"), predicted: bool = False,
                   kind: str | None = None) -> dict:
        """For each focus class, the share of its true pixels predicted as each other class
        (``predicted``: the share of the pixels predicted as it that are truly each other
        class, where its false positives come from); over the views of one ``kind``, if given."""
        out = {}
        matrix = self.confusion if kind is None else self.confusion_by_kind[kind]
        matrix = matrix.T if predicted else matrix
        for name in focus:
            if name not in self.classes:
                continue
            c = self.classes.index(name)
            row = matrix[c]
            if row.sum() == 0:
                continue
            out[name] = {self.classes[j]: round(float(row[j] / row.sum()), 4)
                         for j in range(len(self.classes)) if j != c and row[j] / row.sum() >= 0.005}
        return out

    def times(self, stage_s: dict) -> None:
        for k in ("network", "segments", "flow", "contact", "total"):
            self.stages[k].append(stage_s.get(k, 0.0) * 1000)

    def summary(self, contact_distance_m: float) -> dict:
        c, m = self.contact, self.movement
        tp, fp, fn = c["tp"], c["fp"], c["fn"]
        # false contacts whose objects are nearer than the perception's contact distance: a
        # gap depth at this resolution cannot resolve, not a contact made up
        near = sum(g < contact_distance_m for g in self.fp_gaps_m)
        lat = {k: {"p50_ms": round(float(np.percentile(v, 50)), 2),
                   "p99_ms": round(float(np.percentile(v, 99)), 2)} for k, v in self.stages.items() if v}
        return {
            "mask_iou": self._ious(self.inter, self.union),
            "mask_iou_by_kind": {k: self._ious(self.inter_by_kind[k], self.union_by_kind[k])
                                 for k in self.inter_by_kind},
            "mask_truth_predicted_as": self.confusions(),
            "mask_predicted_truly": self.confusions(predicted=True),
            "mask_predicted_truly_by_kind": {k: self.confusions(predicted=True, kind=k)
                                             for k in sorted(self.confusion_by_kind)},
            "contact": {"precision": round(tp / (tp + fp), 4) if tp + fp else None,
                        "recall": round(tp / (tp + fn), 4) if tp + fn else None,
                        # undecided pairs (both cut off by the border: no answer) that touch
                        # counted as misses, too
                        "recall_with_undecided": round(tp / (tp + fn + c["undecided_touching"]), 4)
                        if tp + fn + c["undecided_touching"] else None,
                        "undecided": {"touching": c["undecided_touching"], "apart": c["undecided_apart"]},
                        "tp": tp, "fp": fp, "fn": fn, "tn": c["tn"], "unmatched": c["unmatched"],
                        "fp_true_gap_mm": sorted(round(g * 1000, 1) for g in self.fp_gaps_m),
                        "fp_near_misses": near,
                        "precision_without_near_misses": round(tp / (tp + fp - near), 4)
                        if tp + fp - near else None,
                        "by_pair": {k: dict(v) for k, v in sorted(self.contact_by_pair.items())}},
            "movement": {"accuracy": round(m["right"] / (m["right"] + m["wrong"]), 4)
                         if m["right"] + m["wrong"] else None,
                         "right": m["right"], "wrong": m["wrong"], "unanswered": m["unanswered"],
                         "ambiguous_not_scored": m["ambiguous"],
                         "by_kind": {k: dict(v) for k, v in self.movement_by_kind.items()}},
            "identity": self._identity(),
            "latency": lat,
            # config region_max_share: from a still head, the network ran on the changed box
            "network_by_run": {k: {"frames": len(v), "p50_ms": round(float(np.percentile(v, 50)), 2)
                                   if v else None} for k, v in self.network_ms.items()},
        }

    def _identity(self, prefix: str = "") -> dict:
        i = Counter({k[len(prefix):]: v for k, v in self.identity.items() if k.startswith(prefix)})
        out = {"objects": i["objects"], "ids": i["ids"],
               "ids_per_object": round(i["ids"] / i["objects"], 3) if i["objects"] else None,
               "kept_id_share": round(i["kept"] / i["revisited"], 3) if i["revisited"] else None,
               "revisited": i["revisited"]}
        if not prefix:
            out["swapped_ids"] = i["swaps"]
            out["spurious_ids"] = i["spurious"]
            out["by_class"] = {c: self._identity(c + "_") for c in TOUR_CLASSES
                               if self.identity[c + "_objects"]}
        return out


def _true_motion_label(w, s, o, prev_pos, dt: float, cfg: PerceptionConfig,
                       predicate: str = "") -> str | None:
    """The label the sim's own object positions give for s and o over the last frame gap
    (relative to the floor: ``moves_down`` or not, or for a ``stillness`` triple, at rest
    or not)."""
    if s not in prev_pos or (o != "floor" and o not in prev_pos):
        return None
    ps1 = np.asarray(w.object_pose(s).position)
    vs = (ps1 - prev_pos[s]) / dt
    if o == "floor" and predicate == "stillness":
        speed = float(np.linalg.norm(vs))
        if abs(speed - cfg.approach_mps) < AMBIGUOUS * cfg.approach_mps:
            return None
        return "stillness" if speed < cfg.approach_mps else "-stillness"
    if o == "floor":
        if abs(abs(vs[2]) - cfg.moves_down_mps) < AMBIGUOUS * cfg.moves_down_mps:
            return None
        return "moves_down" if vs[2] < -cfg.moves_down_mps else "-moves_down"
    po1 = np.asarray(w.object_pose(o).position)
    vo = (po1 - prev_pos[o]) / dt
    line = po1 - ps1
    speed = float(np.dot(vo - vs, line / np.linalg.norm(line)))
    if abs(abs(speed) - cfg.approach_mps) < AMBIGUOUS * cfg.approach_mps:
        return None  # too close to the threshold for the object-origin truth to be fair
    if speed <= -cfg.approach_mps:
        return "approaches"
    if speed >= cfg.approach_mps:
        return "departs"
    return "stillness"


def _frame(w, p: Perception, scores: _Scores, classes, queries, kind: str, prev_pos: dict,
           dt: float = FRAME_DT):
    frame, gt = w.render("head_cam")
    p.set_queries(QuerySet(frame.frame_id, tuple(queries(p))))
    regions_before = p.network_runs["region"]
    out = p.process(frame)
    if out is not None and "network" in p.stage_s:  # how the network ran, and how long
        run = "region" if p.network_runs["region"] > regions_before else "whole"
        scores.network_ms[run].append(p.stage_s["network"] * 1000)
    truth_labels = class_labels(gt, classes)
    # the class map perception used for this frame (a region run keeps the last run's logits
    # outside what changed: config region_max_share); unsegmented, the same net and filter
    pred = p.last_labels if out is not None and p.labels_of == frame.frame_id else \
        p.model.predict(frame.rgb, frame.depth, p.config.confidence_floors(), p.config.reclaim_rules(),
                        p.config.part_reclaim_rules(), p.known_pixels(frame), p.config.near_view())
    scores.iou(pred, truth_labels, kind)
    if out is None:
        return None, gt
    batch, masks = out
    scores.times(p.stage_s)
    ids = _match_ids(masks.objects, gt)
    true_contacts = w.true_contacts()
    for t in batch.triples:
        if t.predicate == "contacts":
            gs, go = ids.get(t.subject), ids.get(t.object)
            if gs is None or go is None or gs == go:
                scores.contact["unmatched"] += 1
                continue
            truth = w.truly_touching(gs, go, true_contacts)
            said = not t.negated
            outcome = ("tp" if truth else "fp") if said else ("fn" if truth else "tn")
            scores.contact[outcome] += 1
            if outcome == "fp":
                scores.fp_gaps_m.append(w.true_gap(gs, go))
            cls = dict(zip(gt.object_ids, gt.object_classes))
            scores.contact_by_pair["-".join(sorted((cls.get(gs, gs), cls.get(go, go))))][outcome] += 1
        elif t.predicate in ("approaches", "departs", "stillness", "moves_down"):
            gs = ids.get(t.subject)
            go = "floor" if t.object == "floor" else ids.get(t.object)
            if gs is None or go is None:
                continue
            label = _true_motion_label(w, gs, go, prev_pos, dt, p.config, t.predicate)
            if label is None:
                scores.movement["ambiguous"] += 1
                continue
            said = ("-" if t.negated else "") + t.predicate
            right = said == label
            scores.movement["right" if right else "wrong"] += 1
            scores.movement_by_kind[kind][f"{label}->{said}"] += 1
    for n in batch.notes:  # pairs left undecided: both cut off by the image border
        if n.startswith("contact ") and n.endswith(NOT_DENIED):
            gs, go = (ids.get(x) for x in n[len("contact "):].split(":")[0].split())
            if gs is not None and go is not None and gs != go:
                touching = w.truly_touching(gs, go, true_contacts)
                scores.contact["undecided_touching" if touching else "undecided_apart"] += 1
    if any("too few tracked" in n for n in batch.notes):
        scores.movement["unanswered"] += 1
    return batch, gt


def _learn_ids(p: Perception, frame) -> None:
    """Show ``frame`` until new objects are confirmed (``track_min_hits``) and have ids."""
    for _ in range(p.config.track_min_hits):
        p.process(frame)


def _mug_ids(p: Perception) -> list[str]:
    return [t.object_id for t in p.tracker.tracks
            if t.class_name == "Mug" and t.object_id and t.unseen == 0]


def _scene(seed: int, model, cfg: PerceptionConfig, scores: _Scores, views: int, rng) -> None:
    from services.sim import poses
    from services.sim.core import SimWorld
    from services.sim.scene import random_scene

    from .dataset import random_view

    scene = random_scene(seed)
    w = SimWorld(scene, render=True)
    w.settle(SETTLE_S)
    classes = tuple(model.classes)
    steps = round(FRAME_DT / w.timestep)
    default_pose = scene.robot.cameras[0].pose

    def positions():
        return {i: np.asarray(w.object_pose(i).position) for i in w.object_ids}

    # 1. static views: masks and contacts (one fresh Perception per view: no motion across cuts)
    for k in range(views):
        pose = default_pose if k == 0 else random_view(rng, w, scene, default_pose)
        w.apply(Action("v", "move_camera", pose=pose))
        p = Perception(model, cfg, w.robot_description())
        p.set_queries(QuerySet(0, (Query("objects", ""),)))
        f0, _ = w.render("head_cam")
        _learn_ids(p, f0)
        _frame(w, p, scores, classes,
               lambda p: [Query("contact", m) for m in _mug_ids(p)], "static", positions())

    # 1b. the agent's own looks: a goal looks at one object, then at another from 0.45-0.55 m
    # (from the side facing the robot or keeping the elevation it came from). Live, the wall
    # behind a hook seen so had been floor and a hook's plate a mug, never in the views above.
    focus = [o.id for o in scene.objects if o.cls in ("Mug", "Hook", "Table")]
    for k in range(views // 2 if len(focus) >= 2 else 0):
        first, then = rng.choice(focus, 2, replace=False)
        w.apply(Action("v", "look_at", str(first), params=(("distance", float(rng.uniform(0.45, 0.8))),)))
        params = (("distance", float(rng.uniform(0.45, 0.55))),) + ((("bearing", 0.0),) if k % 2 else ())
        if not w.apply(Action("v", "look_at", str(then), params=params)).ok:
            continue
        p = Perception(model, cfg, w.robot_description())
        p.set_queries(QuerySet(0, (Query("objects", ""),)))
        _learn_ids(p, w.render("head_cam")[0])
        _frame(w, p, scores, classes,
               lambda p: [Query("contact", m) for m in _mug_ids(p)], "goal_looks", positions())

    # 2. camera moves, the world is still: everything must read still and not moving down
    p = Perception(model, cfg, w.robot_description())
    w.apply(Action("v", "move_camera", pose=default_pose))
    p.set_queries(QuerySet(0, (Query("objects", ""),)))
    _learn_ids(p, w.render("head_cam")[0])
    eye0 = np.asarray(default_pose.position)
    target = eye0 + poses.to_matrix(default_pose)[:3, 2] * 1.2
    for k in range(1, 6):
        prev = positions()
        w.step(steps)
        eye = eye0 + np.array([0.0, 0.02 * k, 0.01 * k])  # 0.2 m/s sideways
        w.apply(Action("v", "move_camera", pose=poses.look_at(eye, target)))
        _frame(w, p, scores, classes,
               lambda p: [Query("relative_movement", m, "") for m in _mug_ids(p)[:2]],
               "camera_moves", prev)

    # 3. a mug on the floor or table is carried towards the table / wall, then dropped
    movable = [o for o in scene.objects if o.cls == "Mug"
               and abs(o.pose.position[2]) < 0.8 and not w.held_object]
    if not movable:
        return
    mug = movable[-1].id
    if not w.apply(Action("pick", "pick", object_id=mug)).ok:
        return
    start = np.asarray(w.object_pose(mug).position)
    lift = Pose(tuple(start + [0.0, 0.0, 0.35]), w.object_pose(mug).orientation)
    w.apply(Action("carry", "carry", pose=lift, params=(("speed", 0.3),)))
    while w.busy:
        w.step(steps)
    w.apply(Action("v", "look_at", object_id=mug))
    p = Perception(model, cfg, w.robot_description())
    p.set_queries(QuerySet(0, (Query("objects", ""),)))
    _learn_ids(p, w.render("head_cam")[0])
    for direction, kind in ((np.array([0.25, 0.0, 0.0]), "carry_x+"), (np.array([-0.25, 0.0, 0.0]), "carry_x-")):
        here = np.asarray(w.object_pose(mug).position)
        goal = Pose(tuple(here + direction), w.object_pose(mug).orientation)
        if not w.apply(Action("carry", "carry", pose=goal, params=(("speed", 0.25),))).ok:
            continue
        while w.busy:
            prev = positions()
            w.step(steps)
            _frame(w, p, scores, classes,
                   lambda p: [Query("relative_movement", m, "") for m in _mug_ids(p)], kind, prev)
    # drop it: released mid-air, it falls to the floor or table
    w.apply(Action("release", "release"))
    drop_steps = max(1, steps // 3)
    for _ in range(6):
        prev = positions()
        w.step(drop_steps)
        _frame(w, p, scores, classes,
               lambda p: [Query("relative_movement", m, "floor") for m in _mug_ids(p)],
               "drop", prev, drop_steps * w.timestep)


def _identity_tour(w, model, cfg: PerceptionConfig, scores: _Scores, rng) -> None:
    """Look at every mug and hook in turn, twice; score the ids perception gave them."""
    targets = [i for i in w.object_ids if w.object_class(i) in TOUR_CLASSES]
    p = Perception(model, cfg, w.robot_description())
    p.set_queries(QuerySet(0, (Query("objects", ""),)))
    seen: list[dict[str, set[str]]] = [defaultdict(set), defaultdict(set)]  # sim id -> ids
    owners: dict[str, set[str]] = defaultdict(set)  # perception id -> sim ids
    reported: set[str] = set()  # every Mug / Hook id perception reported
    for rnd in range(2):
        for t in rng.permutation(targets):
            dist = float(rng.uniform(0.5, 0.9))
            if not w.apply(Action("v", "look_at", str(t), params=(("distance", dist),))).ok:
                continue
            for _ in range(TOUR_FRAMES_PER_STOP):
                w.step(round(FRAME_DT / w.timestep))
                frame, gt = w.render("head_cam")
                out = p.process(frame)
                if out is None:
                    continue
                objs = [m for m in out[1].objects if m.class_name in TOUR_CLASSES]
                reported.update(m.object_id for m in objs)
                cls = {m.object_id: m.class_name for m in objs}
                for pid, sid in _match_ids(objs, gt).items():
                    if w.object_class(sid) == cls[pid]:
                        seen[rnd][sid].add(pid)
                        owners[pid].add(sid)
    # (.get: indexing the defaultdicts here would enter every object as seen in both rounds)
    all_ids = {sid: seen[0].get(sid, set()) | seen[1].get(sid, set())
               for sid in set(seen[0]) | set(seen[1])}
    for sid, pids in all_ids.items():
        for key in ("", w.object_class(sid) + "_"):
            scores.identity[key + "objects"] += 1
            scores.identity[key + "ids"] += len(pids)
            if sid in seen[0] and sid in seen[1]:
                scores.identity[key + "revisited"] += 1
                scores.identity[key + "kept"] += bool(seen[0][sid] & seen[1][sid])
    scores.identity["swaps"] += sum(len(v) > 1 for v in owners.values())
    scores.identity["spurious"] += len(reported - set(owners))  # never on a sim mug / hook


def run(out_path: str, *, scenes: int = 3, views: int = 6, model_root: str = "var/models",
        first_seed: int = HELD_OUT_FIRST_SEED, threads: int = 2, identity: bool = True,
        **config) -> dict:
    import torch

    torch.set_num_threads(threads)
    model, manifest, skipped = load_latest(model_root)
    cfg = PerceptionConfig(**config)
    scores = _Scores(tuple(model.classes))
    rng = np.random.default_rng(first_seed)
    t0 = time.time()
    for i in range(scenes):
        _scene(first_seed + i, model, cfg, scores, views, rng)
    if identity:
        from services.sim.core import SimWorld
        from services.sim.scene import random_scene

        for i in range(scenes):
            w = SimWorld(random_scene(first_seed + i), render=True)
            w.settle(SETTLE_S)
            _identity_tour(w, model, cfg, scores, rng)
    result = {
        "bench": "perception",
        "model_version": manifest.version,
        "model_classes": list(manifest.classes),
        "model_val_iou": manifest.metrics.get("val_iou"),
        "scenes": scenes,
        "seeds": [first_seed + i for i in range(scenes)],
        "resolution": list(manifest.input_size),
        "threads": threads,
        **scores.summary(cfg.contact_distance_m),
        "frames": len(scores.stages.get("total", [])),
        "wall_s": round(time.time() - t0, 1),
        "skipped_models": skipped,
    }
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps(result, indent=2))
    os.replace(tmp, out)
    return result


if __name__ == "__main__":
    import sys

    print(json.dumps(run(sys.argv[1] if len(sys.argv) > 1 else "perception.json"), indent=2))

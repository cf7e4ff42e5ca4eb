"""`hang bench labels --out labels.json`: how much of an exemplar's part label is the handle.

The part head learns from the labels the agent makes itself (``labels.part_label``), so their
quality bounds what it can learn. On random hook scenes (new seeds) the camera looks at mugs
that hang on hooks, perception (the newest whole-object model, no part heads needed) answers
the contacts of the mugs it sees, and each Mug-Hook contact becomes a label as the part
learner makes it: load-bearing contact, grown, and - the variant ``cut`` - cut to the
protrusion; each also without what looks like the hook (``_unlike_supporter``). Each label
is scored against the simulation's true handle pixels of the mug it lies on (evaluation only): precision (share of label pixels on the handle), handle pixels
covered, and views with no label. Label pixels off the handle are split by what truly lies
there: the same mug's body (``on_body_px``), a hook the whole-object network gave to the mug
(``on_hook_px``), or anything else (``elsewhere_px``).
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np

from hanging.files import write_json_atomic
from hanging.schema import Action, Query, QuerySet


def _score() -> dict:
    return {"views": 0, "labelled": 0, "label_px": 0, "on_handle_px": 0, "handle_px": 0,
            "on_body_px": 0, "on_hook_px": 0, "elsewhere_px": 0}


def _summary(acc: dict) -> dict:
    return {**acc, "precision": round(acc["on_handle_px"] / acc["label_px"], 4) if acc["label_px"] else None,
            "handle_covered": round(acc["on_handle_px"] / acc["handle_px"], 4) if acc["handle_px"] else None}


def run(out_path: str, model_root: str = "var/models", scenes: int = 12, views: int = 8,
        first_seed: int = 720_000, elevation: float | None = None) -> dict:
    """``elevation`` (degrees above the mug's level, sim ``look_at``): every view from that
    high; None: from wherever the head's height puts it (at least 10 degrees up)."""
    from services.perception.config import PerceptionConfig
    from services.perception.core import Perception
    from services.perception.model_store import load_latest
    from services.sim.core import SimWorld
    from services.sim.scene import random_scene

    from .config import PartLearningConfig
    from .labels import part_label

    model = load_latest(model_root)[0]
    model = replace(model, parts=(), classes=model.net_classes)  # whole objects only
    base = PartLearningConfig()
    variants = {"grown": replace(base, label_to_protrusion=False, label_unlike_supporter=False),
                "cut": replace(base, label_to_protrusion=True, label_unlike_supporter=False),
                "grown_unlike_supporter": replace(base, label_to_protrusion=False, label_unlike_supporter=True),
                "cut_unlike_supporter": replace(base, label_to_protrusion=True, label_unlike_supporter=True)}
    acc = {k: _score() for k in variants}
    rng = np.random.default_rng(first_seed)
    config = PerceptionConfig(track_min_hits=1)  # each view is scored on its own
    scenes_with_hung = 0
    for seed in range(first_seed, first_seed + scenes):
        world = SimWorld(random_scene(seed), render=True)
        world.settle(0.5)
        ids = world.object_ids
        hooks = [i for i in ids if world.object_class(i) == "Hook"]
        hung = [i for i in ids if world.object_class(i) == "Mug" and any(world.is_hooked(i, h) for h in hooks)]
        if not hung:
            continue
        scenes_with_hung += 1
        perception = Perception(model, config, world.robot_description())
        for k in range(views):
            target = hung[int(rng.integers(len(hung)))]
            params = (("distance", float(rng.uniform(0.45, 0.9))), ("azimuth", float(rng.uniform(-50, 50))))
            if elevation is not None:
                params += (("elevation", float(elevation)),)
            world.apply(Action(f"v{k}", "look_at", target, params=params))
            world.step(5)
            # one frame to name the mugs, the next to ask for their contacts
            perception.set_queries(QuerySet(2 * k + 1, (Query("objects", ""),)))
            seen = perception.process(world.render()[0])
            mugs = [m.object_id for m in seen[1].objects if m.class_name == "Mug"] if seen else []
            perception.set_queries(QuerySet(2 * k + 2, tuple(Query("contact", m, "") for m in mugs)))
            world.step(1)
            frame, gt = world.render()
            answered = perception.process(frame)
            if answered is None:
                continue
            objects = {m.object_id: m for m in answered[1].objects}
            for c in answered[1].contacts:
                pair = {objects[i].class_name: (objects[i], m) for i, m in
                        ((c.subject, c.subject_mask), (c.object, c.object_mask)) if i in objects}
                if set(pair) != {"Mug", "Hook"}:
                    continue
                (mug, contact), (hook, _) = pair["Mug"], pair["Hook"]
                under = gt.instance[mug.mask]
                under = under[under > 0]
                if not under.size:
                    continue
                idx = int(np.bincount(under).argmax())
                # a "mug" that is mostly something else (a piece of hook) has no handle or body
                is_mug = gt.object_classes[idx - 1] == "Mug"
                handle = (gt.instance == idx) & (gt.part > 0) & is_mug
                body = (gt.instance == idx) & (gt.part == 0) & is_mug
                hook_ids = [i + 1 for i, c in enumerate(gt.object_classes) if c == "Hook"]
                on_hook = np.isin(gt.instance, hook_ids)
                for name, cfg in variants.items():
                    label, _why = part_label(frame, contact, mug.mask, hook.mask, cfg)
                    a = acc[name]
                    a["views"] += 1
                    a["handle_px"] += int(handle.sum())
                    if label is not None:
                        a["labelled"] += 1
                        a["label_px"] += int(label.sum())
                        a["on_handle_px"] += int((label & handle).sum())
                        a["on_body_px"] += int((label & body).sum())
                        a["on_hook_px"] += int((label & on_hook).sum())
                        a["elsewhere_px"] += int((label & ~handle & ~body & ~on_hook).sum())
        close = getattr(world, "close", None)
        if close is not None:
            close()
    result = {"benchmark": "labels", "model_version": model.version,
              "scene_seeds": [first_seed, first_seed + scenes - 1], "scenes_with_hanging_mugs": scenes_with_hung,
              "views_per_scene": views, "elevation_deg": elevation, **{k: _summary(v) for k, v in acc.items()},
              "cpu_count": os.cpu_count()}
    write_json_atomic(out_path, result)
    return result

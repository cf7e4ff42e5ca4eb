"""Perception bus adapter: frames (latest-only) and query sets in; triples and masks out.

The newest complete model under ``model_root`` is loaded at start; a ModelAnnouncement from
part learning swaps in a new version live. A corrupt or half-written model is refused with a
clear error and the previous one stays in service.
"""

from __future__ import annotations

from hanging import keys
from hanging.bus import Runtime
from hanging.schema import Frame, ModelAnnouncement, QuerySet, RobotDescription

from .config import PerceptionConfig
from .core import FrameError, Perception
from .model_store import ModelStoreError, load_latest, load_model


class PerceptionNode:
    def __init__(self, rt: Runtime, cfg: PerceptionConfig):
        self.rt, self.cfg = rt, cfg
        if cfg.threads > 0:
            import torch
            torch.set_num_threads(cfg.threads)
        self.core: Perception | None = None
        self.robot: RobotDescription | None = None  # the robot's own shape (self filter)
        self.model_version = 0
        try:
            model, manifest, skipped = load_latest(cfg.model_root)
            for problem in skipped:
                rt.log.error("skipped a model version: %s", problem)
            self.core = self._new_core(model)
            self.model_version = manifest.version
            rt.log.info("serving model v%d (%s)", manifest.version, ", ".join(manifest.classes))
        except ModelStoreError as exc:
            rt.log.error("%s - run `hang train perception`; answering nothing until a model "
                         "is announced", exc)
        self.triples = rt.publisher(keys.triples(rt.robot))
        self.masks = rt.publisher(keys.masks(rt.robot))
        self.pending_queries = QuerySet(0)
        rt.subscribe(keys.queries(rt.robot), QuerySet, self.on_queries)
        rt.subscribe(keys.models(rt.robot), ModelAnnouncement, self.on_model)
        rt.subscribe(keys.robot_description(rt.robot), RobotDescription, self.on_robot)
        rt.subscribe(keys.frames(rt.robot, cfg.camera), Frame, self.on_frame, latest_only=True)
        rt.counters.extra.update(model_version=self.model_version, bad_frames=0, answered=0)

    def _new_core(self, model) -> Perception:
        core = Perception(model.at_precision(self.cfg.precision), self.cfg)
        if self.robot is not None:
            core.set_robot(self.robot)
        return core

    def on_robot(self, robot: RobotDescription, _env) -> None:
        self.robot = robot
        if self.core is not None:
            self.core.set_robot(robot)

    def on_queries(self, qs: QuerySet, _env) -> None:
        self.pending_queries = qs
        if self.core is not None:
            self.core.set_queries(qs)

    def on_model(self, ann: ModelAnnouncement, _env) -> None:
        if ann.version <= self.model_version:
            return
        try:
            model, manifest = load_model(ann.path)
        except ModelStoreError as exc:
            self.rt.counters.last_error = f"model v{ann.version} refused: {exc}"[:300]
            self.rt.log.error("refused model v%d, keeping v%d: %s", ann.version,
                              self.model_version, exc)
            return
        if self.core is None:
            self.core = self._new_core(model)
            self.core.set_queries(self.pending_queries)
        else:
            self.core.swap_model(model.at_precision(self.cfg.precision))
        self.model_version = manifest.version
        self.rt.counters.extra["model_version"] = manifest.version
        self.rt.log.info("now serving model v%d (%s)", manifest.version, ", ".join(manifest.classes))

    def on_frame(self, frame: Frame, _env) -> None:
        if self.core is None:
            return
        try:
            answer = self.core.process(frame)
        except FrameError as exc:
            self.rt.counters.extra["bad_frames"] += 1
            self.rt.counters.last_error = f"bad frame {frame.frame_id}: {exc}"[:300]
            return
        if answer is None:  # no queries: nothing computed, nothing published
            return
        batch, masks = answer
        self.triples.put(batch)
        self.masks.put(masks)
        self.rt.counters.extra["answered"] += 1
        self.rt.counters.extra["labels_reused"] = self.core.labels_reused
        self.rt.counters.extra["contacts_reused"] = self.core.contacts_reused
        self.rt.counters.extra["network_regions"] = self.core.network_runs["region"]
        for stage, seconds in self.core.stage_s.items():
            self.rt.counters.extra[f"ms_{stage}"] = round(seconds * 1000, 2)

"""Part-learning bus adapter: watch beliefs, masks and frames; store exemplars; retrain; announce.

Training runs in a process of its own (training_process.py), watched from a thread of this
one; it reports Progress on the bus, writes the new model version atomically, then announces
it; perception switches.

The announcement of the newest learned model is repeated every ``announce_s`` (a latched
message): one put can be lost while the router restarts, and a service killed between saving
a model and announcing it restarts to find the model on disk and no one told. Perception
ignores versions it serves already.
"""

from __future__ import annotations

import threading
import time

from hanging import keys
from hanging.bus import Runtime
from hanging.schema import BeliefState, ConceptEvent, Frame, MaskSet, ModelAnnouncement, Progress

from .config import PartLearningConfig
from .core import PartLearner
from .store import ExemplarStore
from .training_process import TrainJob, train_in_process


class PartLearningNode:
    def __init__(self, rt: Runtime, cfg: PartLearningConfig):
        self.rt, self.cfg = rt, cfg
        self.store = ExemplarStore(cfg.store_dir, dedup_bits=cfg.dedup_bits,
                                   same_view_m=cfg.same_view_m, same_view_deg=cfg.same_view_deg)
        if self.store.recovered:
            rt.log.warning("recovered the exemplar store: removed %d half-written files",
                           self.store.recovered)
        self.core = PartLearner(self.store, cfg)
        self.latest: ModelAnnouncement | None = None  # what is announced, again and again
        self._resume_trained()
        self.training: threading.Thread | None = None
        self.progress = rt.publisher(keys.progress(rt.robot, "part_learning"))
        self.models = rt.publisher(keys.models(rt.robot))
        if cfg.announce_s > 0:
            rt.every(cfg.announce_s, self._announce, name="model-announce")
        rt.subscribe(keys.concepts(rt.robot), ConceptEvent, lambda ev, _e: self.core.on_concept(ev))
        rt.subscribe(keys.beliefs(rt.robot), BeliefState, lambda b, _e: self.core.on_beliefs(b))
        rt.subscribe(keys.frames(rt.robot, cfg.camera), Frame,
                     lambda f, _e: self.core.on_frame(f), max_queue=cfg.frame_memory)
        rt.subscribe(keys.masks(rt.robot), MaskSet, self.on_masks)
        rt.every(1.0, self.maybe_train, name="train-trigger")
        self._logged: tuple = ()
        rt.every(10.0, self._log_collection, name="collection-log")
        self._count()

    def _resume_trained(self) -> None:
        """After a restart: the concepts the newest model holds are trained, and that model
        is the one to announce."""
        from services.perception.model_store import ModelStoreError, load_latest, version_dir
        try:
            _model, manifest, _ = load_latest(self.cfg.model_root)
        except ModelStoreError:
            return
        learned = [c for c, _s, _h, _d, _p in self.store.known_concepts() if c in manifest.classes]
        for concept in learned:
            self.core.mark_trained(concept, int(manifest.metrics.get("exemplars", 0)),
                                   int(manifest.metrics.get("situations", 0)))
        if learned:
            path = str(version_dir(self.cfg.model_root, manifest.version).resolve())
            self.latest = announcement(manifest.version, path, manifest.classes, manifest.metrics)

    def _announce(self) -> None:
        if self.latest is not None:
            self.models.put(self.latest)

    def _count(self) -> None:
        self.rt.counters.extra.update(exemplars=self.store.count(), concepts=len(self.core.concepts),
                                      **{f"skipped_{k}": v for k, v in self.core.skipped.items()})

    def _log_collection(self) -> None:
        """Every 10 s, if anything changed: what was stored and why other views were not."""
        now = (self.store.count(), tuple(sorted(self.core.skipped.items())))
        if now != self._logged and self.core.concepts:
            self._logged = now
            why = ", ".join(f"{k} {v}" for k, v in now[1]) or "none"
            self.rt.log.info("exemplars %s; views not stored: %s",
                             ", ".join(f"{c} {n}" for c, n in self.store.concepts().items()) or "none", why)
        self._count()

    def on_masks(self, masks: MaskSet, _env) -> None:
        new = self.core.on_masks(masks)
        if new:
            for ev in self.core.concepts.values():
                self.progress.put(Progress(f"collect:{ev.concept}", self.store.count(ev.concept),
                                           self.cfg.min_exemplars, f"exemplar {new[-1]} stored"))
        self._count()

    def maybe_train(self) -> None:
        if self.training is not None and self.training.is_alive():
            return
        due = self.core.due_for_training(time.monotonic())
        if due:
            ev = due[0]
            self.core.mark_trained(ev.concept, self.store.count(ev.concept),
                                   self.store.situations(ev.concept))
            self.training = threading.Thread(target=self._train, args=(ev,), daemon=True,
                                             name=f"train:{ev.concept}")
            self.training.start()

    def _train(self, ev: ConceptEvent) -> None:
        task = f"train:{ev.concept}"
        t0 = time.time()
        total = self.cfg.finetune_steps
        self.rt.log.info("training %s on %d exemplars (%d steps, at most %.0f s) in a process of "
                         "its own", ev.concept, self.store.count(ev.concept), total,
                         self.cfg.finetune_budget_s)

        last = [0]  # the step reported before: on a time budget the schedule may skip some

        def on_step(step, loss):
            if step // 10 > last[0] // 10 or step == total:
                self.progress.put(Progress(task, step, total, f"loss {loss:.3f}",
                                           (("loss", float(loss)),)))
            if step // 100 > last[0] // 100:
                self.rt.log.info("training %s: step %d/%d, loss %.3f, %.0f s", ev.concept,
                                 step, total, loss, time.time() - t0)
            last[0] = step

        job = TrainJob(str(self.cfg.store_dir), str(self.cfg.model_root), ev.concept,
                       ev.supportee_class, self.cfg.least_exemplars, total,
                       threads=self.cfg.train_threads, budget_s=self.cfg.finetune_budget_s,
                       nice=self.cfg.train_nice)
        result = train_in_process(job, on_step)
        if result.too_few:
            self.rt.log.warning("not training: %s", result.error)
        elif result.killed and self.rt.stop_event.wait(2.0):
            # the service's stop signal reached the training process too (the supervisor
            # signals the process group), perhaps a moment before it reached the service
            self.rt.log.info("training %s stopped with the service; the store is intact and a "
                             "restart trains anew from it", ev.concept)
        elif not result.ok:  # a failed training must not kill the service
            self.rt.counters.last_error = f"{task}: {result.error}"[:300]
            self.rt.log.error("training %s failed: %s", ev.concept, result.error)
        else:
            metrics = result.metrics
            self.latest = announcement(result.version, result.path, result.classes, metrics)
            self._announce()
            self.progress.put(Progress(task, total, total, f"model v{result.version} live"))
            self.rt.log.info("trained %s: model v%d %s", ev.concept, result.version, metrics["val_part"])

    def close(self) -> None:
        self.store.close()


def announcement(version: int, path: str, classes, metrics: dict) -> ModelAnnouncement:
    """The announcement of a trained model: where it is, its classes, two training metrics."""
    return ModelAnnouncement(version, path, tuple(classes),
                             (("part_iou", float(metrics.get("val_part", {}).get("iou") or 0.0)),
                              ("train_seconds", float(metrics.get("train_seconds") or 0.0))))

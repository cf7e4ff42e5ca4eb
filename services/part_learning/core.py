"""Part-learning core (pure): collect exemplars of functional-part concepts, decide retraining.

Inputs are what the agent itself believes and perceives: ConceptEvents and BeliefStates from
the reasoner, Frames from the camera, MaskSets (object and contact masks) from perception. An
exemplar is stored when a Support situation of a known concept's class pair holds and
perception reported the contact between its supportee and supporter in that frame.
"""

from __future__ import annotations

from collections import Counter, OrderedDict
from dataclasses import dataclass

import numpy as np

from hanging.schema import BeliefState, ConceptEvent, Frame, MaskSet, Pose
from services.perception.geometry import quat_wxyz_to_matrix
from services.perception.tracker import touches_border

from .config import PartLearningConfig
from .labels import part_label
from .store import Exemplar, ExemplarStore


@dataclass(frozen=True, slots=True)
class Support:
    situation_id: str
    supportee: str
    supporter: str


def supports_in(beliefs: BeliefState) -> list[Support]:
    out = []
    for s in beliefs.situations:
        if s.schema != "Support":
            continue
        roles = dict(s.roles)
        if "Supportee" in roles and "Supporter" in roles:
            out.append(Support(s.situation_id, roles["Supportee"], roles["Supporter"]))
    return out


def movers_in(beliefs: BeliefState) -> set[str]:
    """What the beliefs say is moving: the Mover of each Movement or Transportation."""
    return {who for s in beliefs.situations if s.schema in ("Movement", "Transportation")
            for role, who in s.roles if role == "Mover"}


def distinct_views(poses: list[Pose], apart_m: float, apart_deg: float) -> int:
    """How many of the camera ``poses`` are views of their own: greedily, a pose counts when
    it is at least ``apart_m`` from, or looks at least ``apart_deg`` away from (optical axis,
    OpenCV camera z), every pose counted before it."""
    kept: list[tuple[np.ndarray, np.ndarray]] = []
    cos_apart = np.cos(np.radians(apart_deg))
    for pose in poses:
        at = np.asarray(pose.position, float)
        axis = quat_wxyz_to_matrix(pose.orientation)[:, 2]
        if any(np.linalg.norm(at - a) < apart_m and float(axis @ z) > cos_apart for a, z in kept):
            continue
        kept.append((at, axis))
    return len(kept)


class PartLearner:
    def __init__(self, store: ExemplarStore, cfg: PartLearningConfig = PartLearningConfig()):
        self.store, self.cfg = store, cfg
        self.concepts: dict[tuple[str, str], ConceptEvent] = {}
        self.supports: list[Support] = []
        self.movers: set[str] = set()
        # support situation -> frame stamp since when it has held with its supportee still and
        # free of any holder (config ``settle_s``)
        self._settled_since: dict[str, float] = {}
        self.frames: OrderedDict[int, Frame] = OrderedDict()
        # concept -> (exemplar count, situations) at the last training (situations 0: unknown)
        self.trained_at: dict[str, tuple[int, int]] = {}
        self._count_since: dict[str, tuple[int, float]] = {}  # concept -> (count, since when)
        # why supports seen in a frame gave no exemplar (a user sees it in status and the log):
        # not_in_view, no_concept, store_full, unsettled (moving, held or just formed),
        # cut_off (the supportee runs off the picture),
        # no_contact_mask, no_load_bearing (contact with no supporter below it),
        # part_too_small, duplicate (near-identical view already stored)
        self.skipped: Counter[str] = Counter()
        for name, c, h, definition, path in store.known_concepts():  # resume after a restart
            self.concepts[(c, h)] = ConceptEvent(name, c, h, definition, store.count(name), path)

    def on_concept(self, ev: ConceptEvent) -> None:
        if (ev.supportee_class, ev.supporter_class) not in self.concepts:
            self.store.save_concept(ev.concept, ev.supportee_class, ev.supporter_class,
                                    ev.definition, ev.ontology_path)
        self.concepts[(ev.supportee_class, ev.supporter_class)] = ev

    def on_beliefs(self, beliefs: BeliefState) -> None:
        self.supports = supports_in(beliefs)
        self.movers = movers_in(beliefs)
        held = {s.situation_id for s in self.supports}
        self._settled_since = {k: v for k, v in self._settled_since.items() if k in held}

    def on_frame(self, frame: Frame) -> None:
        self.frames[frame.frame_id] = frame
        while len(self.frames) > self.cfg.frame_memory:
            self.frames.popitem(last=False)

    def on_masks(self, masks: MaskSet) -> list[int]:
        """Store the exemplars this MaskSet shows; return their ids."""
        frame = self.frames.get(masks.frame_id)
        if frame is None or not self.concepts or not self.supports:
            return []
        objects = {m.object_id: m for m in masks.objects}
        stored = []
        for sup in self.supports:
            e, r = objects.get(sup.supportee), objects.get(sup.supporter)
            if e is None or r is None:
                self.skipped["not_in_view"] += 1
                continue
            concept = self.concepts.get((e.class_name, r.class_name))
            if concept is None:
                self.skipped["no_concept"] += 1
                continue
            if self.store.count(concept.concept) >= self.cfg.max_exemplars_per_concept:
                self.skipped["store_full"] += 1
                continue
            if not self._settled(sup, masks, objects):
                self.skipped["unsettled"] += 1
                continue
            if self.cfg.whole_in_view and touches_border(e.mask):
                self.skipped["cut_off"] += 1
                continue
            contact = None
            for c in masks.contacts:
                if (c.subject, c.object) == (sup.supportee, sup.supporter):
                    contact = c.subject_mask
                elif (c.object, c.subject) == (sup.supportee, sup.supporter):
                    contact = c.object_mask
            if contact is None or not contact.any():
                self.skipped["no_contact_mask"] += 1
                continue
            if self.store.duplicate(concept.concept, sup.supportee, frame.rgb, e.mask,
                                    frame.camera_pose, sup.supporter):
                self.skipped["duplicate"] += 1
                continue
            part, why_not = part_label(frame, contact, e.mask, r.mask, self.cfg)
            if part is None:
                self.skipped[why_not] += 1
                continue
            ex = Exemplar(concept.concept, sup.supportee, sup.supporter, sup.situation_id,
                          frame.frame_id, frame.stamp, frame.rgb, frame.depth, e.mask, contact, part,
                          frame.camera_pose)
            new_id = self.store.add(ex)
            if new_id is None:
                self.skipped["duplicate"] += 1
            else:
                stored.append(new_id)
        return stored

    def _settled(self, sup: Support, masks: MaskSet, objects: dict) -> bool:
        """Whether ``sup`` has held for ``settle_s`` with its supportee neither moving nor
        touching a holder (config ``holder_classes``) in any frame since."""
        held = any(sup.supportee in (c.subject, c.object) and any(
            getattr(objects.get(other), "class_name", None) in self.cfg.holder_classes
            for other in (c.subject, c.object)) for c in masks.contacts)
        if held or sup.supportee in self.movers:
            self._settled_since.pop(sup.situation_id, None)
            return False
        since = self._settled_since.setdefault(sup.situation_id, masks.stamp)
        return masks.stamp - since >= self.cfg.settle_s

    def due_for_training(self, now: float) -> list[ConceptEvent]:
        """Concepts with enough exemplars, from enough situations and camera views, that have not been trained
        on this many yet; or, for a first training, with ``quiet_min_exemplars`` (from any
        number of situations) and none new for ``quiet_s`` seconds (``now``: a monotonic
        clock): collection has settled short of the target, and waiting longer would only
        wait for views that are not coming."""
        due = []
        for ev in self.concepts.values():
            if self.cfg.train_concepts and ev.concept not in self.cfg.train_concepts:
                continue
            n = self.store.count(ev.concept)
            if self._count_since.get(ev.concept, (None,))[0] != n:
                self._count_since[ev.concept] = (n, now)
            last = self.trained_at.get(ev.concept)
            if last is None:
                ready = (self.store.situations(ev.concept) >= self.cfg.min_situations
                         and self._views(ev.concept) >= self.cfg.min_views)
            else:
                ready = n > last[0] and (n >= last[0] * self.cfg.retrain_growth
                                         or self._more_situations(ev.concept, last[1]))
            if n >= self.cfg.min_exemplars and ready:
                due.append(ev)
            elif last is None and self.cfg.quiet_s > 0 and n >= self.cfg.quiet_min_exemplars \
                    and now - self._count_since[ev.concept][1] >= self.cfg.quiet_s:
                due.append(ev)
        return due

    def _views(self, concept: str) -> int:
        if self.cfg.min_views <= 1:
            return self.cfg.min_views  # (no need to read the poses)
        return distinct_views(self.store.camera_poses(concept), self.cfg.view_apart_m,
                              self.cfg.view_apart_deg)

    def _more_situations(self, concept: str, trained_on: int) -> bool:
        """Whether the concept's exemplars come from ``retrain_situation_growth`` times the
        situations its last training had (unknown, 0: no)."""
        growth = self.cfg.retrain_situation_growth
        return growth > 0 and trained_on > 0 and self.store.situations(concept) >= trained_on * growth

    def mark_trained(self, concept: str, count: int, situations: int = 0) -> None:
        """The concept was trained on ``count`` exemplars from ``situations`` situations."""
        self.trained_at[concept] = (count, situations)

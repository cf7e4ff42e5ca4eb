"""What the demo watches on the bus: beliefs, goals, concepts, models, progress, pictures.

Everything here is the agent's own output, except the ground-truth frames, which are read on
the simulation's separate ``gt`` key space for evaluation and never reach the agent.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, OrderedDict, deque
from dataclasses import dataclass, field

import numpy as np

from hanging import keys
from hanging.bus import Runtime
from hanging.ids import whole_of
from hanging.schema import (BeliefState, ConceptEvent, Frame, GoalStatus, GroundTruthFrame,
                            MaskSet, ModelAnnouncement, ObjectMask, Progress, ServiceStatus,
                            TripleBatch)
from services.part_learning.bench import add_part_score, new_part_score, part_summary
from services.perception.parts import outline_on_frame_edge


@dataclass
class BeliefChange:
    t: float
    iteration: int
    change: str  # "+" or "-"
    situation: str
    schema: str


@dataclass
class Observer:
    rt: Runtime
    keep_frames: int = 40
    beliefs: BeliefState | None = None
    changes: list[BeliefChange] = field(default_factory=list)
    goals: dict[str, GoalStatus] = field(default_factory=dict)
    concepts: list[ConceptEvent] = field(default_factory=list)
    models: list[ModelAnnouncement] = field(default_factory=list)
    progress: dict[str, Progress] = field(default_factory=dict)
    batches: int = 0
    batch_times: list[float] = field(default_factory=list)
    frames: OrderedDict = field(default_factory=OrderedDict)  # frame_id -> Frame
    masks: OrderedDict = field(default_factory=OrderedDict)  # frame_id -> MaskSet
    triples: OrderedDict = field(default_factory=OrderedDict)  # frame_id -> TripleBatch
    gt: OrderedDict = field(default_factory=OrderedDict)  # frame_id -> GroundTruthFrame
    statuses: dict[str, ServiceStatus] = field(default_factory=dict)
    classes: dict[str, str] = field(default_factory=dict)  # every perceived object -> class
    last_seen: dict[str, tuple[float, int]] = field(default_factory=dict)  # id -> (when, pixels)
    sightings: dict[str, deque] = field(default_factory=dict)  # id -> recent (when, pixels)
    positions: dict[str, tuple] = field(default_factory=dict)  # id -> last reported world xyz
    on_change: object = None  # callable(BeliefChange) for live display
    recorder: object = None  # recorder.RunRecorder: the run's Rerun recording, written live
    # Part recognition is scored on every frame perception answers once ``part_concept`` is
    # set (the scenario sets it when the retrained model is live), against the simulation's
    # handle pixels; "on hook" is the simulation's word too (``GroundTruthFrame.hooked``).
    part_concept: str = ""
    part_acc: dict = field(default_factory=lambda: {k: new_part_score() for k in ("on_hook", "off_hook")})
    # the same for mugs the frame's edge does not cut off (FULL_VIEW_EDGE_MAX)
    part_acc_full_view: dict = field(default_factory=lambda: {k: new_part_score() for k in ("on_hook", "off_hook")})
    part_frames: int = 0
    part_views: list = field(default_factory=list)  # one record per scored mug view (part_views.jsonl)
    # evaluation only: the simulation object each perceived object overlapped most in most of
    # its last SIM_VOTES sightings (a mug out of view at the end of a goal is still scored;
    # "cannot match" lost 5 trials). A vote, not the last sighting: live (full97) a hanging
    # mug last seen as a sliver on its hook was scored as the hook, and a set-down that
    # worked as failed.
    sim_of: dict[str, str] = field(default_factory=dict)
    sim_votes: dict[str, deque] = field(default_factory=dict)  # id -> (sim id, same class)
    # evaluation only: each simulation mug/hook/table, how often it was in view and under
    # which perceived ids (``sim_views``): an object lost live shows as frames seen as none
    sim_seen: dict[str, dict] = field(default_factory=dict)
    # every answered frame's and reasoning iteration's cost: "perception.network" -> [(when, ms)]
    stage_times: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    cond: threading.Condition = field(default_factory=threading.Condition)

    def start(self) -> None:
        r, rob = self.rt, self.rt.robot
        r.subscribe(keys.beliefs(rob), BeliefState, self._on_beliefs)
        r.subscribe(keys.goal_status(rob), GoalStatus, self._on(lambda m: self.goals.__setitem__(m.goal_id, m)))
        r.subscribe(keys.concepts(rob), ConceptEvent, self._on(self._on_concept))
        r.subscribe(keys.models(rob), ModelAnnouncement, self._on(self._on_model))
        r.subscribe(keys.progress(rob, "part_learning"), Progress,
                    self._on(lambda m: self.progress.__setitem__(m.task, m)))
        r.subscribe(keys.frames(rob), Frame, self._on(lambda m: self._keep(self.frames, m.frame_id, m)),
                    max_queue=8)
        r.subscribe(keys.masks(rob), MaskSet, self._on(self._on_masks))
        r.subscribe(keys.triples(rob), TripleBatch, self._on(self._on_triples))
        r.subscribe(keys.ground_truth(rob), GroundTruthFrame,
                    self._on(lambda m: self._keep(self.gt, m.frame_id, m)), max_queue=8)
        r.subscribe(keys.status_pattern(rob), ServiceStatus,
                    self._on(lambda m: self.statuses.__setitem__(f"{m.service}/{m.instance}", m)))

    # concepts and models are announced again and again (latched): each is kept once
    def _on_concept(self, ev: ConceptEvent) -> None:
        if all(c.concept != ev.concept for c in self.concepts):
            self.concepts.append(ev)

    def _on_model(self, ann: ModelAnnouncement) -> None:
        if all(m.version != ann.version for m in self.models):
            self.models.append(ann)

    def _on(self, fn):
        def handler(msg, _env):
            with self.cond:
                fn(msg)
                self.cond.notify_all()
        return handler

    def _keep(self, store: OrderedDict, key: int, value) -> None:
        store[key] = value
        while len(store) > self.keep_frames:
            store.popitem(last=False)

    def latest_truth(self) -> GroundTruthFrame | None:
        """The newest ground-truth frame (evaluation only); the store grows on another thread."""
        for _ in range(3):
            try:
                return next(reversed(self.gt.values()), None)
            except RuntimeError:  # changed while read
                continue
        return None

    def _on_masks(self, ms: MaskSet) -> None:
        self._keep(self.masks, ms.frame_id, ms)
        frame = self.frames.get(ms.frame_id)
        if self.recorder is not None and frame is not None:
            self.recorder.frame(frame, ms, self.triples.get(ms.frame_id))
        gt = self.gt.get(ms.frame_id)
        if gt is not None:
            for m in ms.objects:
                if m.class_name in SCORED_CLASSES:
                    sim, same = sim_object(m, gt)
                    if sim:
                        votes = self.sim_votes.setdefault(m.object_id, deque(maxlen=SIM_VOTES))
                        votes.append((sim, same))
                        self.sim_of[m.object_id] = most_voted(votes)
        if gt is not None:
            count_sim_views(self.sim_seen, ms, gt)
        if self.part_concept and gt is not None:
            self.part_views.extend(score_parts(self.part_acc, ms, gt, self.part_concept,
                                               None if frame is None else frame.camera_pose,
                                               self.part_acc_full_view))
            self.part_frames += 1
        now = time.monotonic()
        for m in ms.objects:
            self.classes[m.object_id] = m.class_name
            self.last_seen[m.object_id] = (now, int(m.mask.sum()))
            self.sightings.setdefault(m.object_id, deque(maxlen=600)).append(self.last_seen[m.object_id])
            if m.position is not None:
                self.positions[m.object_id] = m.position

    def scene_reset(self) -> None:
        """Evaluation only: forget which simulation object each perceived one was. A reset
        moves the loose objects, and a track id can come back on another mug (live, full164:
        the id of a mug set down on the table in one trial was asked to hang in the next,
        where another mug now stood; its votes from before the reset scored the mug it hung
        as the one left standing)."""
        with self.cond:
            self.sim_votes.clear()
            self.sim_of.clear()

    def part_scores(self) -> dict:
        return {**{k: part_summary(a) for k, a in self.part_acc.items()},
                "in_full_view": {k: part_summary(a) for k, a in self.part_acc_full_view.items()},
                "frames_scored": self.part_frames}

    def _on_triples(self, batch: TripleBatch) -> None:
        self.batches += 1
        self.batch_times.append(time.monotonic())
        self._keep(self.triples, batch.frame_id, batch)
        self._record_stages("perception", batch.stage_ms)
        if self.recorder is not None:
            self.recorder.triples(batch)

    def _record_stages(self, service: str, stage_ms) -> None:
        now = time.monotonic()
        for name, ms in stage_ms:
            self.stage_times.setdefault(f"{service}.{name}", []).append((now, float(ms)))

    def _on_beliefs(self, b: BeliefState, _env) -> None:
        with self.cond:
            old = {s.situation_id: s for s in self.beliefs.situations} if self.beliefs else {}
            new = {s.situation_id: s for s in b.situations}
            now = time.monotonic()
            for sid in new.keys() - old.keys():
                self._change(BeliefChange(now, b.iteration, "+", sid, new[sid].schema))
            for sid in old.keys() - new.keys():
                self._change(BeliefChange(now, b.iteration, "-", sid, old[sid].schema))
            self.beliefs = b
            self._record_stages("reasoning", b.stage_ms)
            self.cond.notify_all()

    def _change(self, c: BeliefChange) -> None:
        self.changes.append(c)
        if self.recorder is not None:
            self.recorder.change(c.iteration, f"{c.change}{c.schema} {c.situation}")
        if self.on_change is not None:
            self.on_change(c)

    # --- queries the scenario asks --------------------------------------------------------
    def wait(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self.cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cond.wait(min(left, 0.5))
        return True

    def situations(self, schema: str) -> list[dict[str, str]]:
        if self.beliefs is None:
            return []
        return [dict(s.roles) for s in self.beliefs.situations if s.schema == schema]

    def supports(self) -> list[tuple[str, str]]:
        return [(r.get("Supportee", ""), r.get("Supporter", "")) for r in self.situations("Support")]

    def recent_supports(self, window_s: float = 20.0) -> list[tuple[str, str]]:
        """Supports believed now or within the last ``window_s`` (beliefs can flicker)."""
        return self.recent_pairs("Support", window_s)

    def recent_pairs(self, schema: str, window_s: float = 20.0) -> list[tuple[str, str]]:
        """The two participants of each situation of ``schema`` (Support: supportee then
        supporter; Contact: as the reasoner orders them) believed now or within ``window_s``."""
        now = time.monotonic()
        term = schema.lower() + "("
        current = {s.situation_id for s in self.beliefs.situations} if self.beliefs else set()
        ended = {c.situation for c in self.changes if c.change == "-" and now - c.t <= window_s}
        out = set()
        for sid in current | ended:
            if sid.startswith(term) and sid.endswith(")") and sid.count(",") == 1:
                a, _, b = sid[len(term):-1].partition(",")
                out.add((a, b))
        return sorted(out)

    def latest_objects(self) -> dict[str, str]:
        """Object id -> class, of every object perception has reported so far."""
        return dict(self.classes)

    def seen_lately(self, class_name: str, window_s: float = 10.0) -> list[str]:
        """Objects of a class reported within ``window_s``, the most clearly seen first: by
        frames seen times median size in them (a track id the agent saw once, long ago, or a
        gripper that looked like a hook in a few frames, is no object to act on)."""
        now = time.monotonic()
        ranked = []
        with self.cond:  # the bus thread adds sightings meanwhile (one run ended so)
            for o, seen in self.sightings.items():
                if self.classes.get(o) != class_name:
                    continue
                px = [p for t, p in seen if now - t <= window_s]
                if px:
                    ranked.append((-len(px) * sorted(px)[len(px) // 2], o))
        return [o for _score, o in sorted(ranked)]

    def hz_between(self, start: float, end: float) -> float:
        """Perception answers per second between two monotonic times."""
        n = sum(1 for t in self.batch_times if start <= t <= end)
        return n / (end - start) if end > start else 0.0

    def stage_summary(self, start: float = float("-inf"), end: float = float("inf")) -> dict:
        """p50 / p99 ms per stage over the frames (iterations) between two monotonic times;
        a stage a frame skipped (no contact asked, no part model yet) is not counted as 0."""
        out = {}
        for stage, samples in sorted(self.stage_times.items()):
            ms = [v for t, v in list(samples) if start <= t <= end]
            if ms:
                out[stage] = {"p50_ms": round(float(np.percentile(ms, 50)), 2),
                              "p99_ms": round(float(np.percentile(ms, 99)), 2), "n": len(ms)}
        return out

    def loop_hz(self, window_s: float | None = None) -> float:
        """Perception answers per second from the first to the last answer within the last
        ``window_s`` (None: of the whole run)."""
        now = time.monotonic()
        recent = [t for t in self.batch_times if window_s is None or now - t <= window_s]
        if len(recent) < 2:
            return 0.0
        return (len(recent) - 1) / (recent[-1] - recent[0])


SCORED_CLASSES = ("Mug", "Hook", "Table")


SIM_VOTES = 10  # recent sightings of a perceived object that vote for the simulation object it is


def sim_object(m: ObjectMask, gt: GroundTruthFrame) -> tuple[str, bool]:
    """Evaluation only: the simulation object a perceived mask overlaps most (of its own
    class if any: a mug in the gripper's hand lies behind the gripper), and whether it is
    of that class."""
    counts = np.bincount(gt.instance[m.mask].ravel(), minlength=len(gt.object_ids) + 1)
    counts[0] = 0
    same = np.array([False] + [c == m.class_name for c in gt.object_classes], bool)
    of_class = bool((counts * same).any())
    if of_class:
        counts = counts * same
    return (gt.object_ids[int(counts.argmax()) - 1], of_class) if counts.any() else ("", False)


def most_voted(votes) -> str:
    """The simulation object named most often, among votes of the perceived class if any."""
    pool = [sim for sim, same in votes if same] or [sim for sim, _ in votes]
    return Counter(reversed(pool)).most_common(1)[0][0]  # a tie: the latest


# A perceived mug at most this share of whose outline is the frame's edge is in full view:
# perception's own bar for checking a part by the body's shape (perception config
# part_sure_when_cut_by_frame). Live, nearly all false part pixels on hanging mugs were on
# mugs cut off by the frame (full216: 45 of 50.5 thousand)
FULL_VIEW_EDGE_MAX = 0.2
SIM_VIEW_MIN_PX = 150  # a simulation object this large in a frame should be perceived
SIM_VIEW_COVER = 0.2  # a perceived mask on this share of its pixels sees it


def count_sim_views(seen: dict, ms: MaskSet, gt: GroundTruthFrame) -> None:
    """Evaluation only: for each simulation mug, hook and table in view (``SIM_VIEW_MIN_PX``),
    count the frame, and the perceived ids whose masks cover ``SIM_VIEW_COVER`` of it (or
    ``"(none)"``): a diagnosis of objects the agent loses, or sees as something else."""
    n = len(gt.object_ids) + 1
    counts = np.bincount(gt.instance.ravel(), minlength=n)
    # each mask's pixels per simulation object: cheaper than a full-frame test per pair
    over = {m.object_id: np.bincount(gt.instance[m.mask].ravel(), minlength=n) for m in ms.objects}
    for k, (sim, cls) in enumerate(zip(gt.object_ids, gt.object_classes), start=1):
        if cls not in SCORED_CLASSES or counts[k] < SIM_VIEW_MIN_PX:
            continue
        entry = seen.setdefault(sim, {"class": cls, "frames": 0, "seen_as": {}})
        entry["frames"] += 1
        by = [oid for oid, c in over.items() if c[k] >= SIM_VIEW_COVER * counts[k]]
        for oid in by or ["(none)"]:
            entry["seen_as"][oid] = entry["seen_as"].get(oid, 0) + 1


def score_parts(acc: dict, ms: MaskSet, gt: GroundTruthFrame, concept: str,
                camera_pose=None, acc_full_view: dict | None = None) -> list[dict]:
    """Add one frame's predicted part pixels of each perceived mug against the true handle
    pixels of the simulation mug it overlaps most (evaluation only). Returns one record per
    mug view: where the pixels went (``false_on``: the predicted pixels off the true handle,
    by what they lie on), the true mug's height and tilt (a standing mug, one in the
    gripper's hand and one lying down score differently), the share of the perceived mug's
    outline that is the frame's edge (``edge_share``: a mug the frame cuts off, whose part
    perception checks less; parts.outline_on_frame_edge) and, given ``camera_pose``, where
    the camera stood (``camera``: position and wxyz orientation, to look from there again).
    ``acc_full_view``, if given, also gets the views of mugs in full view (``FULL_VIEW_EDGE_MAX``)."""
    parts = {whole_of(m.object_id, concept): m for m in ms.objects if m.class_name == concept}
    views = []
    for whole in (m for m in ms.objects if m.class_name == "Mug"):
        inst = gt.instance[whole.mask]
        if inst.size == 0:
            continue
        sim_index = int(np.bincount(inst).argmax())
        if sim_index == 0:
            continue
        true_handle = (gt.instance == sim_index) & (gt.part > 0)
        key = "on_hook" if gt.object_ids[sim_index - 1] in gt.hooked else "off_hook"
        pred = parts[whole.object_id].mask if whole.object_id in parts else np.zeros_like(true_handle)
        add_part_score(acc[key], pred, true_handle)
        edge_share = outline_on_frame_edge(whole.mask)
        if acc_full_view is not None and edge_share <= FULL_VIEW_EDGE_MAX:
            add_part_score(acc_full_view[key], pred, true_handle)
        pose = gt.object_poses[sim_index - 1]
        views.append({"frame": ms.frame_id, "stamp": round(ms.stamp, 3), "mug": gt.object_ids[sim_index - 1],
                      "perceived": whole.object_id, "where": key, "mug_px": int(whole.mask.sum()),
                      "part_px": int(pred.sum()), "on_handle_px": int((pred & true_handle).sum()),
                      "handle_px": int(true_handle.sum()), "z_m": round(float(pose.position[2]), 3),
                      "tilt_deg": round(_tilt_deg(pose), 1),
                      "edge_share": round(edge_share, 3),
                      "false_on": _false_on(pred & ~true_handle, gt, sim_index)})
        if camera_pose is not None:
            views[-1]["camera"] = [round(float(v), 4) for v in (*camera_pose.position, *camera_pose.orientation)]
    return views


def _false_on(false_px: np.ndarray, gt: GroundTruthFrame, own: int) -> dict[str, int]:
    """Predicted part pixels off the true handle, by what they lie on: the mug's own body,
    another simulation object (by id) or the background (evaluation records only)."""
    counts = np.bincount(gt.instance[false_px].ravel(), minlength=len(gt.object_ids) + 1)
    names = ["background", *gt.object_ids]
    return {("own body" if k == own else names[k]): int(n) for k, n in enumerate(counts) if n}


def _tilt_deg(pose) -> float:
    """Angle between the object's up axis and the world's (evaluation records only)."""
    _w, x, y, _z = pose.orientation
    return float(np.degrees(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0))))

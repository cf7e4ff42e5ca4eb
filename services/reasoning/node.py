"""Reasoning bus adapter: triples in, beliefs/queries/decisions out.

One iteration per TripleBatch from perception; when perception is silent (no queries yet, or
nothing to answer) an idle tick runs an iteration with no observations, so the agent always
re-asks what it needs. Decisions (simulation actions, pose-solver requests) are carried out by a
worker thread, so a slow action never stalls the perception-action loop; their replies come
back into the core between iterations.

Each learned concept is announced again every LATCH_S, and so is a finished goal's last
status for LATCH_GOALS_S (latched messages): part learning may be restarting, or the router,
when a concept is created, and a concept it never hears of is one it never collects exemplars
for; a goal's end that no one heard leaves whoever gave it waiting.
"""

from __future__ import annotations

import queue
import re
import threading
import time
from collections import OrderedDict
from dataclasses import replace

from hanging import keys
from hanging.bus import RequestError, Runtime
from hanging.schema import (Action, ActionResult, BeliefState, ConceptEvent, Goal, GoalStatus,
                            MaskSet, RobotDescription, SolveReply, SolveRequest, TripleBatch, WhyQuery,
                            WhyReply)

from .concepts import manchester_definition
from .config import ReasoningConfig
from .core import Reasoner
from .goal_journal import GoalJournal
from .ontology_store import OntologyStore

IDLE_TICK_S = 0.2
_CONCEPT = re.compile(r"^([A-Z][a-z0-9]*)SuppBy([A-Z][A-Za-z0-9]*)$")
IDLE_AFTER_S = 0.5
LATCH_S = 2.0
LATCH_GOALS_S = 30.0
KEEP_POSITIONS = 512  # where-seen entries the node keeps (every track id is new: bounded)


class ReasoningNode:
    def __init__(self, rt: Runtime, cfg: ReasoningConfig):
        self.rt, self.cfg = rt, cfg
        self.core = Reasoner(cfg)
        self.ontology = OntologyStore(cfg.grown_ontology_dir, cfg.ontology_path or None)
        learned = learned_concepts(self.ontology)
        if learned:  # a restart keeps what was learned: it is in the grown ontology
            self.core.restore_concepts(learned)
            rt.log.info("restored concepts %s from %s", ", ".join(learned.values()),
                        self.ontology.latest())
        grown = str(self.ontology.latest().resolve())
        # what is announced again and again: every concept learned, as when it was created
        self.learned: dict[str, ConceptEvent] = {
            name: ConceptEvent(name, c, h, manchester_definition(c, h), ontology_path=grown)
            for (c, h), name in learned.items()}
        self.journal = GoalJournal(cfg.goal_journal or None)
        for goal in self.journal.load():  # accepted before a restart and not finished
            try:
                self.core.add_goal(goal)
                rt.log.info("goal %s taken up again after a restart", goal.goal_id)
            except ValueError as exc:
                rt.log.warning("journalled goal %s dropped: %s", goal.goal_id, exc)
        self.last_batch_at = 0.0
        # where objects were last seen, most recent last; kept for objects the core has
        # forgotten too (a hook out of view for a minute is still where it was: a demo goal
        # to hang on it failed "hook_1 has not been seen with depth"), up to KEEP_POSITIONS
        self.positions: OrderedDict[str, tuple[float, float, float]] = OrderedDict()
        self.core.positions = self.positions
        self.last_belief = BeliefState(0, 0.0)
        self.last_goals: dict[str, GoalStatus] = {}
        self.finished_at: dict[str, float] = {}  # goal id -> when (monotonic) it ended
        self.queries = rt.publisher(keys.queries(rt.robot))
        self.beliefs = rt.publisher(keys.beliefs(rt.robot))
        self.goal_status = rt.publisher(keys.goal_status(rt.robot))
        self.concepts = rt.publisher(keys.concepts(rt.robot))
        self.decisions: queue.Queue = queue.Queue()
        rt.subscribe(keys.masks(rt.robot), MaskSet, self.on_masks)
        rt.subscribe(keys.triples(rt.robot), TripleBatch, self.on_batch)
        # proprioception: whether the gripper is closed (an open one holds nothing up)
        rt.subscribe(keys.robot_description(rt.robot), RobotDescription,
                     lambda robot, _env: self.core.on_robot(robot))
        rt.queryable(keys.goals(rt.robot), Goal, self.on_goal)
        rt.queryable(keys.beliefs(rt.robot), None, lambda _r, _e: self.last_belief)
        rt.queryable(keys.why(rt.robot), WhyQuery,
                     lambda q, _e: WhyReply(self.core.explain(q.text), self.core.iteration))
        rt.every(IDLE_TICK_S, self.idle_tick, name="idle")
        rt.every(LATCH_S, self._announce_again, name="latched")
        threading.Thread(target=self._carry_out, daemon=True, name="decisions").start()

    # --- inputs ---------------------------------------------------------------------------
    def on_masks(self, masks: MaskSet, _env) -> None:
        for m in masks.objects:
            try:
                self.core.register_objects({m.object_id: m.class_name})
            except ValueError as exc:  # an unknown class: counted, the others still register
                self.rt.counters.extra["rejected"] = self.rt.counters.extra.get("rejected", 0) + 1
                self.rt.counters.last_error = str(exc)[:300]
        for m in masks.objects:
            if m.position is not None:
                self.positions[m.object_id] = m.position
                self.positions.move_to_end(m.object_id)

    def grounded(self, action: Action) -> Action | str:
        """The action as the robot can carry it out: object ids are the agent's own names,
        so looking and grasping go to where the object was *seen*; carrying and releasing act
        on whatever the gripper holds. Returns a reason string if it cannot be grounded."""
        if action.kind in ("look_at", "pick") and action.object_id:
            pos = self.positions.get(action.object_id)
            if pos is None:
                return f"{action.object_id} has not been seen with depth"
            params = {**dict(action.params), "x": pos[0], "y": pos[1], "z": pos[2]}
            return replace(action, object_id="", params=tuple(params.items()))
        if action.kind in ("carry", "release", "place"):
            return replace(action, object_id="") if action.kind != "place" else action
        return action

    def on_goal(self, goal: Goal, _env) -> GoalStatus:
        self.core.add_goal(goal)  # a bad goal raises: the requester gets an error reply
        self._journal_goals()  # on disk before the requester hears "accepted"
        self.rt.log.info("goal %s: %s %s", goal.goal_id, goal.kind, " ".join(goal.args))
        return GoalStatus(goal.goal_id, "active", "accepted")

    def on_batch(self, batch: TripleBatch, _env) -> None:
        self.last_batch_at = time.monotonic()
        self.iterate(batch)

    def idle_tick(self) -> None:
        if time.monotonic() - self.last_batch_at >= IDLE_AFTER_S:
            self.iterate(TripleBatch(frame_id=0, stamp=0.0, iteration=self.core.iteration))

    def _announce_again(self) -> None:
        for ev in list(self.learned.values()):
            self.concepts.put(ev)
        now = time.monotonic()
        for gid, t in list(self.finished_at.items()):
            if now - t > LATCH_GOALS_S:
                del self.finished_at[gid]
            else:
                self.goal_status.put(self.last_goals[gid])

    # --- one iteration ----------------------------------------------------------------------
    def iterate(self, batch: TripleBatch) -> None:
        t0 = time.perf_counter()
        out = self.core.step(batch, time.time())
        step_ms = round((time.perf_counter() - t0) * 1000, 2)
        if self.core.rejected:
            self.rt.counters.extra["rejected"] = (self.rt.counters.extra.get("rejected", 0)
                                                  + len(self.core.rejected))
            self.rt.counters.last_error = self.core.rejected[-1][:300]
        self.rt.counters.extra["iteration"] = out.belief.iteration
        self.rt.counters.extra["objects"] = len(self.core.objects)
        while len(self.positions) > KEEP_POSITIONS:
            self.positions.popitem(last=False)
        self.queries.put(out.queries)
        self.last_belief = replace(out.belief, stage_ms=(("step", step_ms),))
        self.beliefs.put(self.last_belief)
        for ev in out.concepts:
            path = self.ontology.add_concept(ev.concept, ev.supportee_class, ev.supporter_class)
            self.rt.log.info("new concept %s (%s); ontology saved as %s", ev.concept,
                             ev.definition, path)
            self.learned[ev.concept] = replace(ev, ontology_path=str(path.resolve()))
            self.concepts.put(self.learned[ev.concept])
        for status in out.goals:
            if self.last_goals.get(status.goal_id) != status:
                self.last_goals[status.goal_id] = status
                self.goal_status.put(status)
                if status.state != "active":
                    self.finished_at[status.goal_id] = time.monotonic()
                self.rt.log.info("goal %s %s: %s", status.goal_id, status.state, status.detail)
        if out.goals:
            self._journal_goals()
        for decision in out.decisions:
            self.decisions.put(decision)
        if out.conflicts:
            self.rt.counters.extra["conflicts"] = self.rt.counters.extra.get("conflicts", 0) + len(out.conflicts)
        ms = (time.perf_counter() - t0) * 1000
        self.rt.counters.extra["ms_iteration"] = round(ms, 2)

    def _journal_goals(self) -> None:
        self.journal.save([run.goal for run in self.core.goals.runs.values() if run.state == "active"])

    # --- decisions --------------------------------------------------------------------------
    def _carry_out(self) -> None:
        while not self.rt.stop_event.is_set():
            try:
                decision = self.decisions.get(timeout=0.2)
            except queue.Empty:
                continue
            if isinstance(decision, Action):
                with self.rt.lock:
                    action = self.grounded(decision)
                if isinstance(action, str):
                    result = ActionResult(decision.action_id, False, action)
                else:
                    try:
                        result = self.rt.request(keys.sim_action(self.rt.robot), action,
                                                 ActionResult, timeout_s=30.0)
                    except RequestError as exc:
                        result = ActionResult(decision.action_id, False, str(exc))
                with self.rt.lock:
                    self.core.on_action_result(result)
            elif isinstance(decision, SolveRequest):
                try:
                    reply = self.rt.request(keys.solve(self.rt.robot), decision, SolveReply,
                                            timeout_s=decision.time_limit_s + 10.0)
                except RequestError as exc:
                    reply = SolveReply(decision.request_id, False, reason=str(exc))
                with self.rt.lock:
                    self.core.on_solve_reply(reply)


def learned_concepts(ontology: OntologyStore) -> dict[tuple[str, str], str]:
    """(supportee class, supporter class) -> concept, for every <C>SuppBy<H> class grown."""
    if ontology.latest() == ontology.shipped:
        return {}
    _world, onto = ontology.load()
    out = {}
    for cls in onto.classes():
        m = _CONCEPT.match(cls.name)
        if m:
            out[(m.group(1), m.group(2))] = cls.name
    return out

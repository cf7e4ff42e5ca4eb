"""Goals and decisions: a small explicit state machine per goal, driven by the belief state.

Why Python and not rules: a goal's progress depends on replies that arrive between perception
iterations (ActionResult, SolveReply) and on counting iterations; that is sequencing, not
inference. The machine only *reads* beliefs (Support holds? an expectation failed?) that the
rules derive, so the physics stays in ontology/rules/.

Phases of "hang" and "unhook" (both put an object onto a supporter):
    look --ActionResult ok--> solve --SolveReply ok--> pick --ok--> carry (each approach
    waypoint, then the target; the robot moves the object, so perception sees it move with
    the gripper: Transportation) --> release --ok--> retreat (the empty gripper back to its
    home pose, when the robot says where that is) --> verify
    verify --Support(e, r) believed--> succeeded
    verify: the first ``settle_iterations`` are not judged (a released mug drops onto the hook
    and swings); then an expectation failure seen ``BAD_STREAK`` iterations running, or no
    Support within ``verify_iterations``, sends the head to look from another side (a contact
    inside a handle can be hidden from one view: ``VERIFY_LOOK_DEG``) and verify again; after
    the last side, look again and re-solve from what is seen now (the object has moved, so old
    candidates no longer apply), up to ``max_attempts``. A placed object no longer in view
    is first searched for on the floor below where it was put (search --look ok-->
    searching): found there, the retry picks it up from the floor.

Poses from the solver are rigid transforms of what was seen (the agent does not know an
object's true pose), so carry actions say ``relative=1``: the simulation applies them to the
object's pose at the moment it was picked.

"learn_support" with no arguments explores: every movable object in view is asked about
(contact with anything, movement relative to the floor) for as long as the goal stands; its
status says which functional-part concepts have been learned.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from hanging.schema import Action, ActionResult, Goal, GoalStatus, Pose, PoseCandidate, Query, \
    SolveReply, SolveRequest
from services.reasoning.vocab import THE_FLOOR

GOAL_KINDS = ("check_support", "learn_support", "hang", "unhook", "look")
LOOK_PARAMS = ("distance", "azimuth", "bearing", "elevation")  # a look goal's numbers, in order
ACTIVE, SUCCEEDED, FAILED = "active", "succeeded", "failed"
# Solver input problems that another look can cure (pose_solver/geometry.py names them).
NOT_SEEN_PROBLEMS = ("not_in_view", "unknown_object", "unknown_supporter", "supporter_out_of_view",
                     "empty_mask")
# The picked object unseen this many iterations: look for it under a new id (``_rebind``).
REBIND_AFTER_ITERATIONS = 3
# Identity by place after a carry: the carried object is seen (median of its pixels) within
# PLACED_M of where the chosen pose put its origin (a mug's pixels' median lies a few cm from
# its origin); a fixed supporter within SAME_PLACE_M of where it was seen (a hook's seen
# position moves with the view by up to its arm's 12 cm; the shipped hooks are 30 cm apart)
PLACED_M = 0.10
SAME_PLACE_M = 0.15
# Iterations since a supported object was last reported for it to count as hanging there
# when a solve begins (the looks before a solve take a few seconds; 10 Hz).
SEEN_AT_SOLVE_ITERATIONS = 100
# After a look, wait until the object was seen this many iterations later (at most the timeout).
SIGHT_ITERATIONS, SIGHT_TIMEOUT_ITERATIONS = 3, 30
# The sides the head looks at an object from, one after another while its part is not seen
# (sim ``bearing``: 0 faces the robot's base). Absolute, so that the four looks see four
# sides: swings relative to the head would be relative to the supporter's view in between.
LOOK_SIDES_DEG = (0.0, 90.0, -90.0, 180.0)
# How high (sim ``elevation``, degrees) the head looks at a hook from before a hang: a handle
# rests on a hook's top, and the pose solver uses only surface seen facing up. From the head's
# usual height (13 degrees) the demo's coat-rack arm, sloping up 35 degrees towards it, showed
# its underside alone: no pose (live, 2 of 4 hang trials; offline the same look, and from 50
# degrees a pose that hung the mug).
SUPPORTER_LOOK_ELEVATION_DEG = 50.0
# Sides (sim ``bearing``) a placed object whose Support was not seen is looked at from (the
# contact may be hidden from the first view).
VERIFY_LOOK_DEG = (60.0, -60.0)
# Phases after the object was let go on its supporter, until the goal is judged (not while
# it is searched for: it fell, so what it was put on does not hold it).
AFTER_RELEASE = ("retreat", "retreating", "verify", "verify_look")
# A placed object lost from view may have fallen: the head looks at the floor below where it
# was put, from SEARCH_LOOK_M and SEARCH_LOOK_ELEVATION_DEG up (the floor at a wall's foot is
# hidden from a low view), and an object of its class new since the pick, seen within
# SEARCH_RADIUS_M (horizontally) of that point and FELL_M lower than it was put, is taken to
# be it: the retry picks it up from there. Live, a mug that fell off its hook was looked for
# where it had been put, not found, and the goal failed with "no mask for object 'mug_22'".
SEARCH_LOOK_M, SEARCH_LOOK_ELEVATION_DEG = 0.8, 50.0
SEARCH_RADIUS_M, FELL_M = 0.5, 0.15
SEARCH_ITERATIONS = 15  # how long perception is given to report it after the look
# Solver input problems another side's view of the object can cure: its part faced away, or
# too little of its body was seen to tell what of the part sticks out (a mug lying on the
# floor, seen once, fitted no axis and its rim, marked as the part, was put on a hook).
LOOK_AGAIN_PROBLEMS = ("part_not_found", "body_not_fitted")
# Iterations running that must show an expectation failure before verification believes it.
BAD_STREAK = 3


class UnknownGoalError(ValueError):
    """A goal kind the reasoner does not know, or wrong arguments for it."""


@dataclass(frozen=True, slots=True)
class BeliefView:
    """What goals read from one iteration's conclusions."""

    iteration: int
    supports: frozenset[tuple[str, str]]  # (supportee, supporter)
    failed_supports: dict[tuple[str, str], str]  # (supportee, supporter) -> reason
    no_contact: frozenset[tuple[str, str]]  # pairs perception saw apart this iteration
    moving_down: frozenset[str]
    concepts: dict[tuple[str, str], str]  # (supportee, supporter) -> concept of its part
    classes: dict[str, str]  # object id -> class
    concept_pairs: frozenset[tuple[str, str]] = frozenset()  # (supportee, supporter) classes
    movable: frozenset[str] = frozenset()  # objects of classes that forces can move
    reported_at: dict[str, int] = field(default_factory=dict)  # object id -> last iteration seen
    contacts: frozenset[frozenset[str]] = frozenset()  # pairs believed in contact
    now: float = 0.0  # seconds (the clock the node passes to Reasoner.step)
    positions: Mapping[str, tuple[float, float, float]] = field(default_factory=dict)  # where seen


@dataclass
class GoalRun:
    goal: Goal
    started: int
    state: str = ACTIVE
    phase: str = "start"
    detail: str = ""
    waiting_for: str = ""  # action_id or request_id of the reply this goal waits for
    candidates: list[PoseCandidate] = field(default_factory=list)
    attempt: int = 0
    phase_since: int = 0
    waypoints: list = field(default_factory=list)  # poses still to carry through
    until: float = 0.0  # a carry motion is under way until this time
    sides_tried: int = 0  # views from other sides taken because the part was not seen
    no_pose: str = ""  # why the last solve found no pose
    await_sight: str = ""  # after a look: the object that must be seen again before going on
    await_since: int = -1  # the iteration the wait began
    holding: bool = False  # the gripper holds the object (picked, not yet released)
    released_at: int = -1  # the iteration the object was last let go (-1: not yet)
    seen_as: str = ""  # the id perception gives the object since it was carried out of view
    # (old id, new id) each time the object got a new id, not yet passed to the reasoner
    renamed: list[tuple[str, str]] = field(default_factory=list)
    supporter_as: str = ""  # the id perception gives the supporter since the head moved
    known_at_look: frozenset[str] = frozenset()  # every object id known when the head moved
    known_at_pick: frozenset[str] = frozenset()  # every object id known when it was picked
    verify_looks: int = 0  # views from other sides taken while verifying
    bad_streak: int = 0  # iterations running with an expectation failure while verifying
    seen_at_solve: tuple[float, float, float] | None = None  # where the object was seen then
    placed_at: tuple[float, float, float] | None = None  # where the chosen pose puts that point
    # supportees believed supported then, and where they were seen
    supported_at_solve: dict[str, tuple[float, float, float] | None] = field(default_factory=dict)
    # where each object known at the pick was seen then
    positions_at_pick: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    putting_back: str = ""  # why the goal failed while the object was held: put it back first
    searched_in: int = -1  # the attempt whose lost object was searched for on the floor
    search_at: tuple[float, float, float] | None = None  # the floor point looked at then

    def status(self) -> GoalStatus:
        acted_on = self.seen_as or (self.goal.args[0] if self.goal.args else "")
        return GoalStatus(self.goal.goal_id, self.state, self.detail, acted_on)


def validate_goal(goal: Goal) -> None:
    if goal.kind not in GOAL_KINDS:
        raise UnknownGoalError(f"unknown goal kind {goal.kind!r}; known: {', '.join(GOAL_KINDS)}")
    need = 1 if goal.kind == "look" else 2
    if goal.kind == "learn_support" and not goal.args:
        return  # explore every movable object in view
    if goal.kind == "look" and 1 <= len(goal.args) <= 1 + len(LOOK_PARAMS):
        try:
            [float(a) for a in goal.args[1:] if a != ""]
        except ValueError:
            raise UnknownGoalError(f"look takes an object, then {', '.join(LOOK_PARAMS)} numbers "
                                   f"('' for one not given): {goal.args!r}") from None
        return
    if len(goal.args) != need:
        raise UnknownGoalError(f"goal {goal.kind!r} takes {need} argument(s), got {goal.args!r}")


class GoalMachine:
    """Runs every goal one step per reasoning iteration."""

    def __init__(self, verify_iterations: int, check_iterations: int, max_attempts: int = 3,
                 carry_s: float = 1.5, settle_iterations: int = 8, look_m: float = 0.45) -> None:
        self.verify_iterations = verify_iterations
        self.settle_iterations = settle_iterations
        self.check_iterations = check_iterations
        self.max_attempts = max_attempts
        self.carry_s = carry_s
        self.look_m = look_m  # ReasoningConfig.goal_look_m
        self.set_down_look_m = 0.8
        self.runs: dict[str, GoalRun] = {}
        # True after a pick that succeeded, False after a release; None: no goal has used it
        # (someone else may drive the gripper)
        self.gripper_closed: bool | None = None
        # Where the empty gripper goes after letting go (RobotDescription.home; None: it stays).
        # Left beside what it placed, the network read it as a mug touching the hook: goals
        # verified Support of the gripper and the next unhook picked it (live, 3 of 10 trials)
        self.gripper_home: Pose | None = None

    def on_proprioception(self, gripper_closed: bool) -> None:
        """The gripper's state as the robot senses it. Taken while none of our goals holds
        the object or waits for a pick or release: our own results are newer there (a report
        sent just before our release can arrive after its result). Before, the state was
        unknown until a goal's first release, so in the demo's first phase the network's
        misreadings of hook pieces as grippers were candidates for holding the mugs up:
        Support by the hooks ended and collection stalled at 8 exemplars (README)."""
        busy = any(r.state == ACTIVE and (r.holding or r.phase in ("pick", "release"))
                   for r in self.runs.values())
        if not busy:
            self.gripper_closed = gripper_closed

    def take_renamed(self) -> list[tuple[str, str]]:
        """(old id, new id) of every goal object that got a new id since the last call: the
        goal knows they are one thing (the robot held it, or it is where the robot put it), so
        the reasoner ends what it believed of the old id (``renamed`` in ontology/rules/)."""
        out = []
        for run in self.runs.values():
            out += run.renamed
            run.renamed = []
        return out

    def placed(self) -> list[tuple[str, str]]:
        """(object, supporter) for each goal that has let go of the object on the supporter
        and not yet judged it (the ids they have now): what the robot itself did, which the
        rules may use to tell which of several things touching the object holds it up
        (``placed_on``, ontology/rules/10_physics.lp), as they use the gripper it opened."""
        return [(run.seen_as or run.goal.args[0], run.supporter_as or run.goal.args[1])
                for run in self.runs.values()
                if run.state == ACTIVE and run.goal.kind in ("hang", "unhook")
                and run.phase in AFTER_RELEASE and not run.holding and not run.putting_back]

    def add(self, goal: Goal, iteration: int) -> None:
        validate_goal(goal)
        self.runs[goal.goal_id] = GoalRun(goal, started=iteration, phase_since=iteration)

    # --- replies between iterations -------------------------------------------------------
    def on_action_result(self, result: ActionResult) -> None:
        run = self._waiting(result.action_id)
        if run is None:
            return
        run.waiting_for = ""
        if not result.ok and run.phase == "retreat":  # the placing is done: judge it anyway
            run.phase, run.phase_since = "verify", -1
            run.detail = f"verify (the gripper stayed: {result.reason})"
            return
        if not result.ok:
            if run.phase == "carry" and run.holding and len(run.candidates) > 1:
                # e.g. out of the arm's reach: the next candidate, from the same grasp (its
                # poses are relative to where the object was picked, so they still apply)
                run.candidates.pop(0)
                run.waypoints = list(run.candidates[0].approach) + [run.candidates[0].pose]
                run.detail = f"carry refused ({result.reason}); next candidate"
                return
            if run.phase in ("carry", "release") and not run.holding and \
                    self._retry(run, f"{run.phase}: {result.reason}"):
                return
            if run.phase == "carry" and run.holding:
                # no candidate left to carry to (live: out of reach): do not walk off with
                # the mug - the next goal's pick found the gripper full. Carry it back to the
                # pose it was picked in (the identity, relative) and let go there; if even
                # that is refused, let go where it is.
                if not run.putting_back:
                    run.putting_back = f"carry failed: {result.reason}"
                    run.waypoints = [Pose()]
                else:
                    run.waypoints = []
                run.phase = "carry" if run.waypoints else "release"
                run.detail = f"{run.putting_back}; putting it back"
                return
            if run.phase in ("look", "look2") and self._look_from_another_side(run):
                return  # that side cannot be reached: try the next one
            if run.phase in ("look", "look2") and run.sides_tried and run.no_pose:
                # the sides were for finding a pose; say why there is none, not only that
                # the last side is out of reach
                self._finish(run, FAILED, f"pose solver found no pose: {run.no_pose} "
                                          f"(the next side is out of reach)")
                return
            if run.phase in ("verify_look", "search"):
                run.phase, run.phase_since = "verify", -1  # that side cannot be reached
                return
            self._finish(run, FAILED, f"{run.phase} failed: {result.reason}")
            return
        if run.phase in ("pick", "release"):
            run.holding = run.phase == "pick"
            self.gripper_closed = run.holding
        if run.phase == "release" and run.putting_back:
            self._finish(run, FAILED, f"{run.putting_back}; put back where it was picked")
            return
        if run.phase in ("look", "look2", "verify_look") and len(run.goal.args) >= 2:
            looked_at = run.supporter_as or run.goal.args[1] if run.phase == "look2" \
                else run.seen_as or run.goal.args[0]
            run.await_sight = looked_at
            run.await_since = -1
        if run.phase == "verify_look":
            run.phase, run.phase_since = "verify", -1  # judged afresh from the new view
            return
        if run.phase == "search":
            run.phase, run.phase_since = "searching", -1
            return
        if run.phase in ("carry", "retreat"):
            run.phase += "ing"  # the motion runs on; step() waits until ``until``
            return
        after_release = "verify" if self.gripper_home is None else "retreat"
        run.phase = {"look": "look2", "look2": "solve", "pick": "carry",
                     "release": after_release}.get(run.phase, run.phase)
        run.detail = f"{run.phase}"

    def on_solve_reply(self, reply: SolveReply) -> None:
        run = self._waiting(reply.request_id)
        if run is None:
            return
        run.waiting_for = ""
        if not reply.ok or not reply.candidates:
            # input problems come as failing_constraint "input", reason "<problem>: <detail>"
            problem = reply.reason.split(":", 1)[0] if reply.failing_constraint == "input" else ""
            run.no_pose = why_no_pose(reply)
            why_look = "body not seen enough" if problem == "body_not_fitted" else "part not seen"
            if problem in LOOK_AGAIN_PROBLEMS and self._look_from_another_side(run, why_look):
                return  # the handle may be on the far side: look again from elsewhere
            if reply.failing_constraint != "input" and self._look_from_another_side(run):
                # no pose fits what was seen: a part seen in part, or wrongly, from this side
                # (a rim marked as the handle) may be seen as it is from another
                run.detail = f"no pose ({reply.failing_constraint}); {run.detail}"
                return
            why = why_no_pose(reply)
            if problem in NOT_SEEN_PROBLEMS and self._retry(run, why):
                return  # not in the views the solver had: look at both again
            self._finish(run, FAILED, f"pose solver found no pose: {why}")
            return
        run.candidates = list(reply.candidates)
        best = run.candidates[0]
        run.waypoints = list(best.approach) + [best.pose]
        # candidate poses are rigid transforms of the object as seen: where it was seen, moved
        run.placed_at = transform_point(best.pose, run.seen_at_solve) if run.seen_at_solve else None
        run.phase = "pick"

    # --- one iteration -------------------------------------------------------------------
    def step(self, view: BeliefView) -> tuple[list[Query], list[Action | SolveRequest]]:
        queries: list[Query] = []
        decisions: list[Action | SolveRequest] = []
        for run in self.runs.values():
            if run.state != ACTIVE:
                continue
            g = run.goal
            if g.kind == "look":
                # look object [distance m] [azimuth deg] [bearing deg] [elevation deg]: move
                # the head for a closer/new view; with a bearing, from that side of the object,
                # with an elevation, from that high above it (sim look_at); '' skips one
                params = tuple((k, float(v)) for k, v in zip(LOOK_PARAMS, g.args[1:]) if v != "")
                queries.append(Query("objects", ""))
                decisions.append(Action(f"{g.goal_id}/look", "look_at", g.args[0], params=params))
                self._finish(run, SUCCEEDED, "looked")
                continue
            if g.kind == "learn_support" and not g.args:
                for o in sorted(view.movable):
                    queries += [Query("contact", o, ""), Query("relative_movement", o, "floor")]
                # Curiosity does not end: keep looking; say what has been learned so far.
                if view.concepts:
                    run.detail = "learned " + ", ".join(sorted(set(view.concepts.values())))
                continue
            e, r = g.args
            if g.kind in ("hang", "unhook"):
                r = run.supporter_as or r
                self._rebind(run, view, r)
                e = run.seen_as or e
            queries += [Query("contact", e, r), Query("relative_movement", e, "floor")]
            if g.kind in ("check_support", "learn_support"):
                self._step_check(run, view, e, r)
            else:
                decisions += self._step_place(run, view, e, r)
        return queries, decisions

    def active_objects(self) -> set[str]:
        """The objects active goals are about (a look goal's later arguments are numbers)."""
        return {a for run in self.runs.values() if run.state == ACTIVE
                for a in (run.goal.args[:1] if run.goal.kind == "look" else
                          run.goal.args + tuple(x for x in (run.seen_as, run.supporter_as) if x))}

    def statuses(self) -> tuple[GoalStatus, ...]:
        return tuple(run.status() for run in self.runs.values())

    # --- helpers -------------------------------------------------------------------------
    def _step_check(self, run: GoalRun, view: BeliefView, e: str, r: str) -> None:
        if run.goal.kind == "check_support":
            if (e, r) in view.supports:
                self._finish(run, SUCCEEDED, f"Support({e}, {r}) holds")
            elif (e, r) in view.failed_supports:
                self._finish(run, FAILED, f"Support({e}, {r}) failed: "
                             f"{view.failed_supports[(e, r)]}")
            elif (e, r) in view.no_contact:
                self._finish(run, FAILED, f"Support({e}, {r}) does not hold: not in contact")
            elif e in view.moving_down:
                self._finish(run, FAILED, f"Support({e}, {r}) does not hold: {e} moves down")
        elif (e, r) in view.concepts:
            self._finish(run, SUCCEEDED, f"learned {view.concepts[(e, r)]}")
        if run.state == ACTIVE and view.iteration - run.started >= self.check_iterations:
            self._finish(run, FAILED, f"no answer after {self.check_iterations} iterations")

    def _step_place(self, run: GoalRun, view: BeliefView, e: str, r: str) -> list:
        g = run.goal
        if run.waiting_for:
            return []
        if run.await_sight:
            # The head has moved; the solver works from what perception saw since. Go on once
            # the object was reported in frames after the move (or give up waiting).
            if run.await_since < 0:
                run.await_since = view.iteration
            self._rebind_after_look(run, view, e, r)
            seen = view.reported_at.get(run.await_sight, -1)
            if seen < run.await_since + SIGHT_ITERATIONS and \
                    view.iteration - run.await_since < SIGHT_TIMEOUT_ITERATIONS:
                return []
            run.await_sight = ""
        if run.phase in ("start", "look"):
            # close views, first of the object (its functional part), then of the supporter:
            # the solver merges what both views saw
            run.phase = "look"
            run.known_at_look = frozenset(view.classes)
            run.waiting_for = f"{g.goal_id}/look{run.attempt}_{run.sides_tried}"
            params = (("distance", self.look_m), ("bearing", LOOK_SIDES_DEG[run.sides_tried]))
            target, at = _look_target(run, view, e)
            return [Action(run.waiting_for, "look_at", target, params=at + params)]
        if run.phase == "look2":
            run.known_at_look = frozenset(view.classes)
            run.waiting_for = f"{g.goal_id}/look2_{run.attempt}"
            # from the side facing the base: "from where the head is" was, after a look at
            # the object's far side, behind the wall and out of reach
            # A place to set something down is looked at from farther: from 0.45 m a table
            # fills the picture past its edges and the solver found no free stable place on
            # the top it saw; from 0.8 m it did (offline, hook_wall.json, both mugs the
            # agent hung, looking where perception had seen the table, as live)
            if g.kind == "hang":
                params = (("distance", self.look_m), ("bearing", 0.0),
                          ("elevation", SUPPORTER_LOOK_ELEVATION_DEG))
            else:
                params = (("distance", self.set_down_look_m), ("bearing", 0.0))
            return [Action(run.waiting_for, "look_at", r, params=params)]
        if run.phase == "solve":
            run.waiting_for = f"{g.goal_id}/solve{run.attempt}"
            run.seen_at_solve = view.positions.get(e)
            # ... by things seen lately: the reasoner keeps believing a Support whose objects
            # it no longer sees (a mug carried off hung there; perception, which recognises
            # things by place, gives the next mug put there that mug's old id - live, the
            # goal's own mug hung and was never verified, its id taken for a mug already there)
            run.supported_at_solve = {
                x: view.positions.get(x) for x, y in view.supports
                if view.classes.get(y) == view.classes.get(r)
                and view.iteration - view.reported_at.get(x, -10 ** 9) <= SEEN_AT_SOLVE_ITERATIONS}
            # Solve for the functional part when its concept exists (paper section 5).
            pair = (view.classes.get(e, ""), view.classes.get(r, ""))
            mode = "part" if pair in view.concept_pairs else "whole"
            goal_word = "hang" if g.kind == "hang" else "set_down"
            return [SolveRequest(run.waiting_for, goal_word, e, r, mode=mode)]
        if run.phase == "pick":
            run.known_at_pick = frozenset(view.classes)
            run.positions_at_pick = {x: p for x in view.classes
                                     if (p := view.positions.get(x)) is not None}
            run.waiting_for = f"{g.goal_id}/pick{run.attempt}"
            return [Action(run.waiting_for, "pick", e)]
        if run.phase == "carrying":
            if view.now < run.until:
                return []
            run.phase = "carry" if run.waypoints else "release"
        if run.phase == "carry":
            pose = run.waypoints.pop(0)
            run.waiting_for = f"{g.goal_id}/carry{run.attempt}_{len(run.waypoints)}"
            run.until = view.now + self.carry_s + 0.3
            return [Action(run.waiting_for, "carry", e, pose=pose,
                           params=(("relative", 1.0), ("duration", self.carry_s)))]
        if run.phase == "release":
            run.waiting_for = f"{g.goal_id}/release{run.attempt}"
            run.phase_since = run.released_at = view.iteration
            return [Action(run.waiting_for, "release", e)]
        if run.phase == "retreat":
            run.waiting_for = f"{g.goal_id}/retreat{run.attempt}"
            run.until = view.now + self.carry_s + 0.3
            return [Action(run.waiting_for, "carry", pose=self.gripper_home,
                           params=(("duration", self.carry_s),))]
        if run.phase == "retreating":
            if view.now < run.until:
                return []
            run.phase, run.phase_since = "verify", -1
        if run.phase == "verify":
            return self._step_verify(run, view, e, r)
        if run.phase == "searching":
            self._step_search(run, view, e)
        return []

    def _step_verify(self, run: GoalRun, view: BeliefView, e: str, r: str) -> list:
        if run.phase_since < 0:
            run.phase_since, run.bad_streak = view.iteration, 0
        if (e, r) not in view.supports:
            r = self._rebind_supporter(run, view, e, r)
        if (e, r) not in view.supports:
            e, r = self._support_where_placed(run, view, e, r)
        # ... and the mug seen since the verifying began: a belief about a mug no longer in
        # view persists (live, full166: with the loop at 4 Hz the mug fell out of view after
        # the release and the Support believed while the gripper still held it was taken)
        if (e, r) in view.supports and view.reported_at.get(e, -1) >= run.phase_since:
            self._finish(run, SUCCEEDED, f"Support({e}, {r}) holds")
            return []
        waited = view.iteration - run.phase_since
        if waited < self.settle_iterations:
            return []
        bad = (e, r) in view.failed_supports or e in view.moving_down
        run.bad_streak = run.bad_streak + 1 if bad else 0
        if run.bad_streak < BAD_STREAK and waited < self.verify_iterations:
            return []
        why = view.failed_supports.get((e, r)) or (
            "moves down" if e in view.moving_down else f"support not seen ({_unseen_support(view, e, r)})")
        if _lost(view, e) and run.placed_at is not None and run.searched_in != run.attempt:
            return self._search(run, view)
        if run.bad_streak < BAD_STREAK and run.verify_looks < len(VERIFY_LOOK_DEG):
            # nothing contradicts Support, it is just not seen: the contact may be hidden
            angle = VERIFY_LOOK_DEG[run.verify_looks]
            run.verify_looks += 1
            run.phase = "verify_look"
            run.detail = f"verify: support not seen; looking from another side " \
                         f"({run.verify_looks}/{len(VERIFY_LOOK_DEG)})"
            run.waiting_for = f"{run.goal.goal_id}/verify_look{run.attempt}_{run.verify_looks}"
            target, at = _look_target(run, view, e)
            return [Action(run.waiting_for, "look_at", target,
                           params=at + (("distance", self.look_m), ("bearing", angle)))]
        if not self._retry(run, why):
            self._finish(run, FAILED, f"Support({e}, {r}) not achieved: {why}")
        return []

    def _search(self, run: GoalRun, view: BeliefView) -> list:
        """Look at the floor below where the lost object was put (it may have fallen)."""
        floor = view.positions.get(THE_FLOOR)
        x, y, z = run.placed_at
        run.search_at = (x, y, float(floor[2]) if floor is not None else z)
        run.searched_in, run.phase = run.attempt, "search"
        run.known_at_look = frozenset(view.classes)
        run.detail = "verify: not in view; looking for it on the floor below where it was put"
        run.waiting_for = f"{run.goal.goal_id}/search{run.attempt}"
        at = tuple(zip(("x", "y", "z"), run.search_at))
        return [Action(run.waiting_for, "look_at", "", params=at + (
            ("distance", SEARCH_LOOK_M), ("bearing", 0.0), ("elevation", SEARCH_LOOK_ELEVATION_DEG)))]

    def _step_search(self, run: GoalRun, view: BeliefView, e: str) -> None:
        """After the look at the floor: the object found there is the goal's object, picked
        up again by the retry; none found (in SEARCH_ITERATIONS), verification goes on."""
        if run.phase_since < 0:
            run.phase_since = view.iteration
        cls = view.classes.get(run.goal.args[0])
        # new since the pick, not since the look: a mug seen falling (live, full96: from the
        # hook's view, during the retreat) got its new id before the head turned to the floor
        known = run.known_at_pick or run.known_at_look
        candidates = set(_new_of_class(view, cls, known, run.phase_since))
        if view.reported_at.get(e, -1) >= run.phase_since:
            candidates.add(e)  # seen again under its own id
        sx, sy, _sz = run.search_at
        fell = sorted((math.hypot(p[0] - sx, p[1] - sy), x) for x in candidates
                      if (p := view.positions.get(x)) is not None
                      and math.hypot(p[0] - sx, p[1] - sy) <= SEARCH_RADIUS_M
                      and p[2] <= run.placed_at[2] - FELL_M)
        if fell:
            _see_as(run, fell[0][1])
            if not self._retry(run, f"{run.goal.args[0]} fell; found on the floor as {run.seen_as}"):
                self._finish(run, FAILED, f"{run.goal.args[0]} fell to the floor (seen as "
                                          f"{run.seen_as}); no attempt left")
        elif view.iteration - run.phase_since >= SEARCH_ITERATIONS:
            run.phase, run.phase_since = "verify", -1
            run.detail = "verify: not found on the floor below where it was put"

    def _retry(self, run: GoalRun, why: str) -> bool:
        """Look again and re-solve from the object's new position (old poses are stale)."""
        if run.attempt + 1 >= self.max_attempts:
            return False
        run.attempt += 1
        # from the first side again: the last side tried may be one the head cannot reach
        run.phase, run.waypoints, run.verify_looks, run.sides_tried = "look", [], 0, 0
        run.detail = f"attempt {run.attempt} failed ({why}); looking again"
        return True

    @staticmethod
    def _rebind(run: GoalRun, view: BeliefView, supporter: str) -> None:
        """The object the robot holds is the one it picked, whatever perception now calls it.

        Carried out of view (the head looks at the hook while the mug comes from the table),
        the object comes back under a new track id. Once the picked id has not been reported
        for a few iterations, the one new object of its class, first seen after the pick and
        in contact with the gripper or the supporter, is taken to be it."""
        if run.phase not in ("carry", "carrying", "release", "retreat", "retreating", "verify",
                             "verify_look") or \
                not run.known_at_pick:
            return
        current = run.seen_as or run.goal.args[0]
        if view.reported_at.get(current, -1) >= view.iteration - REBIND_AFTER_ITERATIONS:
            return
        holders = {o for o, c in view.classes.items() if c.lower() == "gripper"} | {supporter}
        holders |= set(_new_of_class(view, view.classes.get(run.goal.args[1]), run.known_at_pick,
                                     view.iteration - REBIND_AFTER_ITERATIONS))  # it, renamed too
        new = [x for x in _new_of_class(view, view.classes.get(run.goal.args[0]), run.known_at_pick,
                                        view.iteration - REBIND_AFTER_ITERATIONS)
               if x != current and any(frozenset((x, h)) in view.contacts for h in holders)]
        if not new:
            # ... or an old id that has come to where the robot put it: perception knows
            # things by place, and the carried mug can take the id of a track left there or
            # passed on the way (live: a mug hung on hook_4 came back as the mug that had hung
            # on hook_1 30 cm away; no Support was believed, as placed_on named the old id)
            new = [x for x, c in view.classes.items()
                   if c == view.classes.get(run.goal.args[0]) and x != current
                   and x in run.known_at_pick and _moved_to_placed(run, view, x)
                   and view.reported_at.get(x, -1) >= view.iteration - REBIND_AFTER_ITERATIONS
                   and any(frozenset((x, h)) in view.contacts for h in holders)]
        if len(new) == 1:
            _see_as(run, new[0])
            run.detail = f"{run.phase} ({run.goal.args[0]} now seen as {new[0]})"

    @staticmethod
    def _rebind_supporter(run: GoalRun, view: BeliefView, e: str, r: str) -> str:
        """The supporter, hidden behind the carried object and the gripper, may come back
        under a new track id as well. Once ``r`` has not been reported for a few iterations,
        the one new object of its class, first seen after the pick, that is believed to
        support ``e`` is taken to be it."""
        if not run.known_at_pick or view.reported_at.get(r, -1) >= view.iteration - REBIND_AFTER_ITERATIONS:
            return r
        new = [x for x in _new_of_class(view, view.classes.get(run.goal.args[1]), run.known_at_pick,
                                        view.iteration - REBIND_AFTER_ITERATIONS)
               if (e, x) in view.supports]
        if len(new) != 1:
            return r
        run.supporter_as = new[0]
        run.detail = f"{run.phase} ({run.goal.args[1]} now seen as {new[0]})"
        return new[0]

    @staticmethod
    def _support_where_placed(run: GoalRun, view: BeliefView, e: str, r: str) -> tuple[str, str]:
        """Both may have new ids after the carry, and the old ones may live on (a second
        track of the mug, the hook seen in two pieces: offline, the view from the other side
        gave Support(mug_3, hook_5) while mug_2 and hook_2 were still reported). The one
        Support seen since the release of an object of the carried one's class, where the
        robot put it, by an object of the supporter's class where the supporter was seen, is
        the one the goal asked for - unless that object already hung there before this one
        was moved (live: a mug on the next hook, 10 cm away, was taken for the one put on a
        hook it missed). Otherwise ``(e, r)`` unchanged."""
        r_at = view.positions.get(r) or view.positions.get(run.goal.args[1])
        if run.placed_at is None or r_at is None:
            return e, r
        cls_e, cls_r = view.classes.get(run.goal.args[0]), view.classes.get(run.goal.args[1])
        found = [(x, y) for x, y in view.supports
                 if view.classes.get(x) == cls_e and view.classes.get(y) == cls_r
                 and view.reported_at.get(x, -1) >= run.phase_since
                 and (x not in run.supported_at_solve or _moved_to_placed(run, view, x))
                 and _within(view.positions.get(x), run.placed_at, PLACED_M)
                 and (y == r or _within(view.positions.get(y), r_at, SAME_PLACE_M))]
        if len(found) != 1:
            return e, r
        x, y = found[0]
        _see_as(run, x)
        run.supporter_as = y
        run.detail = f"{run.phase} ({run.goal.args[0]} now seen as {x}, {run.goal.args[1]} as {y})"
        return x, y

    @staticmethod
    def _rebind_after_look(run: GoalRun, view: BeliefView, e: str, r: str) -> None:
        """The head moved to look at ``e`` or ``r``, and that id has not been reported since:
        seen from the new viewpoint, perception may give it a new track id (a table's views
        from two sides share no point). If exactly one object of its class that was unknown
        before the move has been reported since, that is it - if it is where the head looked.
        The goal's object must be seen within SAME_PLACE_M of where it was (live: the one new
        Mug after a look at a standing mug was a piece of the wall 60 cm away, and the goal
        went on to hang the wall); a supporter preferably so (a table seen from another side
        may have its median far from where it was)."""
        target = run.await_sight
        if target not in (e, r) or view.reported_at.get(target, -1) >= run.await_since or \
                view.iteration - run.await_since < SIGHT_ITERATIONS:
            return
        new = _new_of_class(view, view.classes.get(target), run.known_at_look, run.await_since)
        here = view.positions.get(target)
        if target == e and _unseen_since_release(run, view, e):
            here = run.placed_at  # where it was last seen is where it was picked, or on the way
        if here is not None:
            near = [x for x in new if _within(view.positions.get(x), here, SAME_PLACE_M)]
            if near or target == e:
                # several new ones there (a piece of a hook beside a mug can be taken for
                # another mug): the nearest, rather than none and a goal without its object
                new = sorted(near, key=lambda x: _distance(view.positions[x], here))[:1]
        if len(new) != 1:
            return
        if target == r:
            run.supporter_as = new[0]
        else:
            _see_as(run, new[0])
        run.await_sight = new[0]
        run.detail = f"{run.phase} ({target} now seen as {new[0]})"

    @staticmethod
    def _look_from_another_side(run: GoalRun, why: str = "part not seen") -> bool:
        """The object's functional part was not in any view: a mug's handle can face away.
        Look at the object again from the next side, then at the supporter, and re-solve."""
        if run.sides_tried >= len(LOOK_SIDES_DEG) - 1:
            return False
        run.sides_tried += 1
        run.phase, run.waypoints = "look", []
        run.detail = f"{why}; looking from another side ({run.sides_tried + 1}/{len(LOOK_SIDES_DEG)})"
        return True

    def _waiting(self, reply_id: str) -> GoalRun | None:
        for run in self.runs.values():
            if run.state == ACTIVE and run.waiting_for == reply_id:
                return run
        return None

    @staticmethod
    def _finish(run: GoalRun, state: str, detail: str) -> None:
        run.state, run.detail, run.waiting_for = state, detail, ""


def why_no_pose(reply: SolveReply) -> str:
    return ": ".join(x for x in (reply.failing_constraint, reply.reason) if x) or "no candidates"


def transform_point(pose: Pose, p) -> tuple[float, float, float]:
    """``pose`` (a rigid transform, quaternion wxyz) applied to the point ``p``."""
    w, qx, qy, qz = pose.orientation
    x, y, z = (float(v) for v in p)
    # v' = v + 2 w (q x v) + 2 q x (q x v)
    cx, cy, cz = qy * z - qz * y, qz * x - qx * z, qx * y - qy * x
    ddx, ddy, ddz = qy * cz - qz * cy, qz * cx - qx * cz, qx * cy - qy * cx
    t = pose.position
    return (x + 2 * (w * cx + ddx) + t[0], y + 2 * (w * cy + ddy) + t[1], z + 2 * (w * cz + ddz) + t[2])


def _distance(a, b) -> float:
    return sum((float(p) - float(q)) ** 2 for p, q in zip(a, b)) ** 0.5


def _within(a, b, radius_m: float) -> bool:
    return a is not None and b is not None and _distance(a, b) <= radius_m


def _new_of_class(view: BeliefView, cls: str | None, known: frozenset[str], since: int) -> list[str]:
    """Objects of class ``cls`` not in ``known`` and reported at iteration ``since`` or later."""
    return [x for x, c in view.classes.items()
            if c == cls and x not in known and view.reported_at.get(x, -1) >= since]


def _see_as(run: GoalRun, new: str) -> None:
    """The goal's object is seen as ``new`` from now on; the id it had is recorded."""
    old = run.seen_as or run.goal.args[0]
    if new != old:
        run.renamed.append((old, new))
    run.seen_as = new


def _unseen_since_release(run: GoalRun, view: BeliefView, e: str) -> bool:
    """Whether the goal's object was let go and has not been reported since."""
    return run.placed_at is not None and run.released_at >= 0 and \
        view.reported_at.get(e, -1) < run.released_at


def _look_target(run: GoalRun, view: BeliefView, e: str) -> tuple[str, tuple]:
    """What a look at the goal's object ``e`` is aimed at: ``e`` (where perception saw it
    last), or, when it has not been seen since the robot let go of it, the point where the
    chosen pose put it (a look_at at x, y, z). Live (full139), a mug set on a table and lost
    from view was looked for from two sides and re-solved at the hook it had been taken from:
    its last sighting; the goal failed ("no mask for object 'mug_22'") with the mug on the table."""
    if _unseen_since_release(run, view, e):
        return "", tuple(zip(("x", "y", "z"), run.placed_at))
    return e, ()


def _moved_to_placed(run: GoalRun, view: BeliefView, x: str) -> bool:
    """Whether ``x`` is seen where the robot put the goal's object, having been seen
    elsewhere (PLACED_M or more away) when it was picked: it came there with the carry."""
    before = run.positions_at_pick.get(x) or run.supported_at_solve.get(x)
    return run.placed_at is not None and before is not None \
        and _within(view.positions.get(x), run.placed_at, PLACED_M) \
        and not _within(before, run.placed_at, PLACED_M)


def _lost(view: BeliefView, e: str) -> bool:
    return view.iteration - view.reported_at.get(e, -(10 ** 9)) > REBIND_AFTER_ITERATIONS


def _unseen_support(view: BeliefView, e: str, r: str) -> str:
    """What of Support(e, r) the last iteration lacked, in words (for the goal's detail)."""
    if _lost(view, e):
        return f"{e} not in view"
    touching = sorted(x for pair in view.contacts if e in pair for x in pair if x != e)
    if r not in touching:
        return f"{e} not seen touching {r}" + (f"; touching {', '.join(touching)}" if touching else "")
    others = [x for x in touching if x != r]
    if others:
        return f"{e} touches {r} and {', '.join(others)}: which holds it up is not seen"
    return f"{e} touches {r}; not seen still, or {r} not seen below it"


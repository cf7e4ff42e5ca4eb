"""The paper's story, driven only through goals given to the reasoner.

Phases: observe (beliefs of Support form) -> concept (MugSuppByHook is created) -> collect
(exemplars while the camera moves) -> retrain (a new model goes live) -> recognise (the part
is seen on mugs that are not hanging) -> hang / unhook trials. The scenario reads the agent's
own outputs to pick goal arguments (which mugs it sees, which hooks it believes are free) and
reads simulation ground truth only to score the outcome.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from hanging import keys
from hanging.bus import NoReply, RequestError, Runtime
from hanging.ids import whole_of
from hanging.standing import standing
from hanging.schema import (Action, ActionResult, Goal, GoalStatus, GroundTruthQuery,
                            GroundTruthReport)

from .observer import Observer


# Collecting exemplars: each round looks at every supporting hook from the next side (sim
# ``bearing``, absolute: 0 faces the robot's base), then at the next distance (added to
# close_m). Not a relative ``azimuth``: swings of -30 degrees from wherever the head was add
# up, and in runs full115 and full118 they took the head round the hooks and (before the sim
# refused it) into the wall, so that most exemplars saw their mug from 0.25 m, cut off by the
# frame's edge. From two heights in turn (sim ``elevation``, each look names one: a look
# without it keeps the height of the look before): seen from the head's height a hanging
# mug's handle always stands out of its outline, but a mug standing on a table is seen from
# above, where the handle lies in front of the body or beside the rim (the parts bench's
# camera looks down 10-69 degrees at them, median 46; at hanging mugs 10, mostly). Session
# 50: demo runs full203 (head's height only), full204 (45 degrees only) and full205 (in
# turn), three trainings each on the exemplars of the run's first training, parts bench on
# seeds 720000 x10 / 740000 x20, means. Off hooks, detection 0.73 / 0.74, 0.83 / 0.84, 0.81
# / 0.86; precision 0.72 / 0.78, 0.87 / 0.79, 0.73 / 0.81. On hooks, detection 0.81 / 0.87,
# 0.79 / 0.90, 0.88 / 0.91; precision 0.85 / 0.86, 0.64 / 0.73, 0.78 / 0.85 (part_learning
# README, "Views from two heights"). Session 22's try of every other look from 55 degrees
# (full98) made worse labels; the labels bench now finds them as good from above.
COLLECT_BEARINGS_DEG = (-30.0, 0.0, 30.0, -15.0, 15.0)
COLLECT_DISTANCES_M = (0.0, 0.15, -0.1)
COLLECT_ELEVATIONS_DEG = (15.0, 45.0)


def collect_look(i: int, targets: int, close_m: float) -> tuple[int, float, float, float]:
    """The ``i``-th collection look among ``targets`` hooks: (which hook, distance, bearing,
    elevation). The bearing moves on each round of the hooks, the distance after every
    bearing has been used, the elevation from hook to hook and round to round. Tried and
    left out (session 49, runs full200-201): the distance moving each round too, so that a
    first training sees the mugs from near and far (the first 40 exemplars' mugs 0.29-0.63 m
    away, against 0.39-0.57): its first head on the parts bench read off hooks as the others
    (detection 0.68 / 0.74, precision 0.81 / 0.79 on 720000 / 740000), and live off-hook
    detection was 0.96 in one run and 0.59 in the next."""
    rnd, hook = divmod(i, targets)
    sides, distances = len(COLLECT_BEARINGS_DEG), len(COLLECT_DISTANCES_M)
    return (hook, close_m + COLLECT_DISTANCES_M[(rnd // sides) % distances],
            COLLECT_BEARINGS_DEG[rnd % sides],
            COLLECT_ELEVATIONS_DEG[(hook + rnd) % len(COLLECT_ELEVATIONS_DEG)])


WIDE_LOOK_M = 1.0  # how far the head steps back to see more hooks of a rack
TABLE_LOOK_M = 0.8  # how far from a table the head looks for the mugs standing on it
SURVEY_LOOKS = 6  # at most this many looks to see the room again after a reset
# ... at fixtures seen in this many frames at least, and not within this of one in view (a
# duplicate track of it). In 14 runs (full150-163) the demo scene's four hooks were each seen
# in 299-600 frames by the end (600: the most the observer keeps); the gripper or a carried
# mug taken for a hook, in 1-69; in full163 patches of floor in 8-13 and a table's leg in 28
# after each reset. Surveyed at 5 frames, those floor "hooks" sent the head to the floor
# after every reset, where it took the table's legs for hooks, and two hang goals went there
SURVEY_MIN_FRAMES = 40
SURVEY_NEAR_M = 0.15


@dataclass(frozen=True)
class ScenarioConfig:
    concept: str = "MugSuppByHook"
    observe_timeout_s: float = 90.0
    collect_timeout_s: float = 240.0
    train_timeout_s: float = 420.0
    goal_timeout_s: float = 120.0
    goal_submit_s: float = 60.0  # keep offering a goal this long while the reasoner restarts
    min_exemplars: int = 12
    min_views: int = 4  # camera moves while collecting
    close_m: float = 0.55  # how close the head goes to look at something
    trials: int = 3
    seed: int = 0
    survey_s: float = 20.0  # after a reset: how long to look for the new scene's supports


@dataclass
class TrialResult:
    goal: str
    mode: str
    mug: str
    target: str
    agent_state: str
    agent_detail: str
    seconds: float
    truth: dict = field(default_factory=dict)
    acted_on: str = ""  # the mug as perception named it when the goal ended

    @property
    def success(self) -> bool:
        t = self.truth
        if self.goal == "hang":  # and it was not hanging there already when asked
            return bool(t.get("hooked") and t.get("touching") and not t.get("on_floor")
                        and not t.get("hooked_at_start"))
        # unhook: it hung when asked (one run scored a mug that had never been hooked, which
        # the agent could not even find, as taken off), and now rests on the table, unhooked
        return bool(t.get("hooked_at_start") and t.get("touching") and not t.get("on_floor")
                    and not t.get("hooked_before_still") and not t.get("hooked_anywhere"))


FIXTURE_WINDOW_S = 300.0
# how long, at most, a table is watched for the mugs standing on it (it ends once one is
# believed). Live (full165), after a reset the first Support by the table formed 5 s after
# the look began, and at 4 s the hang trial was skipped: the head still had to get there
TABLE_CHECK_S = 8.0
HOOK_CHECK_S = 3.0  # how long a hook believed free is watched before a mug is hung on it
# A mug seen this close to a hook (perceived positions) hangs on it: on the demo scene, from
# 0.55 m and three azimuths, a mug on a hook was 0.11-0.18 m from it, any other >= 0.29 m
HOOK_TAKEN_M = 0.22
# ... and not higher than this above it: a mug hangs below what holds it (on the demo scene
# 4-15 cm below the hook's median point). Live (run full69), a "mug" 7 cm above the free hook
# (its knob, mislabelled) took it
HOOK_TAKEN_ABOVE_M = 0.02


def mugs_on_hook(hook: str, watched: set[str], supports, contacts, positions: dict) -> list[str]:
    """The mugs of ``watched`` (seen while the hook was watched) that the agent saw on
    ``hook``: believed held up by it, touching it, or seen where a mug on it hangs (within
    HOOK_TAKEN_M: the contact inside a handle is often hidden; live, a look passed the hook
    whose mug had been seen touching it on the look before)."""
    at = positions.get(hook)

    def not_above(m: str) -> bool:
        # a mug hangs below what holds it (live, run full86: the coat-rack arm's head, taken
        # for a mug touching the arm 5 cm above the arm's median, took the free hook)
        return at is None or m not in positions or float(positions[m][2]) <= float(at[2]) + HOOK_TAKEN_ABOVE_M
    on = {e for e, r in supports if r == hook and e in watched and not_above(e)}
    on |= {x for pair in contacts if hook in pair for x in pair
           if x != hook and x in watched and not_above(x)}
    if at is not None:
        on |= {m for m in watched if m in positions and _distance(positions[m], at) <= HOOK_TAKEN_M
               and not_above(m)}
    # a mug on a hook is off the floor: a "mug" touching the floor as well is a patch of wall
    # or floor the network mislabelled (live, twice the free hook was "taken" so)
    grounded = {x for pair in contacts if "floor" in pair for x in pair}
    return sorted(on - grounded)


def hook_not_seen(detail: str) -> bool:
    """Whether a failed hang goal's detail says the hook was in none of its views (the pose
    solver's input problem ``unknown_supporter``, pose_solver/geometry.py)."""
    return "unknown_supporter" in detail


def _distance(a, b) -> float:
    return sum((float(p) - float(q)) ** 2 for p, q in zip(a, b)) ** 0.5


class Scenario:
    def __init__(self, rt: Runtime, observer: Observer, cfg: ScenarioConfig, say):
        self.rt, self.obs, self.cfg, self.say = rt, observer, cfg, say
        self.timings: dict[str, float] = {}
        self.trials: list[TrialResult] = []
        # picture name -> (Frame, MaskSet, the answered frame before it: (Frame, MaskSet) or None)
        self.snapshots: dict[str, tuple] = {}
        self.notes: list[str] = []
        self._goal_n = 0
        self.reset_at: float | None = None  # when the scene was last reset (monotonic)

    # --- helpers --------------------------------------------------------------------------
    def goal(self, kind: str, *args: str) -> str:
        self._goal_n += 1
        gid = f"g{self._goal_n}_{kind}"
        goal = Goal(gid, kind, tuple(args))
        deadline = time.monotonic() + self.cfg.goal_submit_s
        while True:  # a restarting reasoner does not answer; a goal id sent twice is one goal
            try:
                reply = self.rt.request(keys.goals(self.rt.robot), goal, GoalStatus, timeout_s=10.0)
                break
            except NoReply:
                if time.monotonic() > deadline:
                    raise
                self.say(f"goal {gid}: the reasoner does not answer; sending it again")
                time.sleep(1.0)
        self.say(f"goal {gid}: {kind} {' '.join(args)} -> {reply.state}")
        return gid

    def wait_goal(self, gid: str, timeout: float) -> GoalStatus:
        self.obs.wait(lambda: self.obs.goals.get(gid) is not None
                      and self.obs.goals[gid].state != "active", timeout)
        return self.obs.goals.get(gid, GoalStatus(gid, "timeout", f"no result in {timeout:.0f} s"))

    def sim_id(self, perceived: str) -> str:
        """Evaluation only: the simulation object a perceived object is (most pixel overlap,
        the last time it was seen)."""
        return self.obs.sim_of.get(perceived, "")

    def truth(self, obj: str, supporter: str, before: tuple[str, str] = ("", "")) -> dict:
        """Simulation ground truth about a perceived object (scoring only, never the agent).

        Scored on ``before``, the simulation objects the goal's arguments were matched to
        when the goal was given (both in view, nothing moved yet): the mug asked for and the
        supporter asked for. Matched afterwards instead, the gripper hovering over the hook
        or in front of the released mug could own most of their pixels (one run: 3 of 5 hang
        trials were scored against the gripper, one of them a mug that hung). The later
        match (``obj`` / ``supporter`` as seen last) is kept as ``perceived_as``."""
        after = (self.sim_id(obj), self.sim_id(supporter))
        sim_obj, sim_sup = before[0] or after[0], before[1] or after[1]
        if not sim_obj or not sim_sup:
            return {"error": f"cannot match {obj}/{supporter} to simulation objects"}
        try:
            r = self.rt.request(keys.ground_truth_eval(self.rt.robot),
                                GroundTruthQuery(sim_obj, sim_sup), GroundTruthReport, timeout_s=5.0)
        except RequestError as exc:
            return {"error": str(exc)}
        latest = self.obs.latest_truth()
        return {"sim_ids": [sim_obj, sim_sup], "perceived_as": list(after), "known": r.known, "on_floor": r.on_floor, "at_rest": r.at_rest,
                "touching": r.touching, "hooked": r.hooked, "reason": r.reason,
                # on some hook, in the last frame's ground truth (a mug that missed its hook
                # may hang on the next one: a diagnosis, not a success)
                "hooked_anywhere": latest is not None and sim_obj in latest.hooked}

    def _standing(self, sim_obj: str) -> dict:
        """How the simulation object stands in the last ground-truth frame (scoring only):
        on its base, on its rim or on its side (``hanging.standing``)."""
        latest = self.obs.latest_truth()
        if latest is None or sim_obj not in latest.object_ids:
            return {}
        return standing(latest.object_poses[latest.object_ids.index(sim_obj)].orientation)

    def act(self, kind: str, **params: float) -> ActionResult:
        """Environment operations of the experimenter (scene resets), not the agent's actions."""
        return self.rt.request(keys.sim_action(self.rt.robot),
                               Action(f"demo_{kind}_{time.time_ns()}", kind,
                                      params=tuple(params.items())), ActionResult, timeout_s=60.0)

    def _phase(self, name: str, t0: float) -> None:
        self.timings[name] = round(time.monotonic() - t0, 2)

    def snapshot(self, name: str) -> None:
        """Keep the newest frame that perception answered, with its masks and the answered
        frame before it (the report draws the flow points between the two), for the report."""
        with self.obs.cond:
            answered = [fid for fid in self.obs.masks if fid in self.obs.frames]
            if answered:
                pair = [(self.obs.frames[f], self.obs.masks[f]) for f in answered[-2:]]
                self.snapshots[name] = (*pair[-1], pair[0] if len(pair) == 2 else None)

    # --- phases ---------------------------------------------------------------------------
    def observe(self) -> bool:
        t0 = time.monotonic()
        self.say("phase 1: look around; beliefs of Support should form")
        self.goal("learn_support")
        ok = self.obs.wait(lambda: any(self._class(e) == "Mug" and self._class(r) == "Hook"
                                       for e, r in self.obs.supports()), self.cfg.observe_timeout_s)
        self.snapshot("observe")
        self._phase("observe", t0)
        if not ok:
            self.notes.append("no Support(mug, hook) belief formed in time")
        return ok

    def concept(self) -> bool:
        t0 = time.monotonic()
        self.say(f"phase 2: waiting for the concept {self.cfg.concept}")
        ok = self.obs.wait(lambda: any(c.concept == self.cfg.concept for c in self.obs.concepts),
                           self.cfg.observe_timeout_s)
        self._phase("concept", t0)
        return ok

    def collect(self) -> bool:
        t0 = time.monotonic()
        self.say("phase 2b: collecting exemplars while the camera moves")
        task = f"collect:{self.cfg.concept}"
        i = 0
        while time.monotonic() - t0 < self.cfg.collect_timeout_s:
            if f"train:{self.cfg.concept}" in self.obs.progress and i >= self.cfg.min_views:
                # Part learning decides when it has enough (exemplars, from several mugs on
                # hooks); more views after that would not reach this model (live: 3 more
                # minutes of looks for 2)
                break
            targets = self._collect_targets()
            if targets:  # go close to each hook in turn, from new angles and distances each
                # round (a view seen before gives only duplicate exemplars)
                which, dist, bearing, elevation = collect_look(i, len(targets), self.cfg.close_m)
                gid = self.goal("look", targets[which], f"{dist:.2f}", "", str(bearing), str(elevation))
                self.wait_goal(gid, 15.0)
            i += 1
            self.obs.wait(lambda: False, 3.0)
        self.snapshot("collect")
        self._phase("collect", t0)
        p = self.obs.progress.get(task)
        return p is not None and (p.done >= self.cfg.min_exemplars
                                  or f"train:{self.cfg.concept}" in self.obs.progress)

    def _collect_targets(self, others: int = 3) -> list[str]:
        """Hooks to go and look at: those believed to hold a mug up, and a few more seen
        lately, where mugs not yet watched may hang (the views of two mugs teach a poor
        part head: part_learning config ``min_situations``)."""
        supporting = sorted({r for _e, r in self.obs.recent_supports(60.0) if self._class(r) == "Hook"})
        more = [h for h in self.obs.seen_lately("Hook", 120.0) if h not in supporting]
        return supporting + more[:others]

    def retrain(self) -> bool:
        t0 = time.monotonic()
        self.say("phase 3: perception retrains with the new class")
        ok = self.obs.wait(lambda: any(self.cfg.concept in m.classes for m in self.obs.models),
                           self.cfg.train_timeout_s)
        if ok:
            version = max(m.version for m in self.obs.models if self.cfg.concept in m.classes)
            ok = self.obs.wait(lambda: any(
                dict(s.counters).get("model_version", 0) >= version
                for k, s in list(self.obs.statuses.items()) if k.startswith("perception/")), 30.0)
        if ok:
            self.obs.part_concept = self.cfg.concept  # from now on, score what it sees
        self._phase("retrain", t0)
        return ok

    def recognise(self) -> bool:
        t0 = time.monotonic()
        self.say("phase 3b: is the part seen on mugs that are not hanging?")
        # mugs believed standing on a table (any mug not believed on a hook lately was, in
        # one run, a hanging mug whose Support had not been seen for the 3 minutes of training)
        standing = self.standing_mugs(window_s=FIXTURE_WINDOW_S)
        for mug in standing[:2]:
            self.wait_goal(self.goal("look", mug, str(self.cfg.close_m)), 15.0)
            seen = self.obs.wait(lambda: self._parts_on({mug}), 10.0)
            self.say(f"  part on {mug} (not hanging): {'seen' if seen else 'not seen'}")
            if seen:
                self.snapshot("recognise")
        self._phase("recognise", t0)
        return "recognise" in self.snapshots

    def _parts_on(self, wholes: set[str]) -> bool:
        for ms in reversed(list(self.obs.masks.values())):  # (a copy: the bus thread adds)
            for m in ms.objects:
                if m.class_name == self.cfg.concept and whole_of(m.object_id, self.cfg.concept) in wholes:
                    return True
        return False

    def _window(self, window_s: float) -> float:
        """``window_s``, cut to the time since the last reset: objects seen before it belong
        to a scene that is gone (their tracks and beliefs linger, out of view)."""
        if self.reset_at is None:
            return window_s
        return max(0.5, min(window_s, time.monotonic() - self.reset_at))

    def _class(self, obj: str) -> str:
        return self.obs.latest_objects().get(obj, "")

    def _believed(self, supporter_class: str, window_s: float = 20.0) -> list[tuple[str, str]]:
        """(supportee, supporter) pairs the agent has believed lately, supporter of a class."""
        objects = self.obs.latest_objects()
        return [(e, r) for e, r in self.obs.recent_supports(self._window(window_s))
                if objects.get(r) == supporter_class]

    def hang_trial(self, mode_note: str = "part") -> TrialResult | None:
        on_hooks = self._believed("Hook")
        seen = set(self.obs.seen_lately("Mug", window_s=self._window(30.0)))
        # a hook is taken by a mug believed on it and seen lately: the reasoner keeps beliefs
        # about objects it no longer sees (a mug carried off comes back under a new id, and
        # its old id's Support by the hook stays); a hook with only such a belief is looked at
        # (``_free_on_look``). Live, with hook ids kept across resets, every trial after the
        # first found all hooks taken so
        busy_hooks = {r for e, r in on_hooks if e in seen}
        mugs = self.standing_mugs()
        # hooks and tables stay where they are: seen in the last few minutes is seen (the
        # first trial comes after minutes of training with the head on the table's mugs;
        # with a 60 s window it found no free hook and was skipped)
        def free_hooks():
            return [o for o in self.obs.seen_lately("Hook", window_s=self._window(FIXTURE_WINDOW_S))
                    if o not in busy_hooks]
        checked: set[str] = set()

        def first_free() -> str | None:  # of the hooks believed free, one seen free on a look
            for h in free_hooks():
                if mugs and h not in checked:
                    checked.add(h)
                    if self._free_on_look(h):
                        return h
            return None
        hook = first_free()
        hooks = sorted(checked)
        for near in sorted(busy_hooks | checked)[:2] if mugs and hook is None else ():
            # every hook seen since the reset holds a mug (live: three trials skipped so):
            # step back from one to see the hooks beside it
            self.wait_goal(self.goal("look", near, f"{WIDE_LOOK_M:.2f}"), 15.0)
            self.obs.wait(lambda: False, 2.0)
            hook = first_free()
            hooks = sorted(checked)
            if hook is not None:
                break
        if not mugs or hook is None:
            self.notes.append(f"hang trial skipped: standing mugs {sorted(set(mugs))}, hooks "
                              f"looked at and taken {hooks}; hooks holding a mug {sorted(busy_hooks)}")
            return None
        mug = mugs[0]
        t0 = time.monotonic()
        while True:
            before = (self.sim_id(mug), self.sim_id(hook))  # scoring only: they are in view now
            # A mug the agent took to be standing may be one the simulation has hanging there
            # already (one run: 2 of 5 "hooked" trials, the agent never moved it): no success
            hooked_at_start = self.truth(mug, hook, before).get("hooked", False)
            gid = self.goal("hang", mug, hook)
            st = self.wait_goal(gid, self.cfg.goal_timeout_s)
            self.obs.wait(lambda: False, 2.0)
            if not (st.state == "failed" and hook_not_seen(st.detail)):
                break
            # the goal's own looks at the hook did not see it: a track of something else
            # (live, full163: a table's leg taken for a hook, twice chosen as the free hook)
            self.say(f"  {hook} was not seen by the hang goal's looks: no hook there")
            nxt = first_free()
            if nxt is None:
                break
            hook = nxt
        acted_on = st.object_id or mug  # a mug carried out of view comes back under a new id
        truth = {**self.truth(acted_on, hook, before), "hooked_at_start": hooked_at_start}
        res = TrialResult("hang", mode_note, mug, hook, st.state, st.detail,
                          round(time.monotonic() - t0, 2), truth, acted_on)
        self.trials.append(res)
        self.snapshot(f"hang_{len(self.trials)}")
        self.say(f"  hang {mug} on {hook}: agent says {st.state} ({st.detail}); "
                 f"truth: hooked={res.truth.get('hooked')} on_floor={res.truth.get('on_floor')}")
        return res

    def standing_mugs(self, window_s: float = 30.0) -> list[str]:
        """Mugs the agent believes stand on a table (Support by a Table lately, none by a
        Hook) and has seen within ``window_s``. None known: look at each table seen lately
        and ask again. Live, the first hang trial of two runs was skipped so: the head had
        watched the hooks for the minutes of training, and no mug had been believed on the
        table for the last 20 s."""
        def known() -> list[str]:
            seen = set(self.obs.seen_lately("Mug", window_s=self._window(window_s)))
            on_hooks = {e for e, _ in self._believed("Hook", window_s)}
            objects = self.obs.latest_objects()
            return [e for e, _ in self._believed("Table", window_s) if objects.get(e) == "Mug"
                    and e not in on_hooks and e in seen]
        mugs = known()
        for table in ([] if mugs else self._fixtures("Table")[:2]):
            self.wait_goal(self.goal("look", table, f"{TABLE_LOOK_M:.2f}", "0", "0"), 15.0)
            self.obs.wait(lambda: bool(known()), TABLE_CHECK_S)
            mugs = known()
            if mugs:
                break
        return mugs

    def _fixtures(self, class_name: str) -> list[str]:
        """Objects of a class that stays put (tables), seen within ``FIXTURE_WINDOW_S``, or if
        none, seen at any time since the reset: a table is where it was. Live (full188, a CPU
        hour 2-3x slower than usual), the part head's training took 6 minutes of looks at the
        hooks, the table had not been seen within the window, and the first hang trial was
        skipped with "standing mugs []"."""
        return (self.obs.seen_lately(class_name, window_s=self._window(FIXTURE_WINDOW_S))
                or self.obs.seen_lately(class_name, window_s=self._window(float("inf"))))

    def _free_on_look(self, hook: str) -> bool:
        """Look at a hook the agent has not believed to hold a mug since the reset, and watch:
        a mug seen touching it, or held up by it, makes it taken. (Live, 3 of 5 hang goals in
        one run went to the hook whose mug the agent had not yet noticed: no mug can hang
        there.) A duplicate track of another hook is no longer the problem it was when a rule
        like this skipped most trials: the tracker keeps pieces of a hook as one."""
        t0 = time.monotonic()
        self.wait_goal(self.goal("look", hook, f"{self.cfg.close_m:.2f}"), 15.0)
        self.obs.wait(lambda: False, HOOK_CHECK_S)
        window = time.monotonic() - t0
        if hook not in self.obs.seen_lately("Hook", window):
            # an old track (a duplicate, a patch once taken for a hook) is no hook to hang on
            self.say(f"  {hook} is not seen where it was")
            return False
        # mugs seen while watching: beliefs about mugs not seen then are old (they persist)
        mugs_on = mugs_on_hook(hook, set(self.obs.seen_lately("Mug", window)),
                               self.obs.recent_supports(window),
                               self.obs.recent_pairs("Contact", window), self.obs.positions)
        if mugs_on:
            self.say(f"  {hook} is taken: {', '.join(mugs_on)} on it")
        return not mugs_on

    def _near_any(self, obj: str, others, within_m: float) -> bool:
        at, pos = self.obs.positions[obj], self.obs.positions
        return any(o in pos and _distance(pos[o], at) <= within_m for o in others)

    def unhook_trial(self) -> TrialResult | None:
        hanging = self._hanging_to_take_off()
        tables = self.obs.seen_lately("Table", window_s=self._window(FIXTURE_WINDOW_S))
        if not hanging or not tables:
            self.notes.append(f"unhook trial skipped: hanging {hanging}, tables {tables}")
            return None
        (mug, hook), table = hanging[0], tables[0]
        before = (self.sim_id(mug), self.sim_id(table), self.sim_id(hook))
        at_start = self.truth(mug, hook, (before[0], before[2]))
        t0 = time.monotonic()
        gid = self.goal("unhook", mug, table)
        st = self.wait_goal(gid, self.cfg.goal_timeout_s)
        self.obs.wait(lambda: False, 2.0)
        acted_on = st.object_id or mug
        truth = self.truth(acted_on, table, before[:2])
        truth["hooked_before_still"] = self.truth(acted_on, hook, (before[0], before[2])).get("hooked", False)
        truth["hooked_at_start"] = bool(at_start.get("hooked") or at_start.get("hooked_anywhere"))
        truth.update(self._standing(truth.get("sim_ids", [""])[0]))
        res = TrialResult("unhook", "part", mug, table, st.state, st.detail,
                          round(time.monotonic() - t0, 2), truth, acted_on)
        self.trials.append(res)
        self.say(f"  unhook {mug} from {hook} onto {table}: agent says {st.state}; "
                 f"truth: on table={truth.get('touching')} still hooked={truth['hooked_before_still']}")
        return res

    def _hanging_to_take_off(self) -> list[tuple[str, str]]:
        """(mug, hook) pairs the agent believes hang, the mug it has just hung first (the
        story's reverse goal), then the most clearly seen lately (a belief about a track id
        seen a few times, long ago, is no mug to act on)."""
        seen = self.obs.seen_lately("Mug", window_s=self._window(30.0))
        rank = {m: i for i, m in enumerate(seen)}
        hanging = sorted(((m, h) for m, h in self._believed("Hook") if m in rank),
                         key=lambda p: rank[p[0]])
        last = self.trials[-1] if self.trials else None
        if last is not None and last.goal == "hang" and last.agent_state == "succeeded":
            hanging.sort(key=lambda p: p[0] != last.acted_on)  # stable: the rest keep their rank
        return hanging

    def reset(self, seed: int) -> None:
        """A new scene; then look until the agent believes a mug on a hook and a mug on a
        table in it (beliefs formed since the reset), or ``survey_s``."""
        self.say(f"reset the scene (seed {seed})")
        self.act("reset", seed=float(seed))
        self.obs.scene_reset()
        self.reset_at = t0 = time.monotonic()
        self.obs.wait(lambda: False, 1.0)
        self.survey(t0)

        def surveyed() -> bool:
            fresh = {c.situation for c in self.obs.changes if c.change == "+" and c.t >= t0}
            kinds = {self._class(r) for e, r in self.obs.supports()
                     if f"support({e},{r})" in fresh and self._class(e) == "Mug"}
            return {"Hook", "Table"} <= kinds
        if not self.obs.wait(surveyed, self.cfg.survey_s):
            self.say("  (the new scene's supports are not all believed yet; going on)")

    def survey(self, since: float) -> list[str]:
        """See every hook and table the agent has ever seen again (a reset moves only the
        loose objects; what counts after it is what is seen since): step back from each one
        not in view since ``since``, from the robot's side (bearing 0), the tables last and
        closer (the mugs standing on them). Live, without this the trials after a reset saw
        only the two hooks nearest the table, both holding mugs, and skipped every hang.
        Returns the fixtures looked at."""
        looked: list[str] = []
        for cls, dist in (("Hook", WIDE_LOOK_M), ("Table", TABLE_LOOK_M)):
            for _ in range(SURVEY_LOOKS - len(looked)):
                in_view = set(self.obs.seen_lately(cls, time.monotonic() - since))
                todo = [o for o in self.obs.seen_lately(cls, float("inf"))
                        if o not in in_view and o not in looked and o in self.obs.positions
                        and len(self.obs.sightings.get(o, ())) >= SURVEY_MIN_FRAMES
                        and not self._near_any(o, in_view, SURVEY_NEAR_M)]
                if not todo:
                    break
                looked.append(todo[0])
                self.wait_goal(self.goal("look", todo[0], f"{dist:.2f}", "0", "0"), 15.0)
                self.obs.wait(lambda: False, 2.0)
        seen = set(self.obs.seen_lately("Hook", time.monotonic() - since))
        self.say(f"  surveyed: looked at {', '.join(looked) or 'nothing'}; "
                 f"hooks in view since the reset: {', '.join(sorted(seen)) or 'none'}")
        return looked

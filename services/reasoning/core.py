"""The reasoner: perception triples in, belief state, queries, decisions and concepts out.

Pure: no bus, no clock (``now`` is passed in). Each ``step``:
1. ingest: triples become ``obs(...)`` facts (unknown predicates, ids and classes are errors);
   the previous belief becomes ``prev(...)`` facts; objects and the class tree become facts;
2. infer: the rules of ontology/rules/ run in clingo (one answer set);
3. emit: Situations with stable ids (the Skolem term, e.g. ``support(mug_1,hook_1)``), the
   next QuerySet (rule queries of axiom 15, persistence checks, goal queries), decisions from
   the goal machine, and a ConceptEvent for each new concept of axiom (17).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import clingo

from hanging.schema import Action, ActionResult, BeliefState, ConceptEvent, Goal, \
    GoalStatus, Query, QuerySet, RobotDescription, Situation, SolveReply, SolveRequest, TripleBatch
from services.reasoning import vocab as V
from services.reasoning.concepts import manchester_definition
from services.reasoning.config import ReasoningConfig
from services.reasoning.goals import validate_goal, BeliefView, GoalMachine
from services.reasoning.rules import RuleProgram


class UnknownPredicateError(ValueError):
    """A triple's predicate is not one perception produces."""


class UnknownClassError(ValueError):
    """An object class that is not in the ontology."""


class UnknownObjectError(ValueError):
    """An object id that is malformed or whose class cannot be known."""


@dataclass(frozen=True, slots=True)
class ReasoningOutput:
    belief: BeliefState
    queries: QuerySet
    decisions: tuple[Action | SolveRequest, ...]
    concepts: tuple[ConceptEvent, ...]  # concepts created in this iteration
    goals: tuple[GoalStatus, ...]
    conflicts: tuple[str, ...]  # contradictory inputs of this frame, e.g. "contact hook_1 mug_1"


# Situation term name -> (schema, role names of its arguments).
SCHEMA_OF_TERM = {
    "contact": (V.CONTACT, (V.CONTACT_PARTICIPANT, V.CONTACT_PARTICIPANT)),
    "support": (V.SUPPORT, (V.SUPPORTEE, V.SUPPORTER)),
    "movement": (V.MOVEMENT, (V.MOVER,)),
    "transportation": (V.TRANSPORTATION, (V.SUPPORTEE, V.SUPPORTER)),
}


_READ = frozenset(("holds", "query", "fails", "conflict", "concept_instance", "moves_dir"))


def split_atom(text: str) -> tuple[str, list[str]]:
    """``"p(a,f(b,c),\"S\")"`` -> ``("p", ["a", "f(b,c)", "\"S\""])``, as clingo prints."""
    open_at = text.find("(")
    if open_at < 0:
        return text, []
    inner = text[open_at + 1:-1]
    if "(" not in inner and '"' not in inner:  # the common flat case
        return text[:open_at], inner.split(",")
    args, depth, quoted, start = [], 0, False, open_at + 1
    for i in range(open_at + 1, len(text) - 1):
        ch = text[i]
        if ch == '"' and text[i - 1] != "\\":
            quoted = not quoted
        elif quoted:
            continue
        elif ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        elif ch == "," and depth == 0:
            args.append(text[start:i])
            start = i + 1
    args.append(text[start:len(text) - 1])
    return text[:open_at], args


def unquote(text: str) -> str:
    return text[1:-1] if len(text) >= 2 and text[0] == text[-1] == '"' else text


class Reasoner:
    """Belief state across iterations; one ``step`` per TripleBatch."""

    def __init__(self, config: ReasoningConfig | None = None,
                 program: RuleProgram | None = None) -> None:
        self.config = config or ReasoningConfig()
        self.program = program or RuleProgram(self.config.rules_dir or None)
        # Class -> parent class, for the isa closure in the rules; concepts get added.
        self.class_parent: dict[str, str] = {**V.UPPER_CLASSES, **V.OBJECT_CLASSES}
        self.objects: dict[str, str] = {V.THE_FLOOR: V.FLOOR}
        self._reported_at: dict[str, int] = {}  # object id -> iteration it was last reported
        self.concepts: dict[tuple[str, str], str] = {}  # (C, H) -> concept name
        self._pair_streak: dict[tuple[str, str], int] = {}  # (C, H) -> iterations running seen
        self.goals = GoalMachine(self.config.verify_iterations, self.config.check_iterations,
                                 settle_iterations=self.config.settle_iterations,
                                 look_m=self.config.goal_look_m)
        self.iteration = 0
        self.rejected: list[str] = []  # triples of the last batch refused (unknown things)
        self._prev: dict[str, int] = {}  # situation id (= its clingo term) -> since iteration
        self.last_facts = ""  # the facts of the last step, for explanations
        self._apart: set[tuple[str, str]] = set()  # pairs seen apart in the last batch
        # (old id, new id) of goal objects renamed in the last iteration: facts of the next
        self._renamed: list[tuple[str, str]] = []
        self._explainer = None
        # where perception saw each object (world metres); the node keeps it up to date. Only
        # goals read it: identity after a carry (which hook the mug now hangs on)
        self.positions: Mapping[str, tuple[float, float, float]] = {}

    # --- inputs between iterations ------------------------------------------------------
    def register_objects(self, classes: Mapping[str, str]) -> None:
        """Object ids -> class names (perception's ObjectMask.class_name, any spelling)."""
        checked = {}
        for object_id, class_name in classes.items():  # all or nothing
            self._check_id(object_id)
            checked[object_id] = self._ontology_class(class_name)
        self.objects.update(checked)
        self._reported_at.update(dict.fromkeys(checked, self.iteration))

    def restore_concepts(self, concepts: Mapping[tuple[str, str], str]) -> None:
        """Concepts learned before a restart (read back from the grown ontology)."""
        for pair, name in concepts.items():
            self.concepts[pair] = name
            self.class_parent[name] = V.OBJECT

    def add_goal(self, goal: Goal) -> None:
        validate_goal(goal)
        objects = goal.args[:1] if goal.kind == "look" else goal.args  # look: then numbers
        for arg in objects:
            self._ensure_object(arg)
        self.goals.add(goal, self.iteration)

    def on_action_result(self, result: ActionResult) -> None:
        self.goals.on_action_result(result)

    def on_solve_reply(self, reply: SolveReply) -> None:
        self.goals.on_solve_reply(reply)

    def on_robot(self, robot: RobotDescription) -> None:
        if robot.gripper_closed is not None:
            self.goals.on_proprioception(robot.gripper_closed)
        self.goals.gripper_home = robot.home

    # --- one iteration ------------------------------------------------------------------
    def step(self, batch: TripleBatch, now: float) -> ReasoningOutput:
        self.iteration += 1
        facts = self._facts(batch)
        self.last_facts = facts
        atoms = self.program.solve(facts)
        out = self._emit(atoms, now)
        self._forget_unreported()
        return out

    def _forget_unreported(self) -> None:
        """Forget objects perception has not reported for ``forget_after_iterations``.

        Perception never reuses a track id, so without this every id ever seen stays an
        entity fact (and a query of an open learn_support goal) for good, and each iteration
        grows with the length of the run. An object that is part of a believed situation or of
        an active goal is kept; one that is reported again is registered again.
        """
        limit = self.config.forget_after_iterations
        stale = [o for o, it in self._reported_at.items() if self.iteration - it > limit]
        if not stale:
            return
        keep = {a for term in self._prev for a in split_atom(term)[1]}
        keep |= self.goals.active_objects()
        for oid in stale:
            if oid not in keep:
                del self._reported_at[oid]
                self.objects.pop(oid, None)

    def explain(self, text: str, depth: int = 6) -> str:
        """``hang why "<triple>"``: the rules and facts the belief came from, last iteration."""
        from services.reasoning.explain import Explainer  # built on demand: rewrites the rules

        if self._explainer is None:
            self._explainer = Explainer(self.program)
        return self._explainer.explain_tree(self.last_facts, text, depth)

    # --- ingest -------------------------------------------------------------------------
    def _facts(self, batch: TripleBatch) -> str:
        # Perception's object reports (is_a, has_part) are class knowledge, not observations
        # for the rules: they register objects and their perceived parts.
        obs = []
        self.rejected = []
        # is_a first: a batch may mention an object (a part, say) before the is_a naming it
        triples = sorted(batch.triples, key=lambda t: not (t.predicate == "is_a" and not t.negated))
        for t in triples:
            try:
                if t.predicate == "is_a" and not t.negated:
                    self.register_objects({t.subject: t.object})
                elif t.predicate == "has_part" and not t.negated:
                    self._ensure_object(t.subject)
                    self._ensure_object(t.object)
                    obs.append(f"has_part({t.subject},{t.object}).")
                else:
                    obs.append(self._obs_fact(t))  # registers objects it meets
            except (UnknownObjectError, UnknownClassError) as exc:
                # One triple about something unknown is refused (and reported); the rest of
                # the frame is still evidence.
                self.rejected.append(f"{t.text()}: {exc}")
        self._apart = {pair for t in batch.triples if t.predicate == "contacts" and t.negated
                       for pair in ((t.subject, t.object), (t.object, t.subject))}
        lines = [f'entity({o}).cls({o},"{c}").' for o, c in self.objects.items()]
        lines += [f'sub("{c}","{p}").' for c, p in self.class_parent.items()]
        lines += [f'part_concept("{c}").' for c in self.concepts.values()]
        lines += [f"prev({term})." for term in self._prev]
        if self.goals.gripper_closed is False:  # the robot knows it opened its gripper
            lines += [f"open_gripper({o})." for o, c in self.objects.items() if c == V.GRIPPER]
        # ... and where it let go of what it carried (until the goal is judged)
        lines += [f"placed_on({e},{r})." for e, r in self.goals.placed()
                  if e in self.objects and r in self.objects]
        # ... and which object a goal now sees under a new id (ended beliefs of the old one)
        lines += [f"renamed({a},{b})." for a, b in self._renamed]
        self._renamed = []
        lines += obs
        return "\n".join(lines)

    def _obs_fact(self, t) -> str:
        p, s, o, neg = t.predicate, t.subject, t.object, t.negated
        if p not in V.PERCEPTION_PREDICATES:
            raise UnknownPredicateError(
                f"unknown predicate {p!r} in triple {t.text()!r}; "
                f"known: {', '.join(V.PERCEPTION_PREDICATES)}")
        self._ensure_object(s)
        if p == "moves_down":
            if o and o != V.THE_FLOOR:  # movement relative to the floor: "" or "floor"
                raise ValueError(f"moves_down takes one argument: {t.text()!r}")
            return f"obs({'n' if neg else ''}moves_down,{s})."
        if not o:
            raise ValueError(f"{p} needs an object: {t.text()!r}")
        self._ensure_object(o)
        if neg and p in ("approaches", "departs"):
            raise UnknownPredicateError(f"-{p} is not a perception output: {t.text()!r}")
        return f"obs({'n' if neg else ''}{p},{s},{o})."

    def _ensure_object(self, object_id: str) -> None:
        """Objects seen before being registered get their class from the id (<class>_<n>)."""
        if object_id in self.objects:
            if object_id in self._reported_at:
                self._reported_at[object_id] = self.iteration
            return
        self._check_id(object_id)
        prefix = object_id.rsplit("_", 1)[0] if "_" in object_id else object_id
        try:
            self.objects[object_id] = self._ontology_class(prefix)
            self._reported_at[object_id] = self.iteration
        except UnknownClassError:
            raise UnknownObjectError(
                f"object {object_id!r} is not registered and its id prefix {prefix!r} "
                f"names no ontology class") from None

    @staticmethod
    def _check_id(object_id: str) -> None:
        if not V.is_valid_object_id(object_id):
            raise UnknownObjectError(f"object id {object_id!r} is not snake_case <class>_<n>")

    def _ontology_class(self, class_name: str) -> str:
        try:
            name = V.camel_class_name(class_name)
        except ValueError as exc:
            raise UnknownClassError(str(exc)) from None
        known = set(V.OBJECT_CLASSES) | set(self.concepts.values()) | {V.FLOOR}
        if name not in known:
            raise UnknownClassError(
                f"unknown object class {class_name!r}; known: {', '.join(sorted(known))}")
        return name

    # --- emit ---------------------------------------------------------------------------
    def _emit(self, atoms: list[clingo.Symbol], now: float) -> ReasoningOutput:
        # Atoms are read as text: one C call per atom instead of one per argument access.
        situations: list[Situation] = []
        new_prev: dict[str, int] = {}  # situation id (its term) -> since iteration
        queries: list[Query] = []
        facts: list[str] = []
        conflicts: list[str] = []
        failed: dict[tuple[str, str], str] = {}
        moving_down: set[str] = set()
        instances: list[tuple[str, str, str]] = []
        for text in map(str, atoms):
            name = text[:text.find("(")]
            if name not in _READ:
                facts.append(text)  # below/2, -moves_dir/2, unexplained/1: kept as text
                continue
            args = split_atom(text)[1]
            if name == "holds":
                sid = args[0]
                since = self._prev.get(sid, self.iteration)
                new_prev[sid] = since
                term, participants = split_atom(sid)
                schema, roles = SCHEMA_OF_TERM[term]
                situations.append(Situation(sid, schema, _roles(term, roles, participants),
                                            since))
            elif name == "query":
                queries.append(Query(*(unquote(a) for a in args)))
            elif name == "fails":
                failed[tuple(split_atom(args[0])[1])] = args[1]
                facts.append(text)
            elif name == "conflict":
                conflicts.append(" ".join(unquote(a) for a in args).strip())
                facts.append(text)
            elif name == "concept_instance":
                instances.append((args[0], unquote(args[1]), unquote(args[2])))
            elif name == "moves_dir":
                moving_down.add(args[0])
                facts.append(text)
        self._prev = new_prev

        events, concept_of_pair = self._concepts(instances, facts)
        supports = frozenset(tuple(split_atom(sid)[1]) for sid in new_prev
                             if sid.startswith("support("))
        no_contact = frozenset(self._apart)
        contacts = frozenset(frozenset(split_atom(sid)[1]) for sid in new_prev
                             if sid.startswith("contact("))
        movable = frozenset(o for o, c in self.objects.items()
                            if self.class_parent.get(c) == V.OBJECT and c not in self.concepts.values())
        view = BeliefView(self.iteration, supports, failed, no_contact, frozenset(moving_down),
                          concept_of_pair, dict(self.objects), frozenset(self.concepts),
                          movable=movable, now=now, reported_at=dict(self._reported_at),
                          contacts=contacts, positions=self.positions)
        goal_queries, decisions = self.goals.step(view)
        self._renamed = self.goals.take_renamed()
        queries += self._persistence_queries(situations, queries)
        queries += goal_queries
        if self.config.always_query_objects:
            queries.append(Query("objects", ""))
        belief = BeliefState(self.iteration, now, tuple(sorted(situations,
                             key=lambda s: s.situation_id)), tuple(sorted(facts)))
        return ReasoningOutput(
            belief=belief,
            queries=QuerySet(self.iteration, tuple(dict.fromkeys(sorted(
                queries, key=lambda q: (q.predicate, q.subject, q.object))))),
            decisions=tuple(decisions),
            concepts=tuple(events),
            goals=self.goals.statuses(),
            conflicts=tuple(sorted(conflicts)),
        )

    def _concepts(self, instances, facts: list[str]):
        """Axiom (17): classify parts; a class pair whose instances have been seen in
        ``concept_after_iterations`` iterations running creates the concept (a belief of one
        iteration is no observation to learn from)."""
        events: list[ConceptEvent] = []
        concept_of_pair: dict[tuple[str, str], str] = {}
        pairs = {(c, h) for _part, c, h in instances}
        self._pair_streak = {p: self._pair_streak.get(p, 0) + 1 for p in pairs}
        for part, c, h in instances:
            if (c, h) not in self.concepts and \
                    self._pair_streak[(c, h)] < self.config.concept_after_iterations:
                continue
            name = V.concept_name(c, h)
            kind, part_args = split_atom(part)
            whole = part_args[0]
            supporter = part_args[1] if kind == "region" else ""
            concept_of_pair[(whole, supporter)] = name
            facts += [f'isa({part},"{name}")', f"has_part({whole},{part})"]
            if (c, h) not in self.concepts:
                self.concepts[(c, h)] = name
                self.class_parent[name] = V.OBJECT  # perception may now report it as a class
                events.append(ConceptEvent(name, c, h, manchester_definition(c, h)))
        return events, concept_of_pair

    @staticmethod
    def _persistence_queries(situations: list[Situation], queries: list[Query]) -> list[Query]:
        """A believed Contact persists until perception says otherwise, so keep asking about
        the pair, unless a blank contact query on one of them already covers it."""
        blank = {q.subject for q in queries if q.predicate == "contact" and q.object == ""}
        out = []
        for s in situations:
            if s.schema == V.CONTACT:
                a, b = (p for _, p in s.roles)
                if a not in blank and b not in blank and V.THE_FLOOR not in (a, b):
                    out.append(Query("contact", a, b))
        return out


def _roles(term_name: str, roles: tuple[str, ...], participants: list[str]):
    pairs = tuple(zip(roles, participants))
    if term_name == "transportation":  # the supportee is also the mover
        pairs = ((V.MOVER, participants[0]), *pairs)
    return pairs


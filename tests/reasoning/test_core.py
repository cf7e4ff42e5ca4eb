"""The Reasoner core: scripted perception sequences, persistence, conflicts, concepts, errors."""

import pytest

from hanging.schema import ActionResult, Goal, PoseCandidate, Pose, Query, SolveReply, \
    SolveRequest, Triple, TripleBatch
from services.reasoning.config import ReasoningConfig
from services.reasoning.core import Reasoner, UnknownClassError, UnknownObjectError, \
    UnknownPredicateError
from services.reasoning.goals import SUPPORTER_LOOK_ELEVATION_DEG, UnknownGoalError

OBJECTS = {"mug_1": "mug", "hook_1": "hook", "gripper_1": "gripper"}


def T(text: str) -> Triple:
    """'contacts a b' / '-contacts a b' / 'moves_down a' as a Triple."""
    words = text.split()
    neg = words[0].startswith("-")
    return Triple(words[0].lstrip("-"), words[1], words[2] if len(words) > 2 else "", neg)


def batch(*texts: str, iteration: int = 0) -> TripleBatch:
    return TripleBatch(frame_id=iteration, stamp=0.0, iteration=iteration,
                       triples=tuple(T(t) for t in texts))


def looked(r, look, t, seen=()):
    """Answer a look as the robot does, then report the looked-at object in the next frames,
    as perception does (with the triples ``seen``); the decisions the reasoner makes once it
    goes on."""
    from services.reasoning.goals import SIGHT_ITERATIONS
    r.on_action_result(ActionResult(look.action_id, True))
    for k in range(SIGHT_ITERATIONS + 2):
        r.register_objects({look.object_id: r.objects[look.object_id]})
        out = r.step(batch(*seen), t + k / 1000)
        if out.decisions:
            return out.decisions
    return ()


def looked_and_solving(r, goal, seen=()):
    """Add a place goal, answer its two looks (perception reporting ``seen``); the
    SolveRequest it then sends."""
    r.add_goal(goal)
    (look,) = r.step(batch(*seen), 0.0).decisions
    (look2,) = looked(r, look, 0.01, seen)
    (solve,) = looked(r, look2, 0.1, seen)
    return solve


@pytest.fixture
def reasoner():
    # a concept from the first iteration its Support is seen: these scripts are about what
    # follows (test_a_concept_needs_its_support_seen_for_iterations_running: the default)
    r = Reasoner(ReasoningConfig(concept_after_iterations=1))
    r.register_objects(OBJECTS)
    return r


def schemas(out) -> dict[str, tuple[str, int]]:
    return {s.situation_id: (s.schema, s.since_iteration) for s in out.belief.situations}


def queries(out) -> set[tuple[str, str, str]]:
    return {(q.predicate, q.subject, q.object) for q in out.queries.queries}


SUPPORT_QUERIES = {("relative_movement", "mug_1", "floor"), ("contact", "mug_1", "")}


def test_lift_carry_rehang_sequence(reasoner):
    r = reasoner
    # 1. hanging on the hook
    out = r.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), now=0.1)
    s = schemas(out)
    assert s["support(mug_1,hook_1)"] == ("Support", 1)
    assert "movement(mug_1)" not in s
    assert SUPPORT_QUERIES <= queries(out)
    assert [c.concept for c in out.concepts] == ["MugSuppByHook"]

    # 2. the gripper closes on the mug; two contacts, so no new supporter is diagnosed and
    # the old Support persists
    out = r.step(batch("contacts mug_1 hook_1", "contacts mug_1 gripper_1",
                       "stillness mug_1 floor"), now=0.2)
    s = schemas(out)
    assert s["support(mug_1,hook_1)"] == ("Support", 1)
    assert "support(mug_1,gripper_1)" not in s
    assert out.concepts == ()  # the concept exists already

    # 3. lifted off the hook: Support by the hook fails, Support by the gripper and
    # Transportation hold
    out = r.step(batch("-contacts mug_1 hook_1", "contacts mug_1 gripper_1",
                       "departs mug_1 floor", "-moves_down mug_1"), now=0.3)
    s = schemas(out)
    assert "support(mug_1,hook_1)" not in s
    assert "fails(support(mug_1,hook_1),no_contact)" in out.belief.facts
    assert s["support(mug_1,gripper_1)"] == ("Support", 3)
    assert s["transportation(mug_1,gripper_1)"] == ("Transportation", 3)
    assert s["contact(gripper_1,mug_1)"] == ("Contact", 2)  # same id since it began
    assert SUPPORT_QUERIES <= queries(out)

    # 4. carried: nothing new said about contact; beliefs persist with their ids
    out = r.step(batch("departs mug_1 floor", "-moves_down mug_1"), now=0.4)
    s = schemas(out)
    assert s["transportation(mug_1,gripper_1)"] == ("Transportation", 3)
    assert s["contact(gripper_1,mug_1)"] == ("Contact", 2)

    # 5. on the hook again, still held: movement ends, so Transportation ends
    out = r.step(batch("contacts mug_1 hook_1", "contacts mug_1 gripper_1",
                       "stillness mug_1 floor"), now=0.5)
    s = schemas(out)
    assert "transportation(mug_1,gripper_1)" not in s
    assert "movement(mug_1)" not in s
    assert "support(mug_1,gripper_1)" in s

    # 6. released: Support by the hook again, a new situation with the stable id
    out = r.step(batch("-contacts mug_1 gripper_1", "contacts mug_1 hook_1",
                       "stillness mug_1 floor"), now=0.6)
    s = schemas(out)
    assert s["support(mug_1,hook_1)"] == ("Support", 6)
    assert "support(mug_1,gripper_1)" not in s
    assert "contact(gripper_1,mug_1)" not in s
    assert SUPPORT_QUERIES <= queries(out)
    assert out.belief.iteration == 6 and out.belief.stamp == 0.6


def test_a_thing_seen_touching_at_its_side_yields_the_support_to_the_other(reasoner):
    reasoner.register_objects({"hook_2": "Hook"})
    # touching two hooks: two candidates, no supporter can be diagnosed
    out = reasoner.step(batch("contacts mug_1 hook_1", "contacts mug_1 hook_2",
                              "stillness mug_1 floor"), now=0.1)
    assert not any(k.startswith("support(") for k in schemas(out))
    # hook_2 is seen to touch it at its side: hook_1 is the one that can push up
    out = reasoner.step(batch("contacts mug_1 hook_1", "contacts mug_1 hook_2", "-below hook_2 mug_1",
                              "stillness mug_1 floor"), now=0.2)
    s = schemas(out)
    assert "support(mug_1,hook_1)" in s and "support(mug_1,hook_2)" not in s


def test_a_wall_beside_a_hanging_mug_yields_the_support_to_the_hook(reasoner):
    reasoner.register_objects({"wall": "Wall"})
    # a wall is a vertical surface (ontology/rules/10_physics.lp), seen so or not: the hook
    # is the one that can push up (live, hung mugs touching the wall were not believed
    # supported, and the goals' verifications failed)
    out = reasoner.step(batch("contacts mug_1 hook_1", "contacts mug_1 wall",
                              "stillness mug_1 floor"), now=0.1)
    s = schemas(out)
    assert "support(mug_1,hook_1)" in s and "support(mug_1,wall)" not in s


def test_a_side_grip_alone_still_supports(reasoner):
    out = reasoner.step(batch("contacts mug_1 gripper_1", "-below gripper_1 mug_1",
                              "stillness mug_1 floor"), now=0.1)
    assert "support(mug_1,gripper_1)" in schemas(out)


def test_falling_mug_ends_support_by_failed_expectation(reasoner):
    reasoner.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), 0.0)
    out = reasoner.step(batch("moves_down mug_1"), 0.1)
    assert "support(mug_1,hook_1)" not in schemas(out)
    assert "fails(support(mug_1,hook_1),moves_down)" in out.belief.facts
    assert "movement(mug_1)" in schemas(out)
    # no support believed any more: no support queries
    assert not SUPPORT_QUERIES & queries(out)


def test_believed_contact_is_rechecked_until_contradicted(reasoner):
    out = reasoner.step(batch("contacts hook_1 gripper_1"), 0.0)
    assert ("contact", "gripper_1", "hook_1") in queries(out)
    out = reasoner.step(batch(), 0.1)
    assert "contact(gripper_1,hook_1)" in schemas(out)
    out = reasoner.step(batch("-contacts gripper_1 hook_1"), 0.2)
    assert "contact(gripper_1,hook_1)" not in schemas(out)


def test_conflicting_contact_keeps_the_previous_belief(reasoner):
    # Priority P1: contacts and -contacts of one pair in one frame cancel; persistence decides.
    reasoner.step(batch("contacts mug_1 hook_1"), 0.0)
    out = reasoner.step(batch("contacts mug_1 hook_1", "-contacts hook_1 mug_1"), 0.1)
    assert "contact(hook_1,mug_1)" in schemas(out)
    assert out.conflicts == ("contact hook_1 mug_1",)


def test_conflicting_contact_without_previous_belief_is_not_believed(reasoner):
    out = reasoner.step(batch("contacts mug_1 hook_1", "-contacts mug_1 hook_1",
                              "stillness mug_1 floor"), 0.0)
    assert "contact(hook_1,mug_1)" not in schemas(out)
    assert "support(mug_1,hook_1)" not in schemas(out)
    assert out.conflicts == ("contact hook_1 mug_1",)


def test_conflicting_vertical_movement_cancels(reasoner):
    reasoner.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), 0.0)
    out = reasoner.step(batch("moves_down mug_1", "-moves_down mug_1"), 0.1)
    assert "support(mug_1,hook_1)" in schemas(out)  # neither is used; support persists
    assert "moves_down mug_1" in out.conflicts


def test_second_concept_pairs(reasoner):
    reasoner.register_objects({"pan_1": "pan", "peg_1": "peg", "mug_2": "mug"})
    out = reasoner.step(batch("contacts pan_1 hook_1", "-moves_down pan_1",
                              "contacts mug_2 peg_1", "stillness mug_2 floor"), 0.0)
    names = sorted(c.concept for c in out.concepts)
    assert names == ["MugSuppByPeg", "PanSuppByHook"]
    ev = {c.concept: c for c in out.concepts}["PanSuppByHook"]
    assert (ev.supportee_class, ev.supporter_class) == ("Pan", "Hook")
    assert "isPartOf some (Pan" in ev.definition and "above some Hook" in ev.definition
    assert 'isa(region(pan_1,hook_1),"PanSuppByHook")' in out.belief.facts
    assert 'isa(region(mug_2,peg_1),"MugSuppByPeg")' in out.belief.facts


def test_new_concept_becomes_a_class_perception_may_report(reasoner):
    with pytest.raises(UnknownClassError, match="mug_supp_by_hook"):
        reasoner.register_objects({"mug_supp_by_hook_1": "mug_supp_by_hook"})
    reasoner.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), 0.0)
    reasoner.register_objects({"mug_supp_by_hook_1": "mug_supp_by_hook"})
    assert reasoner.objects["mug_supp_by_hook_1"] == "MugSuppByHook"
    # the reported part touching the hook is typical (an Object) but makes no concept of its own
    out = reasoner.step(batch("contacts mug_supp_by_hook_1 hook_1",
                              "stillness mug_supp_by_hook_1 floor"), 0.1)
    assert "support(mug_supp_by_hook_1,hook_1)" in schemas(out)
    assert out.concepts == ()


def test_a_mug_resting_on_a_learned_part_makes_no_concept_of_support_by_a_part(reasoner):
    reasoner.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), 0.0)  # MugSuppByHook
    reasoner.register_objects({"mug_1_mugsuppbyhook": "MugSuppByHook", "mug_2": "mug"})
    out = reasoner.step(batch("contacts mug_2 mug_1_mugsuppbyhook", "stillness mug_2 floor",
                              "has_part mug_1 mug_1_mugsuppbyhook"), 0.1)
    assert "support(mug_2,mug_1_mugsuppbyhook)" in schemas(out)
    assert out.concepts == ()


def test_unknown_predicate_is_named(reasoner):
    with pytest.raises(UnknownPredicateError, match="'touches'"):
        reasoner.step(batch("touches mug_1 hook_1"), 0.0)
    with pytest.raises(UnknownPredicateError, match="-approaches"):
        reasoner.step(batch("-approaches mug_1 hook_1"), 0.0)


def test_unknown_class_and_ids_are_named(reasoner):
    with pytest.raises(UnknownClassError, match="'teapot'"):
        reasoner.register_objects({"teapot_1": "teapot"})
    with pytest.raises(UnknownObjectError, match="'Mug-1'"):
        reasoner.register_objects({"Mug-1": "mug"})
    reasoner.step(batch("contacts kettle_2 hook_1"), 0.0)  # refused, named, not fatal
    assert len(reasoner.rejected) == 1 and "'kettle'" in reasoner.rejected[0]
    assert issubclass(UnknownPredicateError, ValueError)


def test_unregistered_ids_take_their_class_from_the_prefix():
    r = Reasoner()
    out = r.step(batch("contacts mug_7 hook_3", "stillness mug_7 floor"), 0.0)
    assert "support(mug_7,hook_3)" in schemas(out)


def test_check_support_goal(reasoner):
    reasoner.add_goal(Goal("g1", "check_support", ("mug_1", "hook_1")))
    out = reasoner.step(batch(), 0.0)
    assert {("contact", "mug_1", "hook_1"), ("relative_movement", "mug_1", "floor")} <= \
        queries(out)
    assert out.goals[0].state == "active"
    out = reasoner.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), 0.1)
    assert out.goals[0].state == "succeeded"

    reasoner.add_goal(Goal("g2", "check_support", ("mug_1", "gripper_1")))
    out = reasoner.step(batch("-contacts mug_1 gripper_1"), 0.2)
    assert {g.goal_id: g.state for g in out.goals}["g2"] == "failed"


def test_learn_support_goal_succeeds_with_the_concept(reasoner):
    reasoner.add_goal(Goal("g1", "learn_support", ("mug_1", "hook_1")))
    out = reasoner.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), 0.0)
    assert out.goals[0].state == "succeeded"
    assert "MugSuppByHook" in out.goals[0].detail


def _carry_out(r, first_decision, t):
    """Answer pick, carry (until the motion time passes) and release; return the time."""
    d = first_decision
    kinds = []
    while d is not None:
        kinds.append(d.kind)
        r.on_action_result(ActionResult(d.action_id, True))
        t += 0.1
        out = r.step(batch(), t)
        if d.kind == "carry":
            assert dict(d.params)["relative"] == 1.0  # poses are transforms of what was seen
            t += 5.0  # the motion finishes
            out = r.step(batch(), t)
        d = out.decisions[0] if out.decisions else None
    return kinds, t


def _solved_and_carried(r, goal, pose, triples=()):
    """Look, solve (one candidate at ``pose``), then pick, carry and release; ``triples``
    are seen all the while. Returns the actions' kinds and the time."""
    solve = looked_and_solving(r, goal, triples)
    r.on_solve_reply(SolveReply(solve.request_id, True, (PoseCandidate(pose, 0.9),)))
    (pick,) = r.step(batch(*triples), 0.2).decisions
    return _carry_out(r, pick, 0.2)


def until(r, done, b, t, most=60):
    """Step with batch ``b`` until ``done(out)``; the last output."""
    for k in range(most):
        out = r.step(b, t + k / 1000)
        if done(out):
            return out
    raise AssertionError(f"not reached in {most} iterations: {out.goals[0].detail}")


def released(r, goal):
    """A place goal carried out up to the release; the time then."""
    kinds, t = _solved_and_carried(r, goal, Pose((0.1, 0, 0.7)))
    assert kinds[-1] == "release"
    return t


def test_a_mug_that_settles_after_release_is_verified(reasoner):
    r = reasoner
    t = released(r, Goal("h", "hang", ("mug_1", "hook_1")))
    # it drops onto the hook and swings for a few frames, then hangs still
    for k in range(4):
        out = r.step(batch("contacts mug_1 hook_1", "moves_down mug_1"), t + k / 100)
        assert out.goals[0].state == "active" and out.goals[0].detail == "verify"
    out = until(r, lambda o: o.goals[0].state != "active",
                batch("contacts mug_1 hook_1", "stillness mug_1 floor"), t + 0.1)
    assert out.goals[0].state == "succeeded", out.goals[0].detail


def test_a_support_believed_before_the_release_does_not_verify_a_mug_not_seen_since(reasoner):
    """Live (full166, the loop at 4 Hz): the mug, held against the hook, was believed held up
    by it; let go, it fell out of view, and that belief (about a mug no longer seen) was taken
    for the hang's success."""
    r = reasoner
    held = ("contacts mug_1 hook_1", "stillness mug_1 floor")
    kinds, t = _solved_and_carried(r, Goal("h", "hang", ("mug_1", "hook_1")), Pose((0.1, 0, 0.7)), held)
    assert kinds[-1] == "release"
    for k in range(3):  # not seen since
        out = r.step(batch(), t + k / 100)
        assert out.goals[0].state == "active", out.goals[0].detail
    out = until(r, lambda o: o.goals[0].state != "active", batch(*held), t + 0.1)
    assert out.goals[0].state == "succeeded", out.goals[0].detail  # seen hanging: verified


def test_support_not_seen_makes_the_agent_verify_from_another_side(reasoner):
    from services.reasoning.goals import VERIFY_LOOK_DEG
    r = reasoner
    t = released(r, Goal("h", "hang", ("mug_1", "hook_1")))
    # still, but the hook inside the handle is hidden: no contact either way
    out = until(r, lambda o: o.decisions, batch("stillness mug_1 floor"), t)
    (look,) = out.decisions
    assert (look.kind, look.object_id) == ("look_at", "mug_1")
    assert dict(look.params)["bearing"] == VERIFY_LOOK_DEG[0]
    assert out.goals[0].state == "active" and "another side" in out.goals[0].detail
    r.on_action_result(ActionResult(look.action_id, True))
    out = until(r, lambda o: o.goals[0].state != "active",
                batch("contacts mug_1 hook_1", "stillness mug_1 floor"), t + 1)
    assert out.goals[0].state == "succeeded", out.goals[0].detail


def test_a_support_never_seen_fails_saying_what_was_missing(reasoner):
    """The placed mug is still but seen touching only another mug, not the hook it was put
    on: the goal says what was seen (not just "not seen")."""
    r = reasoner
    t = released(r, Goal("h", "hang", ("mug_1", "hook_1")))
    seen = batch("-contacts mug_1 hook_1", "contacts mug_1 mug_2", "stillness mug_1 floor")
    for k in range(400):
        out = r.step(seen, t + k / 100)
        for d in out.decisions:
            r.on_action_result(ActionResult(d.action_id, True))
        if out.goals[0].state != "active" or "attempt" in out.goals[0].detail:
            break
    detail = out.goals[0].detail
    assert "support not seen" in detail and "not seen touching hook_1; touching mug_2" in detail, \
        detail


def test_of_several_things_touching_a_placed_mug_the_one_it_was_put_on_holds_it(reasoner):
    """A mug just hung also touches another thing, neither seen below it: the rules alone
    cannot tell which holds it up (live: pieces of the hook seen as other hooks); the robot
    knows where it let go of it, so Support by that hook is believed and the goal succeeds.
    Once the goal is judged, that knowledge is no longer given."""
    r = reasoner
    t = released(r, Goal("h", "hang", ("mug_1", "hook_1")))
    assert r.goals.placed() == [("mug_1", "hook_1")]
    out = until(r, lambda o: o.goals[0].state != "active",
                batch("contacts mug_1 hook_1", "contacts mug_1 mug_2", "stillness mug_1 floor"), t)
    assert out.goals[0].state == "succeeded", out.goals[0].detail
    assert r.goals.placed() == []


def test_hang_goal_state_machine(reasoner):
    r = reasoner
    r.add_goal(Goal("h", "hang", ("mug_1", "hook_1")))
    out = r.step(batch("contacts mug_1 gripper_1", "-moves_down mug_1"), 0.0)
    (look,) = out.decisions
    assert (look.kind, look.object_id) == ("look_at", "mug_1")  # the object first
    assert r.step(batch(), 0.1).decisions == ()  # waits for the action result
    (look2,) = looked(r, look, 0.15)
    assert (look2.kind, look2.object_id) == ("look_at", "hook_1")  # then the supporter
    assert dict(look2.params)["distance"] == dict(look.params)["distance"]  # a hook: close
    assert dict(look2.params)["elevation"] == SUPPORTER_LOOK_ELEVATION_DEG  # its top shows
    (solve,) = looked(r, look2, 0.2)
    assert isinstance(solve, SolveRequest)
    assert (solve.goal, solve.object_id, solve.supporter_id, solve.mode) == \
        ("hang", "mug_1", "hook_1", "whole")  # no MugSuppByHook concept yet
    above, target = Pose((0.1, 0, 0.8)), Pose((0.1, 0, 0.7))
    r.on_solve_reply(SolveReply(solve.request_id, True, (PoseCandidate(target, 0.9, (), (above,)),)))
    (pick,) = r.step(batch(), 0.3).decisions
    assert (pick.kind, pick.object_id) == ("pick", "mug_1")
    kinds, t = _carry_out(r, pick, 0.3)
    assert kinds == ["pick", "carry", "carry", "release"]  # through the approach, then the target
    # the mug falls: the expectation fails, the agent looks again and re-solves
    falling = batch("-contacts mug_1 gripper_1", "moves_down mug_1")
    out = r.step(falling, t + 0.1)
    assert out.goals[0].detail == "verify"  # one frame just after letting go is not a fall
    out = until(r, lambda o: "looking again" in o.goals[0].detail, falling, t + 0.1)
    assert out.goals[0].state == "active"
    (again,) = r.step(batch(), t + 0.2).decisions
    (again2,) = looked(r, again, t + 0.21)
    assert (again.kind, again.object_id, again2.kind, again2.object_id) == \
        ("look_at", "mug_1", "look_at", "hook_1")  # object, then supporter
    (solve2,) = looked(r, again2, t + 0.3)
    assert isinstance(solve2, SolveRequest) and solve2.request_id != solve.request_id
    r.on_solve_reply(SolveReply(solve2.request_id, True, (PoseCandidate(target, 0.9),)))
    (pick2,) = r.step(batch(), t + 0.4).decisions
    kinds, t = _carry_out(r, pick2, t + 0.4)
    assert kinds == ["pick", "carry", "release"]
    out = r.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), t + 0.1)
    assert out.goals[0].state == "succeeded"
    assert out.goals[0].detail == "Support(mug_1, hook_1) holds"


def test_learn_support_without_arguments_explores_movable_objects(reasoner):
    reasoner.register_objects({"mug_1": "Mug", "hook_1": "Hook", "table_1": "Table"})
    reasoner.add_goal(Goal("l", "learn_support", ()))
    out = reasoner.step(batch(), 0.0)
    qs = {(q.predicate, q.subject, q.object) for q in out.queries.queries}
    assert ("contact", "mug_1", "") in qs and ("relative_movement", "mug_1", "floor") in qs
    assert not any(q[1] in ("hook_1", "table_1") for q in qs if q[0] == "contact")
    out = reasoner.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), 0.1)
    assert out.goals[0].state == "active" and "MugSuppByHook" in out.goals[0].detail


def test_hang_uses_the_functional_part_once_learned(reasoner):
    reasoner.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), 0.0)
    reasoner.add_goal(Goal("h", "hang", ("mug_1", "hook_1")))
    (look,) = reasoner.step(batch(), 0.1).decisions
    (look2,) = looked(reasoner, look, 0.11)
    (solve,) = looked(reasoner, look2, 0.2)
    assert solve.mode == "part"
    from services.reasoning.goals import LOOK_SIDES_DEG
    t = 0.3
    for side in range(1, len(LOOK_SIDES_DEG)):
        # no pose from what was seen: look from the next side and solve again
        reasoner.on_solve_reply(SolveReply(solve.request_id, False, failing_constraint="overlap"))
        (look,) = reasoner.step(batch(), t).decisions
        assert look.object_id == "mug_1" and dict(look.params)["bearing"] == LOOK_SIDES_DEG[side]
        (look2,) = looked(reasoner, look, t + 0.01)
        (solve,) = looked(reasoner, look2, t + 0.02)
        t += 0.1
    reasoner.on_solve_reply(SolveReply(solve.request_id, False, failing_constraint="overlap"))
    out = reasoner.step(batch(), t)
    assert out.goals[0].state == "failed" and "overlap" in out.goals[0].detail


def test_part_not_seen_makes_the_agent_look_from_other_sides(reasoner):
    from services.reasoning.goals import LOOK_SIDES_DEG
    reasoner.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), 0.0)
    reasoner.add_goal(Goal("h", "hang", ("mug_1", "hook_1")))
    t = 0.1
    for side in range(len(LOOK_SIDES_DEG)):
        (look,) = reasoner.step(batch(), t).decisions
        assert look.object_id == "mug_1" and dict(look.params)["bearing"] == LOOK_SIDES_DEG[side]
        if side == 2:  # that side is out of the robot's reach: the next one is tried
            reasoner.on_action_result(ActionResult(look.action_id, False, reason="unreachable"))
            continue
        (look2,) = looked(reasoner, look, t + 0.01)
        assert look2.object_id == "hook_1"
        (solve,) = looked(reasoner, look2, t + 0.02)
        reasoner.on_solve_reply(SolveReply(solve.request_id, False, failing_constraint="input",
                                           reason="part_not_found: no region of mug_1"))
        t += 0.1
    out = reasoner.step(batch(), t)
    assert out.goals[0].state == "failed" and "part_not_found" in out.goals[0].detail


def test_a_body_seen_too_little_to_fit_makes_the_agent_look_from_another_side(reasoner):
    # the solver cannot tell what of the part sticks out of a body it fits no axis to (a mug
    # lying on the floor, seen once): another side's view, not a pose from the part as seen
    from services.reasoning.goals import LOOK_SIDES_DEG
    solve = looked_and_solving(reasoner, Goal("h", "hang", ("mug_1", "hook_1")))
    reasoner.on_solve_reply(SolveReply(solve.request_id, False, failing_constraint="input",
                                       reason="body_not_fitted: 'mug_1': no body of revolution"))
    out = reasoner.step(batch(), 0.3)
    (look,) = out.decisions
    assert look.object_id == "mug_1" and dict(look.params)["bearing"] == LOOK_SIDES_DEG[1]
    assert out.goals[0].state == "active" and "body not seen enough" in out.goals[0].detail


def test_unhook_goal_asks_to_set_down_on_the_table(reasoner):
    reasoner.register_objects({"table_1": "table"})
    solve = looked_and_solving(reasoner, Goal("u", "unhook", ("mug_1", "table_1")))
    assert (solve.goal, solve.supporter_id) == ("set_down", "table_1")
    reasoner.on_solve_reply(SolveReply(solve.request_id, True, (PoseCandidate(Pose(), 1.0),)))
    (pick,) = reasoner.step(batch(), 0.2).decisions
    kinds, t = _carry_out(reasoner, pick, 0.2)
    assert kinds == ["pick", "carry", "release"]
    out = reasoner.step(batch("-contacts mug_1 hook_1", "contacts mug_1 table_1",
                              "stillness mug_1 floor"), t + 0.1)
    assert out.goals[0].state == "succeeded"


def test_bad_goals_are_rejected(reasoner):
    with pytest.raises(UnknownGoalError, match="'fly'"):
        reasoner.add_goal(Goal("x", "fly", ("mug_1",)))
    with pytest.raises(UnknownGoalError, match="2 argument"):
        reasoner.add_goal(Goal("x", "hang", ("mug_1",)))
    with pytest.raises(UnknownObjectError):
        reasoner.add_goal(Goal("x", "hang", ("mug_1", "cloud_1")))


def test_a_look_goal_takes_distance_azimuth_and_bearing(reasoner):
    reasoner.add_goal(Goal("l", "look", ("mug_1", "1.0", "0", "90")))
    (look,) = reasoner.step(batch(), 0.0).decisions
    assert (look.kind, look.object_id) == ("look_at", "mug_1")
    assert dict(look.params) == {"distance": 1.0, "azimuth": 0.0, "bearing": 90.0}
    with pytest.raises(UnknownGoalError, match="bearing"):
        reasoner.add_goal(Goal("x", "look", ("mug_1", "1.0", "0", "front")))


def test_a_look_goal_can_look_from_above_and_skip_numbers(reasoner):
    reasoner.add_goal(Goal("l", "look", ("mug_1", "0.5", "30", "", "50")))
    (look,) = reasoner.step(batch(), 0.0).decisions
    assert dict(look.params) == {"distance": 0.5, "azimuth": 30.0, "elevation": 50.0}
    with pytest.raises(UnknownGoalError):
        reasoner.add_goal(Goal("x", "look", ("mug_1", "1", "0", "0", "50", "9")))


def test_objects_query_is_always_asked(reasoner):
    out = reasoner.step(batch(), 0.0)
    assert Query("objects", "") in out.queries.queries
    assert out.queries.iteration == 1


def test_explain_from_the_reasoner(reasoner):
    reasoner.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), 0.0)
    text = reasoner.explain("support mug_1 hook_1")
    assert text.startswith("holds(support(mug_1,hook_1))")
    assert "20_support.lp" in text and "obs(contacts,mug_1,hook_1)" in text


def test_core_is_pure():
    import ast
    from pathlib import Path

    import services.reasoning.core as core

    src = Path(core.__file__).parent
    for name in ("core.py", "goals.py", "rules.py", "explain.py", "dependency.py", "vocab.py",
                 "concepts.py"):
        tree = ast.parse((src / name).read_text())
        imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
                    for a in n.names}
        imported |= {n.module.split(".")[0] for n in ast.walk(tree)
                     if isinstance(n, ast.ImportFrom) and n.module}
        assert not imported & {"zenoh", "msgpack", "time"}, name


def test_object_reports_register_classes_and_parts(reasoner):
    from hanging.schema import Triple, TripleBatch
    tb = TripleBatch(1, 0.1, 1, (Triple("is_a", "mug_7", "Mug"), Triple("is_a", "hook_3", "Hook"),
                                 Triple("moves_down", "mug_7", "floor", negated=True)))
    reasoner.step(tb, 0.0)
    assert reasoner.objects["mug_7"] == "Mug" and reasoner.objects["hook_3"] == "Hook"


def test_unknown_things_in_a_batch_are_refused_one_by_one(reasoner):
    from hanging.schema import Triple, TripleBatch
    tb = TripleBatch(1, 0.1, 1, (Triple("is_a", "blob_1", "Blob"),
                                 Triple("contacts", "mug_1", "hook_1")))
    out = reasoner.step(tb, 0.0)
    assert len(reasoner.rejected) == 1 and "Blob" in reasoner.rejected[0]
    assert any(s.schema == "Contact" for s in out.belief.situations)


def test_restored_concepts_make_part_classes_known(reasoner):
    reasoner.restore_concepts({("Mug", "Hook"): "MugSuppByHook"})
    reasoner.register_objects({"mug_1_mugsuppbyhook": "MugSuppByHook"})
    assert reasoner.objects["mug_1_mugsuppbyhook"] == "MugSuppByHook"


def test_after_a_look_the_agent_waits_to_see_the_object_before_solving(reasoner):
    from services.reasoning.goals import SIGHT_TIMEOUT_ITERATIONS
    reasoner.add_goal(Goal("h", "hang", ("mug_1", "hook_1")))
    (look,) = reasoner.step(batch(), 0.0).decisions
    reasoner.on_action_result(ActionResult(look.action_id, True))
    waited = 0
    while not reasoner.step(batch(), 0.1 + waited / 100).decisions:  # mug_1 never reported
        waited += 1
        assert waited <= SIGHT_TIMEOUT_ITERATIONS + 1
    assert waited >= SIGHT_TIMEOUT_ITERATIONS - 1  # it gave up waiting, then went on


def test_a_carried_object_back_in_view_under_a_new_id_is_still_the_one_picked(reasoner):
    r = reasoner
    kinds, t = _solved_and_carried(r, Goal("h", "hang", ("mug_1", "hook_1")), Pose((0.1, 0, 0.7)))
    assert kinds == ["pick", "carry", "release"]
    # mug_1 went out of view while carried; perception now reports mug_9 (never seen before
    # the pick) hanging on the hook, and mug_5 on the table (not touching gripper or hook)
    r.register_objects({"mug_9": "mug", "mug_5": "mug"})
    for k in range(6):
        out = r.step(batch("contacts mug_9 hook_1", "stillness mug_9 floor", "contacts mug_5 table_1",
                           "stillness mug_5 floor"), t + 0.1 * (k + 1))
        if out.goals[0].state != "active":
            break
    assert out.goals[0].state == "succeeded", out.goals[0].detail
    assert out.goals[0].detail == "Support(mug_9, hook_1) holds" and out.goals[0].object_id == "mug_9"


def test_what_was_believed_of_a_carried_objects_old_id_ends_when_it_is_seen_anew(reasoner):
    """Live (full143): a mug unhooked from hook_4 came back on the table as a new track, and
    its old id kept Support by the hook (perception, no longer seeing the old id, never said
    otherwise): the next trials found the hook "taken". The goal knows the two ids are one mug."""
    r = reasoner
    r.register_objects({"table_1": "table"})
    hanging = ("contacts mug_1 hook_1", "stillness mug_1 floor")
    for k in range(3):
        out = r.step(batch(*hanging), k / 100)
    assert {"support(mug_1,hook_1)", "contact(hook_1,mug_1)"} <= set(schemas(out))
    _kinds, t = _solved_and_carried(r, Goal("u", "unhook", ("mug_1", "table_1")),
                                    Pose((0.5, 0, 0.8)), hanging)
    # carried out of view, mug_1 is no longer reported: what was believed of it persists ...
    assert "support(mug_1,hook_1)" in schemas(r.step(batch(), t + 0.05))
    # ... until it is seen on the table under a new id and the goal takes mug_9 for it
    r.register_objects({"mug_9": "mug"})
    out = until(r, lambda o: o.goals[0].object_id == "mug_9",
                batch("contacts mug_9 table_1", "stillness mug_9 floor"), t + 0.1)
    out = r.step(batch("contacts mug_9 table_1", "stillness mug_9 floor"), t + 0.2)
    believed = set(schemas(out))
    assert not {s for s in believed if "mug_1" in s}, believed
    assert "support(mug_9,table_1)" in believed
    # the old id reported again later (a track matched at its old place) is evidence again
    out = until(r, lambda o: "contact(hook_1,mug_1)" in schemas(o),
                batch("contacts mug_1 hook_1", "contacts mug_9 table_1"), t + 0.3, most=3)


def test_mug_and_hook_both_back_under_new_ids_after_the_carry_are_verified(reasoner):
    r = reasoner
    t = released(r, Goal("h", "hang", ("mug_1", "hook_1")))
    # neither mug_1 nor hook_1 is reported any more; mug_9 hangs on hook_7 (both new), and an
    # old hook (hook_2, known before the pick) supports nothing
    r.register_objects({"mug_9": "mug", "hook_7": "hook"})
    out = until(r, lambda o: o.goals[0].state != "active",
                batch("contacts mug_9 hook_7", "stillness mug_9 floor"), t + 0.1)
    assert out.goals[0].state == "succeeded", out.goals[0].detail
    assert out.goals[0].detail == "Support(mug_9, hook_7) holds"


def test_support_seen_where_the_mug_was_put_is_verified_while_old_ids_live_on(reasoner):
    """Offline (sim + perception + reasoner cores), the view from the hook's other side gave
    Support(mug_3, hook_5) while mug_2 and hook_2 were still reported: a second track of the
    mug, the hook seen in two pieces. Identity by place: where the pose put the mug, where the
    hook was seen."""
    r = reasoner
    # where the hook and the mug were seen before the pick; the candidate (a rigid transform
    # of the mug as seen: a quarter turn about z, then up 0.7 m) puts the mug's seen point at
    # (0.1, 0, 0.7)
    r.positions = {"hook_1": (0.1, 0.05, 0.75), "mug_1": (0.0, -0.1, 0.0)}
    quarter = Pose((0.0, 0.0, 0.7), (0.7071068, 0.0, 0.0, 0.7071068))
    _kinds, t = _solved_and_carried(r, Goal("h", "hang", ("mug_1", "hook_1")), quarter)
    r.register_objects({"mug_8": "mug", "mug_9": "mug", "hook_7": "hook"})
    # mug_8 hangs on a hook elsewhere (a wrong place for either): not the goal's Support
    r.positions.update({"mug_1": (0.5, 0.0, 0.7), "mug_8": (0.6, 0.3, 0.7), "hook_7": (0.6, 0.3, 0.8)})
    still_there = ("contacts mug_1 table_1", "contacts hook_1 wall")  # the old ids live on
    b = batch(*still_there, "contacts mug_8 hook_7", "stillness mug_8 floor")
    for k in range(5):
        out = r.step(b, t + 0.1 + k / 1000)
    assert out.goals[0].state == "active"
    # now mug_9 hangs on hook_9, a second track of the hook: where the mug was put and the hook seen
    r.register_objects({"hook_9": "hook"})
    r.positions.update({"mug_9": (0.12, 0.01, 0.72), "hook_9": (0.16, 0.05, 0.76)})
    out = until(r, lambda o: o.goals[0].state != "active",
                batch(*still_there, "contacts mug_9 hook_9", "stillness mug_9 floor"), t + 0.2)
    assert out.goals[0].state == "succeeded", out.goals[0].detail
    assert out.goals[0].detail == "Support(mug_9, hook_9) holds" and out.goals[0].object_id == "mug_9"


def test_a_mug_that_hung_beside_the_goals_hook_before_is_not_taken_for_the_one_put_there(reasoner):
    """Live: the mug the agent put on hook_22 missed it; mug_49, hanging on the next hook
    since the scene began (10 cm away), was taken for it and the goal "succeeded"."""
    r = reasoner
    r.register_objects({"mug_8": "mug", "hook_2": "hook"})
    r.positions = {"hook_1": (0.1, 0.05, 0.75), "mug_1": (0.0, -0.1, 0.0),
                   "mug_8": (0.13, -0.05, 0.7), "hook_2": (0.18, 0.05, 0.76)}
    hanging = ("contacts mug_8 hook_2", "stillness mug_8 floor")
    _kinds, t = _solved_and_carried(r, Goal("h", "hang", ("mug_1", "hook_1")), Pose((0.1, 0, 0.7)), hanging)
    for k in range(3):  # mug_1 is nowhere to be seen; mug_8 still hangs where it did
        out = r.step(batch(*hanging), t + 0.1 + k / 1000)
    assert out.goals[0].state == "active" and "mug_8" not in out.goals[0].detail
    # a new track of the goal's mug where it was put, on the hook (seen as hook_2): that one is
    r.register_objects({"mug_9": "mug"})
    r.positions.update({"mug_9": (0.1, -0.08, 0.71)})
    out = until(r, lambda o: o.goals[0].state != "active",
                batch(*hanging, "contacts mug_9 hook_2", "stillness mug_9 floor"), t + 0.2)
    assert out.goals[0].detail == "Support(mug_9, hook_2) holds"


def test_the_old_id_of_a_mug_long_gone_from_the_hook_can_be_the_one_put_there(reasoner):
    """Live: a mug had hung on the goal's hook and been taken off, its Support still believed
    (its old id unseen since); the goal's mug, hung there, came back under that old id (the
    tracker knows things by place) and was not verified, being "already there"."""
    r = reasoner
    r.register_objects({"mug_5": "mug"})
    r.positions = {"hook_1": (0.1, 0.05, 0.75), "mug_1": (0.0, -0.1, 0.0), "mug_5": (0.1, -0.08, 0.71)}
    hanging = ("contacts mug_5 hook_1", "stillness mug_5 floor")
    until(r, lambda o: "support(mug_5,hook_1)" in schemas(o), batch(*hanging), 0.0)
    from services.reasoning.goals import SEEN_AT_SOLVE_ITERATIONS
    for k in range(SEEN_AT_SOLVE_ITERATIONS + 5):  # mug_5 is not seen again; the belief stays
        out = r.step(batch(), 0.001 + k / 10000)
    assert "support(mug_5,hook_1)" in schemas(out)
    _kinds, t = _solved_and_carried(r, Goal("h", "hang", ("mug_1", "hook_1")), Pose((0.1, 0, 0.7)))
    # mug_1 is not seen again; mug_5 is, where mug_1 was put, held up by the hook
    r.register_objects({"mug_5": "mug"})
    out = until(r, lambda o: o.goals[0].state != "active", batch(*hanging), t + 0.1)
    assert out.goals[0].detail == "Support(mug_5, hook_1) holds"


def test_a_mug_put_on_a_hook_under_the_old_id_of_a_mug_hung_elsewhere_is_the_one_put_there(reasoner):
    """Live (run full95): the mug hung on hook_4 came back as mug_3, the id of a mug that had
    hung on hook_1 30 cm away; it touched hook_4 and a piece of it seen as another hook, so
    without placed_on for mug_3 no Support was believed, and the retries looked for the
    goal's old id in vain ("no mask for object 'mug_15' in any view")."""
    r = reasoner
    r.register_objects({"mug_3": "mug", "hook_2": "hook", "hook_7": "hook"})
    r.positions = {"hook_1": (0.1, 0.05, 0.75), "mug_1": (0.0, -0.1, 0.0),
                   "mug_3": (0.4, -0.08, 0.7), "hook_2": (0.4, 0.05, 0.76)}
    hanging = ("contacts mug_3 hook_2", "stillness mug_3 floor")
    _kinds, t = _solved_and_carried(r, Goal("h", "hang", ("mug_1", "hook_1")), Pose((0.1, 0, 0.7)), hanging)
    # mug_1 is not reported again; mug_3 is, where mug_1 was put, touching hook_1 and hook_7
    r.positions.update({"mug_3": (0.1, -0.08, 0.71), "hook_7": (0.12, 0.05, 0.74)})
    out = until(r, lambda o: o.goals[0].state != "active",
                batch("contacts mug_3 hook_1", "contacts mug_3 hook_7", "stillness mug_3 floor"),
                t + 0.1)
    assert out.goals[0].state == "succeeded", out.goals[0].detail
    assert out.goals[0].detail == "Support(mug_3, hook_1) holds" and out.goals[0].object_id == "mug_3"


def test_a_mug_hanging_still_beside_the_place_is_not_taken_for_the_one_put_there(reasoner):
    """The other side of the test above: an old id seen where it already was at the pick
    (within PLACED_M of where the mug was put) did not come with the carry."""
    r = reasoner
    r.register_objects({"mug_3": "mug", "hook_7": "hook"})
    r.positions = {"hook_1": (0.1, 0.05, 0.75), "mug_1": (0.0, -0.1, 0.0),
                   "mug_3": (0.13, -0.08, 0.7), "hook_7": (0.12, 0.05, 0.74)}
    hanging = ("contacts mug_3 hook_1", "contacts mug_3 hook_7", "stillness mug_3 floor")
    _kinds, t = _solved_and_carried(r, Goal("h", "hang", ("mug_1", "hook_1")), Pose((0.1, 0, 0.7)), hanging)
    for k in range(10):
        out = r.step(batch(*hanging), t + 0.1 + k / 1000)
    assert out.goals[0].state == "active" and "mug_3" not in out.goals[0].detail


def test_after_its_own_release_a_lingering_gripper_contact_does_not_hide_the_hooks_support(reasoner):
    """Live: Contact(gripper_2, mug_11) lingered after the release (the gripper out of view,
    never seen apart), so the hook was one of two candidates and Support was never believed."""
    r = reasoner
    r.register_objects({"gripper_1": "gripper"})
    t = released(r, Goal("h", "hang", ("mug_1", "hook_1")))
    out = until(r, lambda o: o.goals[0].state != "active",
                batch("contacts mug_1 gripper_1", "contacts mug_1 hook_1", "stillness mug_1 floor"),
                t + 0.1)
    assert out.goals[0].state == "succeeded", out.goals[0].detail
    assert "support(mug_1,gripper_1)" not in schemas(out)


def test_a_refused_carry_moves_on_to_the_next_candidate_without_letting_go(reasoner):
    r = reasoner
    solve = looked_and_solving(r, Goal("h", "hang", ("mug_1", "hook_1")))
    far, near = Pose((3.0, 0, 0.7)), Pose((0.1, 0, 0.7))
    r.on_solve_reply(SolveReply(solve.request_id, True, (PoseCandidate(far, 0.9), PoseCandidate(near, 0.8))))
    (pick,) = r.step(batch(), 0.2).decisions
    r.on_action_result(ActionResult(pick.action_id, True))
    (carry,) = r.step(batch(), 0.3).decisions
    assert carry.pose == far
    r.on_action_result(ActionResult(carry.action_id, False, reason="beyond its reach"))
    (carry2,) = r.step(batch(), 0.4).decisions
    assert (carry2.kind, carry2.pose) == ("carry", near)  # no new pick: still in hand
    r.on_action_result(ActionResult(carry2.action_id, False, reason="beyond its reach"))
    # no candidate left: it does not keep the mug (the next goal's pick found the gripper
    # full), it carries it back to where it was picked and lets go there
    out = r.step(batch(), 0.5)
    (back,) = out.decisions
    assert out.goals[0].state == "active" and "putting it back" in out.goals[0].detail
    assert (back.kind, back.pose, dict(back.params)["relative"]) == ("carry", Pose(), 1.0)
    r.on_action_result(ActionResult(back.action_id, True))
    assert r.step(batch(), 0.6).decisions == ()  # the motion takes carry_s
    (down,) = r.step(batch(), 5.0).decisions
    assert down.kind == "release"
    r.on_action_result(ActionResult(down.action_id, True))
    out = r.step(batch(), 5.1)
    assert out.goals[0].state == "failed" and "reach" in out.goals[0].detail
    assert "put back" in out.goals[0].detail and r.goals.gripper_closed is False


def test_a_supporter_seen_under_a_new_id_after_the_look_is_the_one_asked_for(reasoner):
    r = reasoner
    r.register_objects({"table_1": "table", "table_2": "table"})
    r.add_goal(Goal("u", "unhook", ("mug_1", "table_1")))
    (look,) = r.step(batch(), 0.0).decisions
    (look2,) = looked(r, look, 0.01)
    assert look2.object_id == "table_1"
    # a place to set down is looked at from farther than the object (a whole table top)
    assert dict(look2.params)["distance"] > dict(look.params)["distance"]
    r.on_action_result(ActionResult(look2.action_id, True))
    # from the new viewpoint the table is a new track, table_7; table_2 was known before
    solve = None
    for k in range(12):
        r.register_objects({"table_7": "table", "table_2": "table"})
        out = r.step(batch(), 0.2 + k / 1000)
        if out.decisions:
            (solve,) = out.decisions
            break
    assert isinstance(solve, SolveRequest) and solve.supporter_id == "table_7"
    assert "table_1 now seen as table_7" in out.goals[0].detail
    r.on_solve_reply(SolveReply(solve.request_id, True, (PoseCandidate(Pose(), 1.0),)))
    (pick,) = r.step(batch(), 0.3).decisions
    kinds, t = _carry_out(r, pick, 0.3)
    out = r.step(batch("-contacts mug_1 hook_1", "contacts mug_1 table_7",
                       "stillness mug_1 floor"), t + 0.1)
    assert out.goals[0].state == "succeeded", out.goals[0].detail


def test_after_a_look_only_a_new_object_where_the_head_looked_is_the_goals_object(reasoner):
    """Seen from a new side the mug may get a new track id; a new "mug" elsewhere (a piece of
    the wall the network took for one) is not it."""
    r = reasoner
    r.positions = {"mug_1": (0.5, 0.0, 0.75), "hook_1": (1.1, 0.0, 1.25)}
    r.add_goal(Goal("h", "hang", ("mug_1", "hook_1")))
    (look,) = r.step(batch(), 0.0).decisions
    assert look.object_id == "mug_1"
    r.on_action_result(ActionResult(look.action_id, True))
    r.positions["mug_9"] = (1.1, 0.3, 1.2)  # on the wall, 0.8 m away
    for k in range(8):
        r.register_objects({"mug_9": "mug"})
        out = r.step(batch(), 0.01 + k / 1000)
    assert "now seen as" not in out.goals[0].detail
    r.positions["mug_8"] = (0.55, 0.04, 0.74)  # the mug, its other side
    r.positions["mug_7"] = (0.59, -0.06, 0.82)  # a piece of something beside it, taken for a mug
    for k in range(8):
        r.register_objects({"mug_9": "mug", "mug_7": "mug", "mug_8": "mug"})
        out = r.step(batch(), 0.02 + k / 1000)
        if out.decisions:
            break
    assert "mug_1 now seen as mug_8" in out.goals[0].detail


def test_a_gripper_the_robot_feels_open_holds_no_hanging_mug_up(reasoner):
    """Before any goal used the gripper its state was unknown, and a hook piece misread as a
    gripper beside a hanging mug kept Support by the hook from being believed."""
    from hanging.schema import RobotDescription
    hung = ("contacts mug_1 hook_1", "contacts mug_1 gripper_1", "-moves_down mug_1")
    supported = lambda out: "support(mug_1,hook_1)" in schemas(out)  # noqa: E731
    assert not supported(reasoner.step(batch(*hung), 0.0))
    robot = RobotDescription((0.0, 0.0, 0.0), 1.8, gripper_closed=False)
    reasoner.on_robot(robot)
    assert supported(reasoner.step(batch(*hung, iteration=1), 0.1))


def test_proprioception_does_not_overrule_a_goal_that_holds_the_object(reasoner):
    from hanging.schema import RobotDescription
    g = reasoner.goals
    g.gripper_closed = True
    reasoner.add_goal(Goal("g1", "hang", ("mug_1", "hook_1")))
    g.runs["g1"].holding = True
    reasoner.on_robot(RobotDescription((0.0, 0.0, 0.0), 1.8, gripper_closed=False))  # stale
    assert g.gripper_closed is True
    g.runs["g1"].holding = False
    reasoner.on_robot(RobotDescription((0.0, 0.0, 0.0), 1.8, gripper_closed=False))
    assert g.gripper_closed is False


def _released_with_home(r, home):
    """A hang goal carried out up to its release, the robot saying where its gripper's home
    is; the output of the iteration after the release, and the time."""
    from hanging.schema import RobotDescription
    r.on_robot(RobotDescription((0.0, 0.0, 0.0), 1.8, gripper_closed=False, home=home))
    solve = looked_and_solving(r, Goal("h", "hang", ("mug_1", "hook_1")))
    r.on_solve_reply(SolveReply(solve.request_id, True, (PoseCandidate(Pose((0.1, 0, 0.7)), 0.9),)))
    (d,) = r.step(batch(), 0.2).decisions
    t = 0.2
    while True:
        r.on_action_result(ActionResult(d.action_id, True))
        t += 5.0  # a carry's motion finishes meanwhile
        out = r.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), t)
        if d.kind == "release":
            return out, t
        (d,) = out.decisions


def test_after_letting_go_the_gripper_goes_home_then_the_support_is_verified(reasoner):
    """Left beside the mug it had hung, the gripper was read as a mug touching the hook: the
    goal verified Support of the gripper. Told where home is, the robot goes back first."""
    r = reasoner
    home = Pose((0.45, 0.45, 1.05))
    out, t = _released_with_home(r, home)
    (retreat,) = out.decisions
    assert (retreat.kind, retreat.object_id, retreat.pose) == ("carry", "", home)
    assert "relative" not in dict(retreat.params)  # home is a place, not a transform
    assert out.goals[0].state == "active"  # not judged while the gripper moves away
    r.on_action_result(ActionResult(retreat.action_id, True))
    out = r.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), t + 0.2)
    assert out.goals[0].state == "active" and not out.decisions  # still on its way
    out = until(r, lambda o: o.goals[0].state != "active",
                batch("contacts mug_1 hook_1", "stillness mug_1 floor"), t + 5.0)
    assert out.goals[0].state == "succeeded", out.goals[0].detail


def test_a_refused_way_home_does_not_fail_a_placing_that_worked(reasoner):
    r = reasoner
    out, t = _released_with_home(r, Pose((9.0, 0.0, 1.0)))
    (retreat,) = out.decisions
    r.on_action_result(ActionResult(retreat.action_id, False, "carry: beyond its reach"))
    out = until(r, lambda o: o.goals[0].state != "active",
                batch("contacts mug_1 hook_1", "stillness mug_1 floor"), t + 0.2)
    assert out.goals[0].state == "succeeded", out.goals[0].detail


def test_a_concept_needs_its_support_seen_for_iterations_running():
    r = Reasoner()  # the default: three iterations running
    r.register_objects({**OBJECTS, "peg_1": "peg"})
    # a mug believed held up by a peg for one iteration (live: MugSuppByWall, with no
    # exemplar, from a wall so believed), then seen apart from it: no concept
    out = r.step(batch("contacts mug_1 peg_1", "stillness mug_1 floor"), 0.0)
    assert "support(mug_1,peg_1)" in schemas(out) and out.concepts == ()
    out = r.step(batch("-contacts mug_1 peg_1", "moves_down mug_1"), 0.1)
    assert "support(mug_1,peg_1)" not in schemas(out) and out.concepts == ()
    # a Support that lasts makes its concept on its third iteration, and once
    made = [r.step(batch("contacts mug_1 hook_1", "stillness mug_1 floor"), 0.2 + 0.1 * i).concepts
            for i in range(4)]
    assert [[c.concept for c in m] for m in made] == [[], [], ["MugSuppByHook"], []]
    assert "MugSuppByPeg" not in r.concepts.values()


def test_a_placed_mug_lost_from_view_is_looked_for_on_the_floor_below_and_picked_up_again(reasoner):
    """Live: a mug fell off its hook out of view; the retry looked for it under its old id
    where it had been put, and failed with "no mask for object 'mug_22' in any view"."""
    r = reasoner
    r.positions = {"hook_1": (0.1, 0.05, 0.75), "mug_1": (0.0, -0.1, 0.0), "floor": (0.3, 0.0, 0.01)}
    _kinds, t = _solved_and_carried(r, Goal("h", "hang", ("mug_1", "hook_1")), Pose((0.1, 0.1, 0.7)))
    # mug_1 is never seen again; mug_7, new and low but far off, is not it
    r.register_objects({"mug_7": "mug"})
    r.positions["mug_7"] = (1.5, 0.0, 0.05)
    out = until(r, lambda o: o.decisions, batch("stillness mug_7 floor"), t + 0.1)
    (look,) = out.decisions
    p = dict(look.params)
    assert look.kind == "look_at" and look.object_id == "" and "floor" in out.goals[0].detail
    # the floor below where the pose put mug_1's seen point (0, -0.1, 0) -> (0.1, 0, 0.7)
    assert (p["x"], p["y"], p["z"]) == pytest.approx((0.1, 0.0, 0.01))
    assert p["elevation"] > 30 and p["distance"] > 0.5
    r.on_action_result(ActionResult(look.action_id, True))
    # seen from there: mug_9 on the floor 0.2 m from that point (and mug_7 again, unmoved)
    r.register_objects({"mug_9": "mug"})
    r.positions["mug_9"] = (0.25, 0.1, 0.05)
    out = until(r, lambda o: o.decisions, batch("contacts mug_9 floor", "stillness mug_7 floor"), t + 1.0)
    (again,) = out.decisions
    assert again.kind == "look_at" and again.object_id == "mug_9"  # the retry, from the floor
    assert out.goals[0].object_id == "mug_9" and "fell" in out.goals[0].detail


def test_a_mug_seen_falling_before_the_look_at_the_floor_is_found_there(reasoner):
    """Live (full96): the mug fell off the hook in view during the retreat and got its new
    id then; the search counted only ids new since its own look, and missed it on the floor."""
    r = reasoner
    r.positions = {"hook_1": (0.1, 0.05, 0.75), "mug_1": (0.0, -0.1, 0.0), "floor": (0.3, 0.0, 0.01)}
    _kinds, t = _solved_and_carried(r, Goal("h", "hang", ("mug_1", "hook_1")), Pose((0.1, 0.1, 0.7)))
    r.register_objects({"mug_9": "mug"})  # seen falling, then lying on the floor
    r.positions["mug_9"] = (0.25, 0.1, 0.05)
    out = until(r, lambda o: o.decisions, batch("contacts mug_9 floor"), t + 0.1)
    (search,) = out.decisions
    assert search.kind == "look_at" and "floor" in out.goals[0].detail
    r.on_action_result(ActionResult(search.action_id, True))
    out = until(r, lambda o: o.decisions, batch("contacts mug_9 floor"), t + 1.0)
    (again,) = out.decisions
    assert again.kind == "look_at" and again.object_id == "mug_9"
    assert out.goals[0].object_id == "mug_9" and "fell" in out.goals[0].detail


def test_a_lost_mug_not_found_on_the_floor_is_judged_as_before(reasoner):
    r = reasoner
    r.positions = {"hook_1": (0.1, 0.05, 0.75), "mug_1": (0.0, -0.1, 0.0)}
    _kinds, t = _solved_and_carried(r, Goal("h", "hang", ("mug_1", "hook_1")), Pose((0.1, 0.1, 0.7)))
    (search,) = until(r, lambda o: o.decisions, batch(), t + 0.1).decisions
    r.on_action_result(ActionResult(search.action_id, True))
    # a new mug near where it was put, not lower: not one that fell
    r.register_objects({"mug_9": "mug"})
    r.positions["mug_9"] = (0.1, 0.2, 0.68)
    out = until(r, lambda o: o.decisions, batch("stillness mug_9 floor"), t + 1.0)
    assert out.goals[0].object_id == "mug_1"
    (look,) = out.decisions  # back to verifying: the view from another side, once, of where
    # it was put (unseen since the release, its last sighting is where it was picked: live, the
    # head looked for a mug set on a table at the hook it came from)
    assert look.object_id == "" and "another side" in out.goals[0].detail
    assert tuple(dict(look.params)[k] for k in "xyz") == pytest.approx((0.1, 0.0, 0.7))


def test_a_mug_lost_after_its_release_is_looked_for_where_it_was_put(reasoner):
    """Live (full139): a mug set on a table lost its track; the looks from other sides and the
    retry's look went to its last sighting, the hook it had been taken from, and the retry found
    no mask for it. Not seen since the release, it is looked for where the pose put it, and a
    new mug seen there after the retry's look is taken for it."""
    r = reasoner
    r.positions = {"hook_1": (0.1, 0.05, 0.75), "mug_1": (0.0, -0.1, 0.0)}
    _kinds, t = _solved_and_carried(r, Goal("h", "hang", ("mug_1", "hook_1")), Pose((0.1, 0.1, 0.7)))
    looks = []
    for k in range(400):  # answer every action; perception reports nothing of the mug
        out = r.step(batch(), t + 0.1 + k / 100)
        for d in out.decisions:
            looks.append(d)
            r.on_action_result(ActionResult(d.action_id, True))
        if looks and "/look1_" in looks[-1].action_id:
            break
    retry_look = looks[-1]
    assert "/look1_" in retry_look.action_id, [d.action_id for d in looks]
    for d in looks:  # the search, both looks from other sides, the retry's look
        assert d.object_id == "" and d.kind == "look_at", d
    assert tuple(dict(retry_look.params)[k] for k in "xy") == pytest.approx((0.1, 0.0))
    r.register_objects({"mug_9": "mug"})
    r.positions["mug_9"] = (0.12, 0.02, 0.69)
    out = until(r, lambda o: o.goals[0].object_id == "mug_9", batch("stillness mug_9 floor"), t + 10)
    assert "mug_1 now seen as mug_9" in out.goals[0].detail


def test_a_wall_touched_only_at_its_side_holds_nothing_up_on_its_own(reasoner):
    """Live: a hanging mug's contact with its hook was hidden, it was seen touching the wall
    at its back, and Support(mug, wall) was believed for 100 s."""
    reasoner.register_objects({"wall": "Wall"})
    out = reasoner.step(batch("contacts mug_1 wall", "-below wall mug_1", "stillness mug_1 floor"), now=0.1)
    assert "support(mug_1,wall)" not in schemas(out)
    assert "unexplained(react(mug_1,up))" in out.belief.facts
    # nor without that evidence: a wall is a vertical surface; a peg, the sole candidate, is
    # taken (axiom 1)
    out = reasoner.step(batch("contacts mug_1 wall", "stillness mug_1 floor"), now=0.2)
    assert "support(mug_1,wall)" not in schemas(out)
    reasoner.register_objects({"peg_1": "Peg"})
    out = reasoner.step(batch("-contacts mug_1 wall", "contacts mug_1 peg_1", "stillness mug_1 floor"), now=0.3)
    assert "support(mug_1,peg_1)" in schemas(out)


def test_goals_look_from_the_configured_distance():
    r = Reasoner(ReasoningConfig(concept_after_iterations=1, goal_look_m=0.6))
    r.register_objects(OBJECTS)
    r.add_goal(Goal("h", "hang", ("mug_1", "hook_1")))
    (look,) = r.step(batch("contacts mug_1 gripper_1", "-moves_down mug_1"), 0.0).decisions
    assert dict(look.params)["distance"] == 0.6
    (look2,) = looked(r, look, 0.15)
    assert dict(look2.params)["distance"] == 0.6
    with pytest.raises(ValueError, match="goal_look_m"):
        ReasoningConfig(goal_look_m=0.05)

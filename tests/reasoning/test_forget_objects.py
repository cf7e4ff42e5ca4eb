"""Objects perception stops reporting are forgotten after a while (track ids are never reused:
without this the belief state, and each iteration's cost, would grow with the run's length)."""

from hanging.schema import Goal, Triple, TripleBatch
from services.reasoning.config import ReasoningConfig
from services.reasoning.core import Reasoner


def batch(*triples: tuple[str, str, str]) -> TripleBatch:
    return TripleBatch(0, 0.0, 0, tuple(Triple(*t) for t in triples))


def test_unreported_objects_are_forgotten_unless_believed_in_or_wanted():
    r = Reasoner(ReasoningConfig(forget_after_iterations=5))
    r.register_objects({"mug_1": "Mug", "mug_2": "Mug", "hook_1": "Hook", "hook_2": "Hook"})
    r.add_goal(Goal("g1", "check_support", ("mug_2", "hook_2")))  # mug_2 wanted while active
    # mug_1 hangs on hook_1 and is believed to; then nobody reports anything any more
    r.step(batch(("contacts", "mug_1", "hook_1"), ("stillness", "mug_1", "floor")), 0.0)
    for i in range(10):
        out = r.step(batch(("is_a", "mug_3", "Mug")), 0.1 * i)  # mug_3 stays in view
    assert "mug_3" in r.objects and "floor" in r.objects
    assert {"mug_2", "hook_2"} <= set(r.objects)  # the goal is still active
    # a belief persists until contradicted, and keeps its participants
    assert "support(mug_1,hook_1)" in {s.situation_id for s in out.belief.situations}
    assert {"mug_1", "hook_1"} <= set(r.objects)
    for _ in range(40):  # the check goal gives up; then its objects go too
        r.step(batch(("is_a", "mug_3", "Mug")), 2.0)
    assert "mug_2" not in r.objects and "hook_2" not in r.objects
    # an object reported again is simply registered again
    r.step(batch(("is_a", "mug_2", "Mug")), 3.0)
    assert r.objects["mug_2"] == "Mug"


def test_movable_queries_do_not_grow_with_ids_seen_long_ago():
    r = Reasoner(ReasoningConfig(forget_after_iterations=3))
    r.add_goal(Goal("explore", "learn_support"))
    for n in range(1, 30):  # a new track id every iteration, each seen once
        out = r.step(batch(("is_a", f"mug_{n}", "Mug")), float(n))
    asked = {q.subject for q in out.queries.queries if q.predicate == "contact"}
    assert "mug_29" in asked and "mug_1" not in asked
    assert len(asked) <= 5


def test_a_part_mentioned_before_its_is_a_in_the_same_batch_is_not_refused():
    # perception sorts its answers by query: contact triples come before the is_a ones
    r = Reasoner()
    r.restore_concepts({("Mug", "Hook"): "MugSuppByHook"})
    r.step(batch(("contacts", "mug_1_mugsuppbyhook", "hook_1"), ("is_a", "hook_1", "Hook"),
                 ("is_a", "mug_1", "Mug"), ("is_a", "mug_1_mugsuppbyhook", "MugSuppByHook")), 0.0)
    assert r.rejected == []
    assert r.objects["mug_1_mugsuppbyhook"] == "MugSuppByHook"

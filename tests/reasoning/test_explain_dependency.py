"""Explanations (hang why) and dependency queries on the belief graph."""

import pytest

from hanging.schema import BeliefState, Situation, Triple, TripleBatch
from services.reasoning.core import Reasoner
from services.reasoning.dependency import belief_graph, necessary, what_must_hold
from services.reasoning.explain import Explainer, atom_from_text


def hanging_reasoner():
    r = Reasoner()
    r.register_objects({"mug_1": "mug", "hook_1": "hook"})
    out = r.step(TripleBatch(0, 0.0, 0, (Triple("contacts", "mug_1", "hook_1"),
                                         Triple("stillness", "mug_1", "floor"))), 0.0)
    return r, out


def test_why_support_names_rule_16_and_its_facts():
    r, _ = hanging_reasoner()
    ex = Explainer(r.program).explain(r.last_facts, "support mug_1 hook_1")
    assert ex.holds
    (j,) = ex.because
    assert j.rule.file == "20_support.lp" and "(16)" in j.rule.comment
    assert "below(hook_1,mug_1)" in j.body and "-moves_dir(mug_1,down)" in j.body
    assert "20_support.lp" in ex.text()


def test_why_walks_back_to_perception_inputs():
    r, _ = hanging_reasoner()
    ex = Explainer(r.program)
    moves = ex.explain(r.last_facts, "-moves_dir(mug_1,down)")
    assert any("down_ev(mug_1,no)" in j.body for j in moves.because)
    tree = ex.explain_tree(r.last_facts, "support mug_1 hook_1", depth=5)
    assert "obs(stillness,mug_1,floor)" in tree  # the chain reaches the perception input
    assert "20_support.lp" in tree and "10_physics.lp" in tree
    contact = ex.explain(r.last_facts, "contact hook_1 mug_1")
    assert contact.because[0].body == ("ev(contact,hook_1,mug_1)",)
    obs = ex.explain(r.last_facts, "obs(contacts,mug_1,hook_1)")
    assert obs.inputs == ("obs(contacts,mug_1,hook_1)",)


def test_why_a_persisted_belief_shows_the_persistence_rule():
    r, _ = hanging_reasoner()
    r.step(TripleBatch(1, 0.1, 1, ()), 0.1)
    ex = Explainer(r.program).explain(r.last_facts, "support mug_1 hook_1")
    bodies = [j.body for j in ex.because]
    assert ("prev(support(mug_1,hook_1))", "not failed(support(mug_1,hook_1))") in bodies


def test_why_not_believed():
    r, _ = hanging_reasoner()
    ex = Explainer(r.program).explain(r.last_facts, "support hook_1 mug_1")
    assert not ex.holds and "not believed" in ex.text()
    with pytest.raises(ValueError):
        atom_from_text("-contacts mug_1 hook_1")


def test_mug_and_hook_stay_connected_by_either_contact_or_support():
    _, out = hanging_reasoner()
    dep = what_must_hold(out.belief, "mug_1", "hook_1")
    assert dep.connected and dep.vertices == () and dep.edges == ()


def test_necessary_vertices_and_edges_on_a_chain():
    # mug_1 on gripper_1 (contact + support), gripper_1 touching hook_1 by contact only
    belief = BeliefState(1, 0.0, (
        Situation("contact(gripper_1,mug_1)", "Contact",
                  (("ContactParticipant", "gripper_1"), ("ContactParticipant", "mug_1"))),
        Situation("support(mug_1,gripper_1)", "Support",
                  (("Supportee", "mug_1"), ("Supporter", "gripper_1"))),
        Situation("contact(gripper_1,hook_1)", "Contact",
                  (("ContactParticipant", "gripper_1"), ("ContactParticipant", "hook_1"))),
    ))
    dep = what_must_hold(belief, "mug_1", "hook_1")
    assert dep.vertices == ("gripper_1", "contact(gripper_1,hook_1)")
    assert dep.edges == (("gripper_1", "contact(gripper_1,hook_1)"),
                         ("contact(gripper_1,hook_1)", "hook_1"))
    g = belief_graph(belief)
    assert not necessary(g, "mug_1", "mug_1").vertices
    g.add_node("wall_1")
    assert not necessary(g, "mug_1", "wall_1").connected
    with pytest.raises(KeyError, match="table_9"):
        necessary(g, "mug_1", "table_9")

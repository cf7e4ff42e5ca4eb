"""Accepted goals survive a reasoner restart: journalled atomically, taken up again at start."""

import pytest

from hanging.bus import Runtime
from hanging.schema import Goal, TripleBatch
from services.reasoning.config import ReasoningConfig
from services.reasoning.goal_journal import GoalJournal


def test_journal_round_trip_and_unchanged_lists_are_not_rewritten(tmp_path):
    path = tmp_path / "goals" / "active.json"
    journal = GoalJournal(path)
    assert journal.load() == []
    goals = [Goal("g1", "hang", ("mug_1", "hook_2")), Goal("g2", "look", ("mug_1", "0.5", "30"))]
    journal.save(goals)
    stamp = path.stat().st_mtime_ns
    journal.save(goals)
    assert path.stat().st_mtime_ns == stamp
    assert GoalJournal(path).load() == goals


def test_unreadable_journal_is_ignored(tmp_path):
    path = tmp_path / "active.json"
    path.write_text('[{"goal_id": "g1", "kind": ')  # cut short
    assert GoalJournal(path).load() == []
    assert GoalJournal(None).load() == []


@pytest.mark.bus
def test_restarted_node_takes_up_accepted_goals_and_drops_finished_ones(tmp_path, peer_factory):
    from services.reasoning.node import ReasoningNode
    cfg = ReasoningConfig(grown_ontology_dir=str(tmp_path / "ontology"),
                          goal_journal=str(tmp_path / "active.json"), check_iterations=2)
    rt1 = Runtime(peer_factory(), "sim_0", "reasoning")
    first = ReasoningNode(rt1, cfg)
    with rt1.lock:  # as the bus calls it: handlers and timers run under the node lock
        first.on_goal(Goal("g1", "learn_support", ()), None)  # stands until done
        first.on_goal(Goal("g2", "check_support", ("mug_1", "hook_2")), None)
    assert {g.goal_id for g in GoalJournal(cfg.goal_journal).load()} == {"g1", "g2"}
    for _ in range(5):  # nothing perceived: the check goal gives up after check_iterations
        with rt1.lock:
            first.iterate(TripleBatch(frame_id=0, stamp=0.0, iteration=0))
    assert first.core.goals.runs["g2"].state != "active"
    assert [g.goal_id for g in GoalJournal(cfg.goal_journal).load()] == ["g1"]
    rt1.close()
    rt2 = Runtime(peer_factory(), "sim_0", "reasoning")
    try:
        second = ReasoningNode(rt2, cfg)  # the restart
        assert list(second.core.goals.runs) == ["g1"]
        assert second.core.goals.runs["g1"].phase == "start"
    finally:
        rt2.close()


@pytest.mark.bus
def test_a_look_at_a_forgotten_object_goes_where_it_was_last_seen(tmp_path, peer_factory):
    """The core forgets objects out of view for a while; their place is remembered (a hook
    does not move: a demo goal to hang on one seen two minutes before failed without it)."""
    import numpy as np

    from hanging.schema import Action, MaskSet, ObjectMask
    from services.reasoning.node import ReasoningNode
    cfg = ReasoningConfig(grown_ontology_dir=str(tmp_path / "ontology"), goal_journal=None,
                          forget_after_iterations=3)
    rt = Runtime(peer_factory(), "sim_0", "reasoning")
    try:
        node = ReasoningNode(rt, cfg)
        seen = ObjectMask("hook_1", "Hook", np.ones((4, 4), bool), position=(1.1, 0.15, 1.35))
        with rt.lock:
            node.on_masks(MaskSet(1, 0.0, (seen,)), None)
            for _ in range(10):
                node.iterate(TripleBatch(frame_id=0, stamp=0.0, iteration=0))
        assert "hook_1" not in node.core.objects  # forgotten by the core ...
        look = node.grounded(Action("a1", "look_at", "hook_1", params=(("distance", 0.45),)))
        assert dict(look.params)["x"] == 1.1 and look.object_id == ""  # ... not where it was
    finally:
        rt.close()


@pytest.mark.bus
def test_a_restarted_node_announces_what_it_had_learned_again_and_again(tmp_path, peer_factory,
                                                                        monkeypatch):
    """Concepts are a latched stream: part learning, restarting when a concept was created,
    hears of it at the next announcement, from a reasoner that was restarted as well. So is
    a finished goal's status, for a while."""
    from hanging import keys
    from hanging.schema import ConceptEvent, GoalStatus
    from hanging.testing import wait_until
    from services.reasoning import node as reasoning_node
    from services.reasoning.ontology_store import OntologyStore
    grown = OntologyStore(tmp_path / "ontology")
    saved = grown.add_concept("MugSuppByHook", "Mug", "Hook")
    monkeypatch.setattr(reasoning_node, "LATCH_S", 0.2)
    rt = Runtime(peer_factory(), "sim_0", "reasoning")
    node = reasoning_node.ReasoningNode(rt, ReasoningConfig(
        grown_ontology_dir=str(tmp_path / "ontology"), check_iterations=2))
    with rt.lock:
        node.on_goal(Goal("g1", "check_support", ("mug_1", "hook_2")), None)
        for _ in range(5):  # nothing perceived: the goal fails
            node.iterate(TripleBatch(frame_id=0, stamp=0.0, iteration=0))
    heard: list[ConceptEvent] = []
    ends: list[GoalStatus] = []
    listener = Runtime(peer_factory(), "sim_0", "part_learning")  # joins late
    listener.subscribe(keys.concepts("sim_0"), ConceptEvent, lambda ev, _e: heard.append(ev))
    listener.subscribe(keys.goal_status("sim_0"), GoalStatus, lambda st, _e: ends.append(st))
    try:
        assert wait_until(lambda: len(heard) >= 2 and len(ends) >= 2, timeout=10.0), (heard, ends)
        assert {(st.goal_id, st.state) for st in ends} == {("g1", "failed")}
        ev = heard[-1]
        assert (ev.concept, ev.supportee_class, ev.supporter_class) == ("MugSuppByHook", "Mug", "Hook")
        assert "hasSupporter some Hook" in ev.definition and ev.ontology_path == str(saved.resolve())
        assert node.core.concepts == {("Mug", "Hook"): "MugSuppByHook"}
    finally:
        rt.close()
        listener.close()

"""Each axiom (1)-(17) of the paper: a small set of facts, expected conclusions and
non-conclusions, on the full answer set of the shipped rules."""

import pytest

from services.reasoning import vocab as V
from services.reasoning.rules import RuleProgram


@pytest.fixture(scope="module")
def program():
    return RuleProgram()


CLASS_FACTS = "".join(f'sub("{c}","{p}").' for c, p in
                      {**V.UPPER_CLASSES, **V.OBJECT_CLASSES}.items())


def model(program, objects: dict[str, str], facts: str = "") -> set[str]:
    objs = {"floor": "Floor", **objects}
    text = CLASS_FACTS + "".join(f'entity({o}).cls({o},"{c}").' for o, c in objs.items())
    return {str(a) for a in program.solve(text + facts, shown_only=False)}


MUG = {"mug_1": "Mug"}
MUG_HOOK = {"mug_1": "Mug", "hook_1": "Hook"}
HANGING = "obs(contacts,mug_1,hook_1).obs(nmoves_down,mug_1)."


def test_axiom_2_3_gravity_from_the_floor_on_typical_objects_only(program):
    m = model(program, MUG_HOOK)
    assert {"gravity(grav(mug_1))", "force(grav(mug_1))", "dir(grav(mug_1),down)",
            "exerts(floor,grav(mug_1))", "affects(grav(mug_1),mug_1)"} <= m
    assert "gravity(grav(hook_1))" not in m  # a Fixed object is not pulled
    assert "gravity(grav(floor))" not in m


def test_axiom_1_force_on_object_has_exerter_or_is_flagged(program):
    # Not moving down, touching nothing: the upward reaction has no exerter to abduce.
    m = model(program, MUG, "obs(nmoves_down,mug_1).")
    assert "force(react(mug_1,up))" in m
    assert "unexplained(react(mug_1,up))" in m
    # Every other force in the model has an exerter.
    forces = {a[len("force("):-1] for a in m if a.startswith("force(")}
    exerted = {a[a.index(",") + 1:-1] for a in m if a.startswith("exerts(")}
    assert forces - exerted == {"react(mug_1,up)"}
    hanging = model(program, MUG_HOOK, HANGING)
    assert not any(a.startswith("unexplained(") for a in hanging)


def test_axiom_4_force_by_non_floor_means_contact_and_floor_is_exempt(program):
    m = model(program, MUG_HOOK, HANGING)
    assert "in_contact(hook_1,mug_1)" in m
    assert "in_contact(hook_1,region(mug_1,hook_1))" in m  # via the part (11)
    # Gravity from the floor acts at a distance: no contact from it, and no part of the floor
    # or of the mug is singled out for it.
    assert "in_contact(floor,mug_1)" not in m
    assert not any("region(floor,mug_1)" in a or "region(mug_1,floor)" in a for a in m)
    on_floor = model(program, MUG, "obs(contacts,mug_1,floor).")
    assert "in_contact(region(floor,mug_1),mug_1)" in on_floor  # contact forces do


def test_axiom_5_contact_means_mutual_forces(program):
    m = model(program, MUG_HOOK, "obs(contacts,mug_1,hook_1).")
    assert {"exerts(mug_1,push(mug_1,hook_1))", "affects(push(mug_1,hook_1),hook_1)",
            "exerts(hook_1,push(hook_1,mug_1))", "affects(push(hook_1,mug_1),mug_1)"} <= m
    assert not any(a.startswith("exerts(mug_1,push(mug_1,floor") for a in m)


def test_axiom_6_floor_pushes_up_only_through_contact(program):
    on_floor = model(program, MUG, "obs(contacts,mug_1,floor).obs(nmoves_down,mug_1).")
    assert "exerts(floor,react(mug_1,up))" in on_floor
    assert "in_contact(floor,mug_1)" in on_floor
    floating = model(program, MUG, "obs(nmoves_down,mug_1).")
    assert "exerts(floor,react(mug_1,up))" not in floating


def test_axiom_7_not_moving_down_means_opposite_force(program):
    m = model(program, MUG, "obs(nmoves_down,mug_1).")
    assert {"force(react(mug_1,up))", "dir(react(mug_1,up),up)",
            "affects(react(mug_1,up),mug_1)"} <= m
    assert "exerts(mug_1,react(mug_1,up))" not in m  # not exerted by itself
    falling = model(program, MUG, "obs(moves_down,mug_1).")
    assert "force(react(mug_1,up))" not in falling
    unknown = model(program, MUG)  # no evidence either way: no reaction assumed
    assert "force(react(mug_1,up))" not in unknown


def test_axiom_7_1_abduction_picks_the_sole_contact_or_the_one_seen_below(program):
    sole = model(program, MUG_HOOK, HANGING)
    assert "exerts(hook_1,react(mug_1,up))" in sole
    two = {"mug_1": "Mug", "hook_1": "Hook", "hook_2": "Hook"}
    ambiguous = model(program, two, HANGING + "obs(contacts,mug_1,hook_2).")
    assert not any(a.startswith("exerts(") and "react(mug_1,up)" in a for a in ambiguous)
    told = model(program, two, HANGING + "obs(contacts,mug_1,hook_2).obs(below,hook_1,mug_1).")
    assert "exerts(hook_1,react(mug_1,up))" in told
    assert "exerts(hook_2,react(mug_1,up))" not in told
    # a wall is a vertical surface (class knowledge): beside a hook, the hook pushes up;
    # alone, nothing does (the force stays unexplained)
    walled = {"mug_1": "Mug", "hook_1": "Hook", "wall_1": "Wall"}
    beside = model(program, walled, HANGING + "obs(contacts,mug_1,wall_1).")
    assert "exerts(hook_1,react(mug_1,up))" in beside
    assert "exerts(wall_1,react(mug_1,up))" not in beside
    alone = model(program, walled, HANGING.replace("hook_1", "wall_1"))
    assert "unexplained(react(mug_1,up))" in alone


def test_axiom_8_parts_of_typical_objects_are_typical(program):
    m = model(program, MUG_HOOK, HANGING)
    assert "has_part(mug_1,region(mug_1,hook_1))" in m
    assert "obj(region(mug_1,hook_1))" in m
    assert "obj(region(hook_1,mug_1))" not in m  # part of a Fixed hook


def test_axiom_9_upward_force_means_below(program):
    m = model(program, MUG_HOOK, HANGING)
    assert "below(hook_1,mug_1)" in m
    assert "below(mug_1,hook_1)" not in m
    assert "below(floor,mug_1)" not in m  # gravity points down, not up


def test_axioms_10_11_forces_act_through_parts(program):
    m = model(program, MUG_HOOK, "obs(contacts,mug_1,hook_1).")
    assert "exerts(region(hook_1,mug_1),push(hook_1,mug_1))" in m  # (10)
    assert "affects(push(hook_1,mug_1),region(mug_1,hook_1))" in m  # (11)
    assert "has_part(hook_1,region(hook_1,mug_1))" in m
    # parts are not split further (finite model)
    assert not any("region(region(" in a for a in m)


def test_axiom_12_13_support_has_roles_and_upward_force(program):
    m = model(program, MUG_HOOK, HANGING)
    assert "supportee(support(mug_1,hook_1),mug_1)" in m
    assert "supporter(support(mug_1,hook_1),hook_1)" in m
    assert {"exerts(hook_1,lift(hook_1,mug_1))", "dir(lift(hook_1,mug_1),up)",
            "affects(lift(hook_1,mug_1),mug_1)"} <= m


def test_axiom_14_supportee_moving_down_ends_a_believed_support(program):
    m = model(program, MUG_HOOK, "prev(support(mug_1,hook_1)).obs(moves_down,mug_1).")
    assert "fails(support(mug_1,hook_1),moves_down)" in m
    assert "holds(support(mug_1,hook_1))" not in m
    kept = model(program, MUG_HOOK, "prev(support(mug_1,hook_1)).")
    assert "holds(support(mug_1,hook_1))" in kept  # nothing contradicts it: it persists


def test_axiom_15_support_expectations_become_queries(program):
    m = model(program, MUG_HOOK, HANGING)
    assert 'query(relative_movement,mug_1,floor)' in m
    assert 'query(contact,mug_1,"")' in m
    assert not any(a.startswith("query(") and "hook_1" in a for a in m)


def test_axiom_16_diagnosis_needs_contact_below_and_not_moving_down(program):
    assert "holds(support(mug_1,hook_1))" in model(program, MUG_HOOK, HANGING)
    no_contact = model(program, MUG_HOOK, "obs(nmoves_down,mug_1).obs(below,hook_1,mug_1).")
    assert "holds(support(mug_1,hook_1))" not in no_contact
    falling = model(program, MUG_HOOK, "obs(contacts,mug_1,hook_1).obs(moves_down,mug_1).")
    assert "holds(support(mug_1,hook_1))" not in falling
    above = model(program, MUG_HOOK, HANGING + "obs(below,mug_1,hook_1).")
    assert "holds(support(mug_1,hook_1))" not in above  # the hook is seen above the mug
    # A Fixed object is never a supportee.
    fixed = model(program, MUG_HOOK, "obs(contacts,mug_1,hook_1).obs(nmoves_down,hook_1)."
                  "obs(below,mug_1,hook_1).")
    assert "holds(support(hook_1,mug_1))" not in fixed


def test_axiom_17_functional_part_concept(program):
    m = model(program, MUG_HOOK, HANGING)
    assert 'concept_instance(region(mug_1,hook_1),"Mug","Hook")' in m
    assert 'concept("Mug","Hook")' in m
    # Without support (falling mug touching the hook) there is no concept instance.
    falling = model(program, MUG_HOOK, "obs(contacts,mug_1,hook_1).obs(moves_down,mug_1).")
    assert not any(a.startswith("concept") for a in falling)
    # The hook's own part is not an instance (it is not a part of the supportee).
    assert 'concept_instance(region(hook_1,mug_1),"Mug","Hook")' not in m


def test_transportation_is_movement_plus_support(program):
    objs = {"mug_1": "Mug", "gripper_1": "Gripper"}
    carried = model(program, objs, "obs(contacts,mug_1,gripper_1).obs(nmoves_down,mug_1)."
                    "obs(departs,mug_1,floor).")
    assert "holds(transportation(mug_1,gripper_1))" in carried
    resting = model(program, objs, "obs(contacts,mug_1,gripper_1).obs(stillness,mug_1,floor).")
    assert "holds(support(mug_1,gripper_1))" in resting
    assert "holds(transportation(mug_1,gripper_1))" not in resting
    # The gripper (Fixed: moved by its actuators) is not supported by the mug it holds.
    assert "holds(support(gripper_1,mug_1))" not in carried


def test_the_program_has_one_answer_set_for_mutual_contacts(program):
    # Two mugs touching side by side on a table, both still: no even loop, one model,
    # and no mug is taken to support the other.
    objs = {"mug_1": "Mug", "mug_2": "Mug", "table_1": "Table"}
    m = model(program, objs, "obs(contacts,mug_1,mug_2).obs(contacts,mug_1,table_1)."
              "obs(contacts,mug_2,table_1).obs(stillness,mug_1,floor)."
              "obs(stillness,mug_2,floor).")
    assert "holds(support(mug_1,mug_2))" not in m and "holds(support(mug_2,mug_1))" not in m


def test_an_open_gripper_still_touching_what_it_let_go_holds_nothing_up(program):
    objs = {"mug_1": "Mug", "hook_1": "Hook", "gripper_1": "Gripper"}
    hung = "obs(contacts,mug_1,hook_1).obs(contacts,mug_1,gripper_1).obs(nmoves_down,mug_1)."
    # gripper closed (no fact): two things could hold the mug up, neither is taken
    assert "holds(support(mug_1,hook_1))" not in model(program, objs, hung)
    # the robot knows it opened its gripper: the hook holds the mug
    released = model(program, objs, hung + "open_gripper(gripper_1).")
    assert "holds(support(mug_1,hook_1))" in released
    assert "holds(support(mug_1,gripper_1))" not in released


def test_of_several_things_touching_a_mug_the_one_the_robot_put_it_on_holds_it_up(program):
    """A mug just hung on hook_1 also touches a piece of it seen as another hook and a hook
    part taken for a gripper (live): no sole candidate, no Support. The robot knows where it
    let go of the mug (placed_on): that one holds it up, and only while the mug is still."""
    objs = {"mug_1": "Mug", "hook_1": "Hook", "hook_2": "Hook", "gripper_1": "Gripper"}
    hung = "obs(contacts,mug_1,hook_1).obs(contacts,mug_1,hook_2).obs(contacts,mug_1,gripper_1)."
    still = hung + "obs(nmoves_down,mug_1)."
    assert "holds(support(mug_1,hook_1))" not in model(program, objs, still)
    placed = model(program, objs, still + "placed_on(mug_1,hook_1).")
    assert "holds(support(mug_1,hook_1))" in placed
    assert not {"holds(support(mug_1,hook_2))", "holds(support(mug_1,gripper_1))"} & placed
    # falling: no support, wherever it was put
    falling = model(program, objs, hung + "obs(moves_down,mug_1).placed_on(mug_1,hook_1).")
    assert "holds(support(mug_1,hook_1))" not in falling
    # not touching what it was put on: that does not hold it up
    apart = model(program, objs, "obs(contacts,mug_1,hook_2).obs(contacts,mug_1,gripper_1)."
                                 "obs(nmoves_down,mug_1).placed_on(mug_1,hook_1).")
    assert "holds(support(mug_1,hook_1))" not in apart

import time

from hanging.schema import GoalStatus
from services.demo.scenario import (COLLECT_BEARINGS_DEG, COLLECT_DISTANCES_M, COLLECT_ELEVATIONS_DEG,
                                    Scenario, ScenarioConfig, _distance, collect_look, mugs_on_hook)


def test_collection_looks_at_each_hook_from_each_side_then_from_the_next_distance():
    low, high = COLLECT_ELEVATIONS_DEG
    for targets in (1, 2, 3, 4, 6):
        rounds = len(COLLECT_BEARINGS_DEG) * len(COLLECT_DISTANCES_M)
        looks = [collect_look(i, targets, 0.55) for i in range(targets * rounds)]
        assert [h for h, _d, _b, _e in looks] == [i % targets for i in range(len(looks))]
        for hook in range(targets):  # every side from every distance, once each
            mine = [(round(d - 0.55, 3), b) for h, d, b, _e in looks if h == hook]
            assert sorted(mine) == sorted((d, b) for d in COLLECT_DISTANCES_M for b in COLLECT_BEARINGS_DEG)
            assert [d for d, _b in mine[:len(COLLECT_BEARINGS_DEG)]] == [0.0] * len(COLLECT_BEARINGS_DEG)
            # from the two heights in turn: each side from both within two rounds of sides
            heights = [e for h, _d, _b, e in looks if h == hook]
            assert all(a != b for a, b in zip(heights, heights[1:]))
            sides = 2 * len(COLLECT_BEARINGS_DEG)
            assert {(b, e) for h, _d, b, e in looks[:targets * sides] if h == hook} == \
                {(b, e) for b in COLLECT_BEARINGS_DEG for e in (low, high)}
        if targets > 1:  # and one hook from high while the next is seen from low
            assert looks[0][3] != looks[1][3]


def test_a_hook_is_taken_by_a_mug_seen_on_it_and_not_by_beliefs_about_unseen_mugs():
    positions = {"hook_1": (1.1, 0.15, 1.35), "mug_3": (1.05, 0.16, 1.22),  # 14 cm below it
                 "mug_2": (1.05, -0.15, 1.2), "mug_9": (1.05, 0.15, 1.25)}
    # mug_9 is an old id of a mug carried off: its beliefs persist, but it was not seen
    supports, contacts = [("mug_9", "hook_1")], [("hook_1", "mug_9")]
    assert mugs_on_hook("hook_1", {"mug_2"}, supports, contacts, positions) == []
    assert mugs_on_hook("hook_1", {"mug_2", "mug_3"}, supports, contacts, positions) == ["mug_3"]
    assert mugs_on_hook("hook_1", {"mug_9"}, supports, contacts, {}) == ["mug_9"]
    # a "mug" touching the hook and the floor is a mislabelled patch, not a mug on the hook
    assert mugs_on_hook("hook_1", {"mug_3"}, [], [("hook_1", "mug_3"), ("floor", "mug_3")], positions) == []
    # a "mug" seen above the hook (a piece of it mislabelled) is not hanging on it
    above = {**positions, "mug_3": (1.0, 0.16, 1.42)}
    assert mugs_on_hook("hook_1", {"mug_3"}, [], [], above) == []
    assert mugs_on_hook("hook_1", {"mug_3"}, [], [("hook_1", "mug_3")], above) == []  # touching it
    # ... nor believed held up by it (live, full143: an old id, matched to the hook's knob)
    assert mugs_on_hook("hook_1", {"mug_3"}, [("mug_3", "hook_1")], [], above) == []
    # a mug on the next hook, 30 cm away, does not take this one
    assert mugs_on_hook("hook_2", {"mug_3"}, [], [], {**positions, "hook_2": (1.1, 0.45, 1.2)}) == []


class _Room:
    """Stands in for the Observer: a look at a fixture from ``view_m`` sees everything within
    ``view_m`` of it (a wide look at one hook of a wall takes in its neighbours)."""

    def __init__(self, objects: dict, view_m: float):
        self.classes = {o: c for o, (c, _p) in objects.items()}
        self.positions = {o: p for o, (_c, p) in objects.items()}
        self.sightings = {o: [] for o in objects}
        self.view_m = view_m

    def see(self, *objects, frames: int = 50):
        for o in objects:
            self.sightings[o].extend([time.monotonic()] * frames)

    def look_at(self, target):
        at = self.positions[target]
        self.see(*[o for o, p in self.positions.items() if _distance(p, at) <= self.view_m])

    def seen_lately(self, cls, window_s):
        now = time.monotonic()
        return [o for o, ts in self.sightings.items()
                if self.classes[o] == cls and any(now - t <= window_s for t in ts)]

    def wait(self, predicate, _timeout):
        return predicate()


class _LookingScenario(Scenario):
    def __init__(self, room):
        super().__init__(None, room, ScenarioConfig(), say=lambda _m: None)
        self.looks = []

    def goal(self, kind, *args):
        self.looks.append(args)
        self.obs.look_at(args[0])
        return f"g{len(self.looks)}"

    def wait_goal(self, gid, timeout):
        return None


def test_after_a_reset_the_survey_sees_every_hook_and_table_again():
    wall = {f"hook_{i}": ("Hook", (1.1, y, 1.3)) for i, y in enumerate((-0.45, -0.15, 0.15, 0.45), 1)}
    room = _Room({**wall, "table_1": ("Table", (0.75, -0.55, 0.72)), "mug_1": ("Mug", (1.0, -0.45, 1.2)),
                  "hook_5": ("Hook", (1.0, -0.43, 1.3)),  # a duplicate track of hook_1
                  "hook_6": ("Hook", (0.8, 0.3, 1.1))},  # the gripper, taken for a hook twice
                 view_m=0.5)
    room.positions["hook_7"], room.classes["hook_7"] = (0.9, 0.1, 0.0), "Hook"  # floor taken for one
    room.sightings["hook_7"] = []
    room.see(*room.positions, frames=60)  # all seen before the reset
    room.sightings["hook_6"] = room.sightings["hook_6"][:2]
    room.sightings["hook_7"] = room.sightings["hook_7"][:13]
    time.sleep(0.01)
    since = time.monotonic()
    room.see("hook_1", "hook_2")  # in view after it: the two nearest the table
    sc = _LookingScenario(room)
    looked = sc.survey(since)
    assert set(wall) <= set(room.seen_lately("Hook", time.monotonic() - since))
    assert "hook_5" not in looked and "hook_6" not in looked and "hook_7" not in looked
    assert "table_1" in looked and looked[-1] == "table_1"  # the table was not in view
    assert len(looked) <= 3  # hook_1, hook_2 were in view; one wide look took in hook_3, hook_4
    dist = {"Hook": "1.00", "Table": "0.80"}  # from the robot's side (bearing 0)
    assert all(args[1:] == (dist[room.classes[args[0]]], "0", "0") for args in sc.looks)
    assert sc.survey(time.monotonic() - 1.0) == []  # all in view: nothing to look at


class _RoomWithSupports(_Room):
    """A room where looking at a table makes the agent believe the mugs on it stand there."""

    def __init__(self, objects, view_m, on_table):
        super().__init__(objects, view_m)
        self.on_table, self.supports = on_table, []

    def look_at(self, target):
        super().look_at(target)
        if self.classes[target] == "Table":
            self.supports = [(m, target) for m in self.on_table]

    def recent_supports(self, _window_s):
        return self.supports

    def latest_objects(self):
        return dict(self.classes)


def test_with_no_mug_believed_standing_the_tables_are_looked_at_first():
    room = _RoomWithSupports({"hook_1": ("Hook", (1.1, 0.15, 1.3)), "mug_1": ("Mug", (1.05, 0.15, 1.2)),
                              "table_1": ("Table", (0.75, -0.55, 0.72)),
                              "mug_2": ("Mug", (0.75, -0.5, 0.78))}, view_m=0.4, on_table=["mug_2"])
    room.see(*room.positions)
    room.sightings["mug_2"] = []  # the head has watched the hooks since: mug_2 not seen lately
    room.supports = [("mug_1", "hook_1")]
    sc = _LookingScenario(room)
    assert sc.standing_mugs() == ["mug_2"]
    assert [a[0] for a in sc.looks] == ["table_1"]
    assert sc.standing_mugs() == ["mug_2"] and len(sc.looks) == 1  # known now: no new look
    room.on_table, room.supports = [], [("mug_1", "hook_1")]  # nothing on the table: none
    assert sc.standing_mugs() == [] and len(sc.looks) == 2



def test_a_table_not_seen_for_minutes_is_still_looked_at_for_standing_mugs():
    room = _RoomWithSupports({"hook_1": ("Hook", (1.1, 0.15, 1.3)), "mug_1": ("Mug", (1.05, 0.15, 1.2)),
                              "table_1": ("Table", (0.75, -0.55, 0.72)),
                              "mug_2": ("Mug", (0.75, -0.5, 0.78))}, view_m=0.4, on_table=["mug_2"])
    long_ago = time.monotonic() - 2 * 300.0  # the part head trained for longer than the window
    room.sightings["table_1"] = [long_ago] * 50
    room.see("hook_1", "mug_1")
    room.supports = [("mug_1", "hook_1")]
    sc = _LookingScenario(room)
    assert sc.standing_mugs() == ["mug_2"] and [a[0] for a in sc.looks] == ["table_1"]


class _HangingScenario(_LookingScenario):
    """Hang goals whose hook, for ``unseen`` hooks, the goal's own looks did not see."""

    def __init__(self, room, unseen):
        super().__init__(room)
        self.unseen, self.hang_goals = unseen, []

    def goal(self, kind, *args):
        if kind == "hang":
            self.hang_goals.append(args)
            return f"g{len(self.hang_goals)}_hang"
        return super().goal(kind, *args)

    def wait_goal(self, gid, timeout):
        if "hang" not in gid:
            return None
        hook = self.hang_goals[-1][1]
        if hook in self.unseen:
            return GoalStatus(gid, "failed", "pose solver found no pose: input: unknown_supporter: "
                                             f"no mask for supporter {hook!r} in any view")
        return GoalStatus(gid, "succeeded", "Support holds")

    def _free_on_look(self, hook):
        self.obs.look_at(hook)
        return True

    def truth(self, *_args):
        return {}

    def sim_id(self, _perceived):
        return ""

    def snapshot(self, _name):
        pass


def test_a_hang_goal_that_did_not_see_its_hook_goes_on_to_the_next_free_hook():
    # (the room's hooks in the order the observer ranks them: the leg most seen)
    room = _RoomWithSupports({"hook_12": ("Hook", (1.0, -0.3, 0.44)), "hook_1": ("Hook", (1.1, 0.15, 1.3)),
                              "table_1": ("Table", (0.75, -0.55, 0.72)),
                              "mug_2": ("Mug", (0.75, -0.5, 0.78))}, view_m=0.4, on_table=["mug_2"])
    room.see("table_1", "mug_2")
    room.see("hook_12", frames=80)  # the table's leg, taken for a hook: the most seen
    room.see("hook_1")
    room.supports = [("mug_2", "table_1")]
    sc = _HangingScenario(room, unseen={"hook_12"})
    res = sc.hang_trial()
    assert [h for _m, h in sc.hang_goals] == ["hook_12", "hook_1"]
    assert res.target == "hook_1" and res.agent_state == "succeeded" and len(sc.trials) == 1
    # a hook that the goal saw but could not hang on is a failed trial, not a reason to move on
    sc2 = _HangingScenario(room, unseen=set())
    sc2.wait_goal = lambda gid, _t: GoalStatus(gid, "failed", "pose solver found no pose: no_overlap")
    res2 = sc2.hang_trial()
    assert len(sc2.hang_goals) == 1 and res2.agent_state == "failed"

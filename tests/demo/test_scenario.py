from services.demo.scenario import mugs_on_hook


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
    # a mug on the next hook, 30 cm away, does not take this one
    assert mugs_on_hook("hook_2", {"mug_3"}, [], [], {**positions, "hook_2": (1.1, 0.45, 1.2)}) == []

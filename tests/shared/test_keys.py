import pytest

from hanging import keys


def test_data_key_round_trip():
    k = keys.frames("sim_0", "head_cam")
    assert k == "hanging/@v1/sim_0/sim/pub/frame/head_cam"
    parsed = keys.parse_data_key(k)
    assert (parsed.robot, parsed.service, parsed.kind, parsed.subject, parsed.qualifier) == (
        "sim_0", "sim", "pub", "frame", "head_cam")


def test_alive_keys_are_outside_data_space():
    token = keys.alive_key("sim_0", "perception", "main")
    assert keys.parse_alive_key(token) == ("sim_0", "perception", "main")
    with pytest.raises(ValueError, match="liveliness"):
        keys.parse_data_key(token)


@pytest.mark.parametrize("bad", ["Sim", "sim-0", "", "a/b", "1abc", "**"])
def test_bad_chunks_rejected(bad):
    with pytest.raises(ValueError):
        keys.data_key(bad, "sim", "pub", "frame")


def test_unknown_kind_rejected():
    with pytest.raises(ValueError, match="kind"):
        keys.data_key("sim_0", "sim", "stream", "frame")


def test_every_documented_key_is_in_keyspace_doc():
    from pathlib import Path
    doc = (Path(__file__).resolve().parents[2] / "docs" / "keyspace.md").read_text()
    for fn in (keys.frames, keys.ground_truth, keys.sim_action, keys.queries, keys.triples,
               keys.masks, keys.beliefs, keys.goals, keys.goal_status, keys.concepts,
               keys.models, keys.solve):
        tail = fn("sim_0").split("/sim_0/", 1)[1]
        assert tail in doc, f"{tail} missing from docs/keyspace.md"


def test_keyspace_doc_is_generated_from_the_registry():
    import importlib.util
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    spec = importlib.util.spec_from_file_location("gen_keyspace", root / "tools" / "gen_keyspace.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert (root / "docs" / "keyspace.md").read_text() == gen.render(), \
        "docs/keyspace.md is stale: run python tools/gen_keyspace.py"


def test_registry_types_are_wire_types():
    from hanging.schema import MESSAGE_TYPES
    from hanging.subjects import SUBJECTS, type_for_key
    for sub in SUBJECTS:
        assert MESSAGE_TYPES[sub.message.__name__] is sub.message
        assert type_for_key(sub.build("sim_0")) is sub.message

"""bench.run writes its report (no timing is asserted: benchmarks are not tests)."""

import json

from services.reasoning import bench


def test_bench_runs_and_writes_json(tmp_path):
    out = tmp_path / "reasoning.json"
    report = bench.run(str(out), sizes=(5, 20), iterations=3, pellet=False)
    assert json.loads(out.read_text()) == report
    rows = report["results"]
    assert [r["objects"] for r in rows] == [6, 21]
    assert all(r["clingo"]["situations"] > 0 for r in rows)


def test_bench_scene_has_every_kind_of_pair():
    objects, (first, second) = bench.scene(20)
    assert {"Mug", "Hook", "Gripper"} <= set(objects.values())
    assert any(t.predicate == "moves_down" and not t.negated for t in first)
    assert not any(t.predicate == "contacts" for t in second)

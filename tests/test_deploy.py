"""deploy/ files agree with the service graph."""

from pathlib import Path

import yaml

from services.supervisor.core import load_graph

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"


def test_compose_runs_exactly_the_graph_services_plus_a_router():
    graph = load_graph(DEPLOY / "graph.yml")
    compose = yaml.safe_load((DEPLOY / "compose.yml").read_text())
    assert set(compose["services"]) == {s.name for s in graph.services} | {"router"}


def test_graph_modules_exist():
    import importlib.util
    for spec in load_graph(DEPLOY / "graph.yml").services:
        module = spec.argv[-1]
        assert importlib.util.find_spec(module) is not None, f"{module} not found"


def test_zenoh_configs_parse():
    import zenoh
    for f in (DEPLOY / "zenoh").glob("*.json5"):
        zenoh.Config.from_file(str(f))

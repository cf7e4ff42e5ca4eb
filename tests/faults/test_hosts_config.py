"""The graph's `hosts:` section (which services run where) and deploy/compose.hosts.yml agree."""

from pathlib import Path

import pytest
import yaml

from services.supervisor.core import GraphError, load_graph
from services.supervisor.runner import Supervisor

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def test_compose_hosts_file_has_the_graph_split():
    graph = load_graph(DEPLOY / "graph.yml")
    assert graph.hosts, "graph.yml has no hosts: section"
    services = yaml.safe_load((DEPLOY / "compose.hosts.yml").read_text())["services"]
    for host in graph.hosts:
        router = f"router_{host.name}"
        assert router in services, router
        assert host.name in services[router]["networks"]
        on_host = {n for n, s in services.items() if n != router and s.get("networks") == [host.name]}
        assert on_host == set(host.services), host.name
        for name in host.services:
            env = services[name]["environment"]
            assert env["HANGING_ZENOH_CONNECT"] == f"tcp/{router}:7447", name
            assert env["HANGING_ZENOH_MODE"] == "client", name
        # a host whose router links to another's in the graph does so in compose too
        assert ("--connect" in services[router]["command"]) == bool(host.connect), router


def test_a_host_runs_its_services_as_clients_of_its_own_router():
    graph = load_graph(DEPLOY / "graph.yml")
    h1, h2 = graph.for_host("h1"), graph.for_host("h2")
    assert {s.name for s in h1.services} | {s.name for s in h2.services} == \
        {s.name for s in graph.services}
    sup = Supervisor(h2)
    assert set(sup.children) == {"router"} | {f"{s.name}/main" for s in h2.services}
    router = sup.children["router"].argv
    assert router[router.index("--listen") + 1] == h2.router_listen
    assert router[router.index("--connect") + 1] == h2.router_connect[0]
    argv = sup.children["reasoning/main"].argv
    assert argv[argv.index("--mode") + 1] == "client"
    assert argv[argv.index("--connect") + 1] == h2.router_listen
    with pytest.raises(GraphError, match="no host 'h3'"):
        graph.for_host("h3")


@pytest.mark.parametrize("hosts, message", [
    ("h1: {services: [sim], listen: [tcp/127.0.0.1:7447]}", r"\['tiny'\] run on no host"),
    ("h1: {services: [sim, tiny, nope], listen: [tcp/127.0.0.1:7447]}", "'nope' is not a service"),
    ("h1: {services: [sim, tiny], listen: [tcp/127.0.0.1:7447]}\n  "
     "h2: {services: [tiny], listen: [tcp/127.0.0.1:7448]}", "'tiny' already runs on h1"),
    ("h1: {services: [sim, tiny], listen: []}", "needs at least one endpoint"),
    ("h1: {services: [sim, tiny], listen: [7447]}", "hosts.h1.listen: expected a list"),
    ("h1: {services: [sim, tiny], listen: [tcp/127.0.0.1:7447], port: 1}", "unknown keys"),
])
def test_bad_hosts_sections_are_refused_by_name(tmp_path, hosts, message):
    path = tmp_path / "g.yml"
    path.write_text("services:\n  sim: {module: services.sim.main}\n  tiny: {module: x}\n"
                    f"hosts:\n  {hosts}\n")
    with pytest.raises(GraphError, match=message):
        load_graph(path)

"""Dependency queries on the belief graph (networkx).

The belief graph has a node per entity and per reified situation, and an edge from each
situation to each participant (labelled with the role), plus ``has_part`` edges. A
dependency query asks which vertices and edges lie on *every* path between two entities:
what must keep holding for them to stay connected (for the mug to stay related to the hook).

Method: any one path must contain every necessary vertex and edge, so only the vertices and
edges of one shortest path are candidates. An edge on a simple path is necessary exactly when
it is a bridge; a vertex is necessary when removing it disconnects the two ends (articulation
points are checked that way, since a cut vertex on the path may separate other parts).
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx

from hanging.schema import BeliefState


@dataclass(frozen=True, slots=True)
class Dependency:
    source: str
    target: str
    connected: bool
    vertices: tuple[str, ...]  # necessary vertices, in path order, ends excluded
    edges: tuple[tuple[str, str], ...]  # necessary edges, in path order


def belief_graph(belief: BeliefState) -> nx.Graph:
    g = nx.Graph()
    for s in belief.situations:
        g.add_node(s.situation_id, kind="situation", schema=s.schema)
        for role, participant in s.roles:
            g.add_node(participant, kind=g.nodes.get(participant, {}).get("kind", "entity"))
            g.add_edge(s.situation_id, participant, role=role)
    for fact in belief.facts:
        if fact.startswith("has_part("):
            whole, part = fact[len("has_part("):-1].split(",", 1)
            g.add_edge(whole, part, role="hasPart")
    return g


def necessary(graph: nx.Graph, source: str, target: str) -> Dependency:
    for node in (source, target):
        if node not in graph:
            raise KeyError(f"{node!r} is not in the belief graph")
    if source == target:
        return Dependency(source, target, True, (), ())
    if not nx.has_path(graph, source, target):
        return Dependency(source, target, False, (), ())
    path = nx.shortest_path(graph, source, target)
    bridges = {frozenset(e) for e in nx.bridges(graph)}
    edges = tuple((u, v) for u, v in zip(path, path[1:]) if frozenset((u, v)) in bridges)
    cut = set(nx.articulation_points(graph))
    vertices = tuple(v for v in path[1:-1] if v in cut and not _connected_without(
        graph, v, source, target))
    return Dependency(source, target, True, vertices, edges)


def what_must_hold(belief: BeliefState, source: str, target: str) -> Dependency:
    return necessary(belief_graph(belief), source, target)


def _connected_without(graph: nx.Graph, removed: str, a: str, b: str) -> bool:
    view = nx.restricted_view(graph, [removed], [])
    return nx.has_path(view, a, b)

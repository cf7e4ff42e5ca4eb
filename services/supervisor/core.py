"""Supervisor core (pure): the service graph file and the restart policy.

The graph (``deploy/graph.yml``) is data: which services run, with which config, how many
instances. The restart policy is exponential back-off that resets after a child has stayed
up for ``reset_after_s``. Nothing here starts processes; ``runner.py`` does.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import yaml


class GraphError(ValueError):
    pass


@dataclass(frozen=True, slots=True)
class ServiceSpec:
    name: str  # the service name on the bus (sim, perception, ...)
    argv: tuple[str, ...]  # the command, without bus flags
    instances: int = 1
    config: str = ""  # a TOML file passed as --config
    env: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True, slots=True)
class HostSpec:
    """One machine of a multi-host deployment: its services and its router's links."""

    name: str
    services: tuple[str, ...]
    listen: tuple[str, ...]  # the host's router endpoints; its services use the first
    connect: tuple[str, ...] = ()  # other hosts' routers this one links to


@dataclass(frozen=True, slots=True)
class Graph:
    robot: str
    router_listen: str  # the endpoint the services (and the supervisor) connect to
    services: tuple[ServiceSpec, ...]
    path: str = ""
    hosts: tuple[HostSpec, ...] = ()
    router_also_listen: tuple[str, ...] = ()  # more endpoints of the router (other hosts)
    router_connect: tuple[str, ...] = ()  # other routers to link with
    service_mode: str = ""  # "" = the services' default (peer); "client" on a host subset

    def for_host(self, name: str) -> Graph:
        """The part of the graph that runs on host ``name``: its services, its router's links.

        Services of a host connect to their own router as clients: every sample between
        hosts goes router to router, never peer to peer across machines.
        """
        host = next((h for h in self.hosts if h.name == name), None)
        if host is None:
            known = ", ".join(h.name for h in self.hosts) or "none"
            raise GraphError(f"{self.path}: no host {name!r} (hosts: {known})")
        return replace(self, services=tuple(s for s in self.services if s.name in host.services),
                       router_listen=host.listen[0], router_also_listen=host.listen[1:],
                       router_connect=host.connect, service_mode="client")

    def children(self) -> list[tuple[str, str]]:
        """(service, instance) of every process to run."""
        out = []
        for spec in self.services:
            for i in range(spec.instances):
                out.append((spec.name, "main" if spec.instances == 1 else f"i{i}"))
        return out

    def spec(self, name: str) -> ServiceSpec:
        for s in self.services:
            if s.name == name:
                return s
        raise KeyError(name)


def load_graph(path: str | Path) -> Graph:
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise GraphError(f"{p}: {exc}") from None
    if not isinstance(data, dict):
        raise GraphError(f"{p}: expected a mapping at top level")
    robot = data.get("robot", "sim_0")
    router = (data.get("router") or {}).get("listen", "tcp/127.0.0.1:7447")
    services = []
    raw_services = data.get("services")
    if not isinstance(raw_services, dict) or not raw_services:
        raise GraphError(f"{p}: services: expected a non-empty mapping of name -> spec")
    for name, raw in raw_services.items():
        where = f"{p}: services.{name}"
        if not isinstance(raw, dict):
            raise GraphError(f"{where}: expected a mapping")
        unknown = set(raw) - {"module", "command", "instances", "config", "env"}
        if unknown:
            raise GraphError(f"{where}: unknown keys {sorted(unknown)}")
        if "module" in raw:
            argv = (sys.executable, "-m", str(raw["module"]))
        elif "command" in raw and isinstance(raw["command"], list):
            argv = tuple(str(a) for a in raw["command"])
        else:
            raise GraphError(f"{where}: needs 'module' or 'command' (a list)")
        instances = raw.get("instances", 1)
        if not isinstance(instances, int) or instances < 1:
            raise GraphError(f"{where}.instances: expected an integer >= 1")
        env = raw.get("env") or {}
        if not isinstance(env, dict):
            raise GraphError(f"{where}.env: expected a mapping")
        services.append(ServiceSpec(name=name, argv=argv, instances=instances,
                                    config=str(raw.get("config", "")),
                                    env=tuple((str(k), str(v)) for k, v in env.items())))
    hosts = _load_hosts(data.get("hosts"), {s.name for s in services}, p)
    return Graph(robot=robot, router_listen=router, services=tuple(services), path=str(p),
                 hosts=hosts)


def _endpoints(raw, where: str) -> tuple[str, ...]:
    if not isinstance(raw, list) or not all(isinstance(e, str) and "/" in e for e in raw):
        raise GraphError(f"{where}: expected a list of endpoints like tcp/10.0.0.1:7447")
    return tuple(raw)


def _load_hosts(raw, service_names: set[str], p: Path) -> tuple[HostSpec, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, dict) or not raw:
        raise GraphError(f"{p}: hosts: expected a mapping of host name -> spec")
    hosts, placed = [], {}
    for name, spec in raw.items():
        where = f"{p}: hosts.{name}"
        if not isinstance(spec, dict):
            raise GraphError(f"{where}: expected a mapping")
        unknown = set(spec) - {"services", "listen", "connect"}
        if unknown:
            raise GraphError(f"{where}: unknown keys {sorted(unknown)}")
        services = spec.get("services")
        if not isinstance(services, list) or not services:
            raise GraphError(f"{where}.services: expected a non-empty list of service names")
        for s in services:
            if s not in service_names:
                raise GraphError(f"{where}.services: {s!r} is not a service of the graph")
            if s in placed:
                raise GraphError(f"{where}.services: {s!r} already runs on {placed[s]}")
            placed[s] = name
        listen = _endpoints(spec.get("listen"), f"{where}.listen")
        if not listen:
            raise GraphError(f"{where}.listen: needs at least one endpoint")
        connect = _endpoints(spec.get("connect", []), f"{where}.connect")
        hosts.append(HostSpec(str(name), tuple(services), listen, connect))
    missing = service_names - set(placed)
    if missing:
        raise GraphError(f"{p}: hosts: {sorted(missing)} run on no host")
    return tuple(hosts)


@dataclass(frozen=True, slots=True)
class RestartPolicy:
    initial_s: float = 0.5
    factor: float = 2.0
    max_s: float = 10.0
    reset_after_s: float = 30.0


@dataclass
class ChildState:
    """What the supervisor knows of one child process."""

    name: str
    starts: int = 0
    pid: int | None = None
    started_at: float | None = None
    alive: bool = False  # its liveliness token is present
    last_exit: int | None = None
    exited_at: float | None = None
    backoff_s: float = 0.0
    next_start_at: float = 0.0
    history: list[str] = field(default_factory=list)

    def on_exit(self, code: int, now: float, policy: RestartPolicy) -> float:
        """Record an exit and return the delay before the restart."""
        uptime = now - (self.started_at or now)
        if uptime >= policy.reset_after_s or self.backoff_s == 0.0:
            self.backoff_s = policy.initial_s
        else:
            self.backoff_s = min(self.backoff_s * policy.factor, policy.max_s)
        self.pid, self.alive, self.last_exit, self.exited_at = None, False, code, now
        self.next_start_at = now + self.backoff_s
        self.history.append(f"exit {code} after {uptime:.1f} s, restart in {self.backoff_s:.1f} s")
        return self.backoff_s

    def on_start(self, pid: int, now: float) -> None:
        self.pid, self.started_at, self.alive = pid, now, False
        self.starts += 1

    def due(self, now: float) -> bool:
        return self.pid is None and now >= self.next_start_at

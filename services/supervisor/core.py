"""Supervisor core (pure): the service graph file and the restart policy.

The graph (``deploy/graph.yml``) is data: which services run, with which config, how many
instances. The restart policy is exponential back-off that resets after a child has stayed
up for ``reset_after_s``. Nothing here starts processes; ``runner.py`` does.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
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
class Graph:
    robot: str
    router_listen: str
    services: tuple[ServiceSpec, ...]
    path: str = ""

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
    return Graph(robot=robot, router_listen=router, services=tuple(services), path=str(p))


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

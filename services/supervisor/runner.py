"""The supervisor process: start the router and every service, watch, restart, stop all.

Each service is its own OS process. Readiness is the service's liveliness token (no other
barrier). A crashed child is restarted with back-off and the supervisor says so. On
SIGTERM/SIGINT every child gets SIGTERM, then SIGKILL after a grace period; children also get
SIGTERM from the kernel if the supervisor itself dies (PR_SET_PDEATHSIG), so none is orphaned.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from hanging import keys
from hanging.bus import BusConfig, Runtime, open_session

from .core import ChildState, Graph, RestartPolicy

log = logging.getLogger("hanging.supervisor")

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """Runs in the child between fork and exec: ask the kernel for SIGTERM if we're orphaned."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass
    os.setpgid(0, 0)  # own process group: a Ctrl-C in the terminal reaches only the supervisor


@dataclass
class Child:
    name: str
    service: str
    instance: str
    argv: list[str]
    env: dict[str, str]
    state: ChildState
    proc: subprocess.Popen | None = None
    log_file: object | None = None


@dataclass
class Supervisor:
    graph: Graph
    policy: RestartPolicy = field(default_factory=RestartPolicy)
    extra_env: dict[str, str] = field(default_factory=dict)
    log_dir: Path | None = None
    grace_s: float = 5.0
    children: dict[str, Child] = field(default_factory=dict)
    restarts: int = 0

    def __post_init__(self) -> None:
        g = self.graph
        bus_flags = ["--connect", g.router_listen, "--robot", g.robot]
        if g.service_mode:
            bus_flags += ["--mode", g.service_mode]
        router = [sys.executable, "-m", "hanging.router"]
        for ep in (g.router_listen, *g.router_also_listen):
            router += ["--listen", ep]
        for ep in g.router_connect:
            router += ["--connect", ep]
        self._add("router", "router", "main", router, {})
        for service, instance in self.graph.children():
            spec = self.graph.spec(service)
            argv = list(spec.argv) + bus_flags + ["--instance", instance]
            if spec.config:
                argv += ["--config", spec.config]
            self._add(f"{service}/{instance}", service, instance, argv, dict(spec.env))

    def _add(self, name, service, instance, argv, env) -> None:
        self.children[name] = Child(name, service, instance, argv, env, ChildState(name))

    # --- process control ------------------------------------------------------------------
    def start_child(self, child: Child, now: float) -> None:
        # torch's OpenMP threads wait passively: spinning on 2 shared cores starves the others
        # (services/perception/__init__.py has the measurements); the environment may override
        env = {"OMP_WAIT_POLICY": "PASSIVE", **os.environ, **self.extra_env, **child.env}
        out = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            out = open(self.log_dir / f"{child.name.replace('/', '.')}.log", "ab")
            child.log_file = out
        child.proc = subprocess.Popen(child.argv, env=env, stdout=out, stderr=out,
                                      stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        child.state.on_start(child.proc.pid, now)
        log.info("started %s (pid %d)", child.name, child.proc.pid)

    def poll(self, now: float) -> None:
        """Reap exited children and start those whose back-off has passed."""
        for child in self.children.values():
            if child.proc is not None and child.proc.poll() is not None:
                code = child.proc.returncode
                delay = child.state.on_exit(code, now, self.policy)
                child.proc = None
                self.restarts += 1
                log.warning("%s exited with %s; restarting in %.1f s", child.name, code, delay)
            if child.proc is None and child.state.due(now):
                self.start_child(child, now)

    def on_liveliness(self, key: str, present: bool) -> None:
        try:
            _robot, service, instance = keys.parse_alive_key(key)
        except ValueError:
            return
        child = self.children.get(f"{service}/{instance}")
        if child is not None and child.state.alive != present:
            child.state.alive = present
            if present and child.state.exited_at is not None:
                log.warning("%s recovered %.1f s after it exited", child.name,
                            time.monotonic() - child.state.exited_at)
                child.state.exited_at = None
            else:
                log.info("%s is %s", child.name, "alive" if present else "gone")

    def all_alive(self) -> bool:
        return all(c.state.alive for n, c in self.children.items() if n != "router")

    def stop_all(self) -> None:
        # Services first, router last, so services can undeclare their tokens cleanly.
        order = [c for n, c in self.children.items() if n != "router"] + [self.children["router"]]
        for child in order:
            if child.proc is not None and child.proc.poll() is None:
                child.proc.terminate()
        deadline = time.monotonic() + self.grace_s
        for child in order:
            if child.proc is None:
                continue
            try:
                child.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s ignored SIGTERM; killing", child.name)
                child.proc.kill()
                child.proc.wait()
            child.proc = None
            if child.log_file is not None:
                child.log_file.close()


def run(graph: Graph, stop: threading.Event, extra_env: dict[str, str] | None = None,
        log_dir: Path | None = None, ready_timeout_s: float = 120.0,
        on_ready=None) -> int:
    sup = Supervisor(graph, extra_env=extra_env or {}, log_dir=log_dir)
    sup.start_child(sup.children["router"], time.monotonic())
    bus = BusConfig(mode=graph.service_mode or "peer", connect=(graph.router_listen,),
                    robot=graph.robot)
    if graph.service_mode == "client":
        bus = replace(bus, listen=())
    t0 = time.monotonic()
    announced = False
    try:
        with open_session(bus) as session:
            runtime = Runtime(session, graph.robot, "supervisor")

            def on_token(sample):
                import zenoh  # the supervisor node is an adapter: it may speak Zenoh
                sup.on_liveliness(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

            session.liveliness().declare_subscriber(keys.alive_pattern(graph.robot), on_token,
                                                    history=True)
            runtime.counters.extra["children"] = len(sup.children) - 1
            runtime.start()
            while not stop.is_set():
                now = time.monotonic()
                sup.poll(now)
                runtime.counters.extra["restarts"] = sup.restarts
                if not announced and sup.all_alive():
                    announced = True
                    log.info("all %d services alive after %.1f s", len(sup.children) - 1, now - t0)
                    if on_ready is not None:
                        on_ready(sup)
                elif not announced and now - t0 > ready_timeout_s:
                    missing = [n for n, c in sup.children.items() if n != "router" and not c.state.alive]
                    log.error("not alive after %.0f s: %s", ready_timeout_s, ", ".join(missing))
                    announced = True
                stop.wait(0.1)
            runtime.close()
    finally:
        sup.stop_all()
        log.info("all services stopped")
    return 0


def wait_alive(session, robot: str, children: list[tuple[str, str]], timeout_s: float) -> list[str]:
    """Wait until every (service, instance) has its liveliness token, wherever it runs (other
    hosts included); return the names still missing after ``timeout_s`` (empty: all alive)."""
    want = {keys.alive_key(robot, s, i): f"{s}/{i}" for s, i in children}
    deadline = time.monotonic() + timeout_s
    while True:
        seen = {str(r.ok.key_expr) for r in session.liveliness().get(keys.alive_pattern(robot),
                                                                      timeout=2.0)
                if r.ok is not None}
        missing = sorted(name for key, name in want.items() if key not in seen)
        if not missing or time.monotonic() >= deadline:
            return missing
        time.sleep(0.5)

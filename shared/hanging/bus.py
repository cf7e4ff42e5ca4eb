"""The only module that opens Zenoh sessions, plus the runtime every service node stands on.

``BusConfig`` says how to reach the bus. The embedded default needs no external program: the
supervisor starts a router on ``tcp/127.0.0.1:7447`` (``hanging.router``), services open peer
sessions that connect to it and listen on loopback only, multicast scouting is off.
``--connect tcp/host:port`` (or ``HANGING_ZENOH_CONNECT``) points them elsewhere.

``Runtime`` gives a node: typed publishers, typed subscriptions (latest-only for frames, FIFO
for everything else), typed queryables and requests, a liveliness token, ServiceStatus at
1 Hz, counted and rate-limited logging of every malformed sample, and a clean stop on
SIGTERM/SIGINT. Node handlers run one at a time under ``Runtime.lock``, so a core needs no
locking of its own. A handler that has not returned within ``handler_deadline_s`` wedges the
node (every other handler waits on the lock), so the watchdog logs every thread's stack and
ends the process with WEDGED_EXIT_CODE: the supervisor restarts it. (Live, a pose solve once
never returned; the solver answered nothing for the rest of the demo.)
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import zenoh

from . import keys
from .codec import MAX_PAYLOAD_BYTES, DecodeError, decode_envelope, encode
from .schema import ServiceStatus

log = logging.getLogger("hanging.bus")

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
# Longer than anything a handler does on purpose (a scene reset with mesh decomposition, a
# model load, a 15 s pose solve); WEDGED_EXIT_CODE is EX_SOFTWARE
HANDLER_DEADLINE_S = 120.0
WEDGED_EXIT_CODE = 70


@dataclass(frozen=True, slots=True)
class BusConfig:
    mode: str = "peer"  # "peer" | "client" | "router"
    connect: tuple[str, ...] = (DEFAULT_ROUTER,)
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    config_file: str = ""  # a Zenoh JSON5 config file; flags below override it
    overrides: tuple[tuple[str, str], ...] = ()  # (zenoh config key, JSON5 value)
    multicast_scouting: bool = False
    robot: str = "sim_0"


def router_config(listen: str = DEFAULT_ROUTER, robot: str = "sim_0") -> BusConfig:
    return BusConfig(mode="router", connect=(), listen=(listen,), robot=robot)


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    """Build the Zenoh config: the file (if any), then every field this BusConfig sets.

    An empty ``mode`` / ``connect`` / ``listen`` leaves the file's value (or Zenoh's default).
    """
    conf = zenoh.Config.from_file(cfg.config_file) if cfg.config_file else zenoh.Config()
    if cfg.mode:
        conf.insert_json5("mode", json.dumps(cfg.mode))
    if cfg.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    if cfg.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    elif cfg.mode == "peer" and not cfg.config_file:
        # Zenoh's peer default listens on every interface; ours stays on loopback.
        conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    if cfg.mode in ("peer", "client"):
        # Keep retrying the router forever: a service started before it, or left behind
        # when it crashed, reconnects by itself once it is back.
        conf.insert_json5("connect/timeout_ms", "-1")
        conf.insert_json5("connect/exit_on_failure", "false")
    for key, value in cfg.overrides:
        conf.insert_json5(key, value)
    return conf


def open_session(cfg: BusConfig) -> zenoh.Session:
    """Open a Zenoh session; use it as ``with open_session(cfg) as session:``."""
    zenoh.init_log_from_env_or("error")
    return zenoh.open(zenoh_config(cfg))


class RateLimitedLog:
    """Log the first occurrence of each kind of problem, then at most once per period."""

    def __init__(self, logger: logging.Logger, period_s: float = 5.0):
        self._log, self._period = logger, period_s
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warning(self, kind: str, message: str) -> None:
        now = time.monotonic()
        if now - self._last.get(kind, -1e9) >= self._period:
            extra = self._suppressed.pop(kind, 0)
            more = f" (+{extra} similar suppressed)" if extra else ""
            self._log.warning("%s%s", message, more)
            self._last[kind] = now
        else:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1


@dataclass
class Counters:
    received: int = 0
    published: int = 0
    decode_errors: int = 0
    handler_errors: int = 0
    skipped: int = 0  # latest-only samples overtaken by newer ones (by design)
    dropped: int = 0  # FIFO samples refused because the node's queue was full
    last_error: str = ""
    extra: dict[str, float] = field(default_factory=dict)


class Inbox:
    """A bounded hand-off from Zenoh's callback threads to a node's worker thread.

    drop_oldest=True with size 1 is a latest-only slot (frames); otherwise a FIFO that counts,
    rather than blocks on, overflow - a Zenoh callback thread must never wait on a slow node.
    """

    def __init__(self, size: int, drop_oldest: bool):
        self._items: deque = deque()
        self._size, self.drop_oldest = size, drop_oldest
        self._cond = threading.Condition()
        self._overflow = 0

    def put(self, item) -> None:
        with self._cond:
            if len(self._items) >= self._size:
                self._overflow += 1
                if not self.drop_oldest:
                    return
                self._items.popleft()
            self._items.append(item)
            self._cond.notify()

    def get(self, timeout: float):
        with self._cond:
            if not self._items:
                self._cond.wait(timeout)
            return self._items.popleft() if self._items else None

    def take_overflow(self) -> int:
        with self._cond:
            n, self._overflow = self._overflow, 0
            return n


class Publisher:
    def __init__(self, runtime: Runtime, key: str, drop_when_congested: bool):
        cc = zenoh.CongestionControl.DROP if drop_when_congested else zenoh.CongestionControl.BLOCK
        self._pub = runtime.session.declare_publisher(key, congestion_control=cc)
        self._runtime = runtime
        self._seq = 0
        self.key = key

    def put(self, message) -> None:
        self._seq += 1
        self._pub.put(encode(message, self._runtime.source, self._seq))
        self._runtime.counters.published += 1


class Runtime:
    """Everything a service node needs from the bus, for one service instance."""

    def __init__(self, session: zenoh.Session, robot: str, service: str, instance: str = "main"):
        self.session = session
        self.robot, self.service, self.instance = robot, service, instance
        self.source = f"{service}/{instance}"
        self.counters = Counters()
        self.lock = threading.RLock()
        self.stop_event = threading.Event()
        self.started = time.monotonic()
        self.log = logging.getLogger(f"hanging.{service}")
        self._bad = RateLimitedLog(self.log)
        self._threads: list[threading.Thread] = []
        self._undeclare: list[object] = []
        self._token = None
        self.handler_deadline_s = HANDLER_DEADLINE_S
        self.on_wedged: Callable[[str, float, str], None] = self._exit_wedged
        self._busy: tuple[str, float, int] | None = None  # what runs now, since, thread id

    # --- streams --------------------------------------------------------------------------
    def publisher(self, key: str, drop_when_congested: bool = False) -> Publisher:
        return Publisher(self, key, drop_when_congested)

    def subscribe(self, key: str, msg_type: type, handler: Callable, latest_only: bool = False,
                  max_queue: int = 1024, max_bytes: int = MAX_PAYLOAD_BYTES) -> None:
        """Call ``handler(message, envelope)`` for each good sample on ``key``.

        latest_only: a slow handler sees the newest sample, never a queue of old ones
        (for frames). Otherwise samples queue FIFO up to ``max_queue``.
        """
        inbox = Inbox(1 if latest_only else max_queue, drop_oldest=latest_only)
        sub = self.session.declare_subscriber(
            key, lambda s: inbox.put((s.payload.to_bytes(), str(s.key_expr))))
        self._undeclare.append(sub)
        last_seq: dict[str, int] = {}

        def on_payload(payload: bytes, sample_key: str):
            try:
                env = decode_envelope(payload, msg_type, max_bytes)
            except DecodeError as exc:
                self._count_bad(sample_key, exc)
                return
            if latest_only:
                prev = last_seq.get(env.source)
                if prev is not None and env.seq > prev + 1:
                    self.counters.skipped += env.seq - prev - 1
                last_seq[env.source] = env.seq
            handler(env.body, env)

        self._spawn(f"sub:{key}", lambda: self._pump(inbox, lambda item: on_payload(*item), f"sub:{key}"))

    def queryable(self, key: str, request_type: type | None, handler: Callable) -> None:
        """Serve ``key``: ``handler(request, envelope)`` returns the reply message.

        ``request_type=None`` serves plain GETs with no body (handler gets ``None, None``).
        A bad request or a handler exception gets an error reply (text), never silence.
        """
        inbox = Inbox(256, drop_oldest=False)
        qbl = self.session.declare_queryable(key, inbox.put)
        self._undeclare.append(qbl)

        def on_query(query):
            payload = query.payload.to_bytes() if query.payload is not None else b""
            if request_type is None:
                body, env = None, None
            else:
                try:
                    env = decode_envelope(payload, request_type)
                except DecodeError as exc:
                    self._count_bad(str(query.key_expr), exc)
                    query.reply_err(f"bad request: {exc}".encode())
                    return
                body = env.body
            try:
                reply = handler(body, env)
            except Exception as exc:  # noqa: BLE001 - reply with the failure, keep serving
                self.counters.handler_errors += 1
                self.counters.last_error = f"{key}: {type(exc).__name__}: {exc}"[:300]
                query.reply_err(f"{type(exc).__name__}: {exc}".encode())
                return
            self.counters.published += 1
            # Reply on our own (concrete) key: replies to a wildcard query stay distinct.
            query.reply(key, encode(reply, self.source))

        self._spawn(f"rpc:{key}", lambda: self._pump(inbox, on_query, f"rpc:{key}"))

    def request(self, key: str, message, reply_type: type, timeout_s: float = 5.0):
        """Send a request to a queryable and return its typed reply; raise on error/timeout."""
        replies = self.session.get(key, payload=encode(message, self.source), timeout=timeout_s)
        for reply in replies:
            if reply.ok is not None:
                return decode_envelope(reply.ok.payload.to_bytes(), reply_type).body
            raise RequestError(reply.err.payload.to_bytes().decode(errors="replace"))
        raise NoReply(f"no reply from {key} within {timeout_s} s")

    # --- periodic work and lifecycle ------------------------------------------------------
    def every(self, period_s: float, fn: Callable[[], None], name: str = "timer") -> None:
        """Call ``fn`` every ``period_s`` seconds (under the node lock) until stop."""

        def loop():
            next_t = time.monotonic()
            while not self.stop_event.is_set():
                with self.lock:
                    self._guard(name, fn)
                next_t += period_s
                delay = next_t - time.monotonic()
                if delay < 0:  # overran: skip missed ticks rather than burst
                    next_t = time.monotonic()
                    delay = 0
                self.stop_event.wait(delay)

        self._spawn(name, loop)

    def start(self) -> None:
        """Declare liveliness and the status publisher/queryable; call after the node is built."""
        status_key = keys.status(self.robot, self.service, self.instance)
        status_pub = self.publisher(status_key)
        self.every(1.0, lambda: status_pub.put(self.status()), name="status")
        self.queryable(status_key, None, lambda _req, _env: self.status())
        self._token = self.session.liveliness().declare_token(
            keys.alive_key(self.robot, self.service, self.instance))
        self._spawn("watchdog", self._watch_handlers)
        self.log.info("%s alive on %s", self.source, status_key)

    def status(self) -> ServiceStatus:
        c = self.counters
        return ServiceStatus(
            service=self.service, instance=self.instance, pid=os.getpid(),
            uptime_s=time.monotonic() - self.started, received=c.received,
            published=c.published, decode_errors=c.decode_errors, last_error=c.last_error,
            counters=tuple(sorted({"handler_errors": c.handler_errors, "skipped": c.skipped,
                                   "dropped": c.dropped,
                                   **c.extra}.items())),
        )

    def close(self) -> None:
        self.stop_event.set()
        for t in self._threads:
            t.join(timeout=2.0)
        if self._token is not None:
            self._token.undeclare()
        for entity in self._undeclare:
            try:
                entity.undeclare()
            except Exception:  # noqa: BLE001 - the session may already be closing
                pass

    # --- internals ------------------------------------------------------------------------
    def _spawn(self, name: str, target: Callable[[], None]) -> None:
        t = threading.Thread(target=target, name=f"{self.service}:{name}", daemon=True)
        t.start()
        self._threads.append(t)

    def _pump(self, inbox: Inbox, on_item: Callable, what: str = "handler") -> None:
        while not self.stop_event.is_set():
            item = inbox.get(timeout=0.2)
            if item is None:
                continue
            self.counters.received += 1
            overflow = inbox.take_overflow()
            if not inbox.drop_oldest:  # latest-only skips are counted from sequence gaps
                self.counters.dropped += overflow
            with self.lock:
                self._guard(what, lambda: on_item(item))

    def _guard(self, what: str, fn: Callable[[], None]) -> None:
        outer, self._busy = self._busy, (what, time.monotonic(), threading.get_ident())
        try:
            fn()
        except Exception as exc:  # noqa: BLE001 - a failing handler must not kill the node
            self.counters.handler_errors += 1
            self.counters.last_error = f"{what}: {type(exc).__name__}: {exc}"[:300]
            self._bad.warning(f"handler:{type(exc).__name__}", self.counters.last_error)
            self.log.debug("handler failure", exc_info=True)
        finally:
            self._busy = outer

    def _watch_handlers(self) -> None:
        """Outside the lock: call ``on_wedged`` once if a handler overruns its deadline."""
        while not self.stop_event.wait(1.0):
            busy = self._busy
            if busy is None or time.monotonic() - busy[1] <= self.handler_deadline_s:
                continue
            what, since, ident = busy
            frame = sys._current_frames().get(ident)
            stack = "".join(traceback.format_stack(frame)) if frame is not None else "(gone)"
            self.on_wedged(what, time.monotonic() - since, stack)
            return

    def _exit_wedged(self, what: str, seconds: float, stack: str) -> None:
        self.log.error("%s has not returned in %.0f s: the node is wedged; exiting with %d for "
                       "a restart. Its stack:\n%s", what, seconds, WEDGED_EXIT_CODE, stack)
        for thread_id, frame in sys._current_frames().items():  # what the others wait on
            if thread_id != threading.get_ident():
                self.log.error("thread %s:\n%s", thread_id, "".join(traceback.format_stack(frame)))
        logging.shutdown()
        os._exit(WEDGED_EXIT_CODE)

    def _count_bad(self, key: str, exc: DecodeError) -> None:
        self.counters.decode_errors += 1
        self.counters.last_error = f"{key}: {exc}"[:300]
        self._bad.warning(exc.reason, f"malformed sample on {key}: {exc}")


class RequestError(RuntimeError):
    """A request got an error reply, or no reply in time."""


class NoReply(RequestError):
    """Nobody answered in time (the server may be restarting); safe to retry if idempotent."""


def install_stop_handlers(stop_event: threading.Event) -> None:
    """SIGTERM and SIGINT set ``stop_event``; leaving the ``with`` blocks is the shutdown."""
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop_event.set())


def run_service(service: str, bus: BusConfig, build: Callable[[Runtime], object],
                instance: str = "main") -> int:
    """Open the bus, build the node, run until SIGTERM/SIGINT, shut down cleanly."""
    stop = threading.Event()
    install_stop_handlers(stop)
    with open_session(bus) as session:
        runtime = Runtime(session, bus.robot, service, instance)
        runtime.stop_event = stop
        node = build(runtime)
        runtime.start()
        try:
            while not stop.wait(0.5):
                pass
        finally:
            runtime.close()  # first: no handler may run on what the node closes
            closer = getattr(node, "close", None)
            if callable(closer):
                closer()
    return 0


def with_robot(cfg: BusConfig, robot: str) -> BusConfig:
    return replace(cfg, robot=robot)

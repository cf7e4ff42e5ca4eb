"""`hang`: the one command-line entry point.

    hang up [--graph deploy/graph.yml] [--scene FILE]   run every service under supervision
    hang status                                          live services and their counters
    hang spy [KEYEXPR]                                   decode messages live
    hang bench NAME --out FILE.json                      run a benchmark
    hang train perception                                train the segmentation network
    hang why "<triple>"                                  explain a belief
    hang demo [--quick]                                  the whole story, with a report
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time

import zenoh

from hanging import keys
from hanging.bus import open_session
from hanging.cli_args import add_bus_arguments, bus_config_from_args, setup_logging
from hanging.codec import DecodeError, decode_envelope

BENCHMARKS = {
    "bus": "hanging.bench_bus",
    "sim": "services.sim.bench",
    "perception": "services.perception.bench",
    "reasoning": "services.reasoning.bench",
    "parts": "services.part_learning.bench",
    "labels": "services.part_learning.bench_labels",
    "hanging": "services.pose_solver.bench",
    "soak": "services.soak",
}


def _client_bus(args):
    cfg = bus_config_from_args(args)
    # CLI tools are short-lived observers: client mode, no listening socket.
    from dataclasses import replace
    return replace(cfg, mode="client", listen=())


def cmd_status(args) -> int:
    from hanging.schema import ServiceStatus
    from rich.console import Console
    from rich.table import Table

    with open_session(_client_bus(args)) as session:
        time.sleep(0.3)  # let the client attach to the router
        tokens = {str(r.ok.key_expr) for r in session.liveliness().get(
            keys.alive_pattern(args.robot), timeout=args.timeout) if r.ok is not None}
        statuses = {}
        for reply in session.get(keys.status_pattern(args.robot), timeout=args.timeout,
                                 target=zenoh.QueryTarget.ALL):
            if reply.ok is None:
                continue
            try:
                st = decode_envelope(reply.ok.payload.to_bytes(), ServiceStatus).body
            except DecodeError:
                continue
            statuses[(st.service, st.instance)] = st
    table = Table(title=f"robot {args.robot}: {len(tokens)} alive")
    for col in ("service", "instance", "alive", "pid", "uptime s", "recv", "pub", "bad", "other",
                "last error"):
        table.add_column(col)
    names = sorted({keys.parse_alive_key(t)[1:] for t in tokens} | set(statuses))
    for service, instance in names:
        st = statuses.get((service, instance))
        alive = keys.alive_key(args.robot, service, instance) in tokens
        if st is None:
            table.add_row(service, instance, "yes" if alive else "no", *["-"] * 7)
            continue
        other = " ".join(f"{k}={v:g}" for k, v in st.counters if v)
        table.add_row(service, instance, "yes" if alive else "no", str(st.pid),
                      f"{st.uptime_s:.0f}", str(st.received), str(st.published),
                      str(st.decode_errors), other, st.last_error[:60])
    Console(width=160).print(table)
    return 0 if tokens else 1


def summarise(value, depth: int = 0) -> str:
    """A one-line view of a decoded message; arrays as shape/dtype."""
    import dataclasses

    import numpy as np

    if isinstance(value, np.ndarray):
        return f"<{value.dtype} {'x'.join(map(str, value.shape))}>"
    if dataclasses.is_dataclass(value):
        inner = ", ".join(f"{f.name}={summarise(getattr(value, f.name), depth + 1)}"
                          for f in dataclasses.fields(value))
        return f"{type(value).__name__}({inner})"
    if isinstance(value, tuple):
        if len(value) > 6:
            head = ", ".join(summarise(v, depth + 1) for v in value[:4])
            return f"({head}, ... {len(value)} items)"
        return "(" + ", ".join(summarise(v, depth + 1) for v in value) + ")"
    if isinstance(value, float):
        return f"{value:.4g}"
    return repr(value)


def cmd_spy(args) -> int:
    pattern = args.keyexpr or keys.robot_pattern(args.robot)
    seen = 0
    deadline = time.monotonic() + args.duration if args.duration else None
    with open_session(_client_bus(args)) as session:
        import queue
        inbox: queue.Queue = queue.Queue(maxsize=1000)
        session.declare_subscriber(pattern, lambda s: inbox.put_nowait(
            (str(s.key_expr), s.payload.to_bytes())) if not inbox.full() else None)
        print(f"spying on {pattern} (Ctrl-C to stop)", file=sys.stderr)
        try:
            while args.count == 0 or seen < args.count:
                if deadline is not None and time.monotonic() > deadline:
                    break
                try:
                    key, payload = inbox.get(timeout=0.2)
                except queue.Empty:
                    continue
                seen += 1
                try:
                    env = decode_envelope(payload)
                    text = summarise(env.body)
                    print(f"{key} [{env.source} #{env.seq}] {text[:args.width]}", flush=True)
                except DecodeError as exc:
                    print(f"{key} <undecodable: {exc.reason}, {len(payload)} bytes>", flush=True)
        except KeyboardInterrupt:
            pass
    return 0


def cmd_bench(args, extra: list[str]) -> int:
    if args.name not in BENCHMARKS:
        print(f"unknown benchmark {args.name!r}; known: {', '.join(BENCHMARKS)}", file=sys.stderr)
        return 2
    module = importlib.import_module(BENCHMARKS[args.name])
    kwargs = {}
    it = iter(extra)
    for flag in it:
        if not flag.startswith("--"):
            print(f"unexpected argument {flag!r}", file=sys.stderr)
            return 2
        name, sep, value = flag[2:].partition("=")
        if not sep:
            value = next(it, "true")
        kwargs[name.replace("-", "_")] = _parse_scalar(value)
    result = module.run(args.out, **kwargs)
    import json
    print(json.dumps(result, indent=2)[:4000])
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _parse_scalar(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hang", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    from services.supervisor.main import add_arguments as add_up_arguments
    p_up = sub.add_parser("up", help="run every service under supervision")
    add_up_arguments(p_up)

    p_status = sub.add_parser("status", help="live services and their counters")
    add_bus_arguments(p_status)
    p_status.add_argument("--timeout", type=float, default=2.0)

    p_spy = sub.add_parser("spy", help="decode messages live")
    p_spy.add_argument("keyexpr", nargs="?", default="")
    add_bus_arguments(p_spy)
    p_spy.add_argument("--count", type=int, default=0, help="stop after N messages")
    p_spy.add_argument("--duration", type=float, default=0.0, help="stop after S seconds")
    p_spy.add_argument("--width", type=int, default=300)

    p_bench = sub.add_parser("bench", help="run a benchmark (extra --key value pass through)")
    p_bench.add_argument("name")
    p_bench.add_argument("--out", required=True)

    p_train = sub.add_parser("train", help="train a model from simulated data")
    p_train.add_argument("what", choices=("perception",))

    p_why = sub.add_parser("why", help="explain a belief of the reasoner")
    p_why.add_argument("triple")
    add_bus_arguments(p_why)

    p_demo = sub.add_parser("demo", help="the whole story end to end, with a report")

    args, extra = parser.parse_known_args(argv)
    if args.command == "bench":
        setup_logging("WARNING")
        return cmd_bench(args, extra)
    if extra and args.command not in ("train", "demo"):
        parser.error(f"unrecognised arguments: {' '.join(extra)}")
    if args.command == "up":
        from services.supervisor.main import up
        return up(args)
    if args.command == "status":
        return cmd_status(args)
    if args.command == "spy":
        return cmd_spy(args)
    if args.command == "train":
        return importlib.import_module("services.perception.train").main(extra)
    if args.command == "why":
        return importlib.import_module("services.reasoning.why").main(args)
    if args.command == "demo":
        return importlib.import_module("services.demo.main").main(extra)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())

"""`hang up`: run the service graph under supervision until Ctrl-C / SIGTERM."""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

from hanging.bus import install_stop_handlers
from hanging.cli_args import setup_logging

from .core import GraphError, load_graph
from .runner import run

DEFAULT_GRAPH = "deploy/graph.yml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--graph", default=DEFAULT_GRAPH, help="service graph file")
    parser.add_argument("--scene", default="", help="scene file for the simulation")
    parser.add_argument("--host", default="",
                        help="run only this host's services and router links (graph 'hosts:')")
    parser.add_argument("--log-dir", default="", help="write each child's output to a file here")
    parser.add_argument("--log-level", default="INFO")


def up(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    try:
        graph = load_graph(args.graph)
        if args.host:
            graph = graph.for_host(args.host)
    except GraphError as exc:
        print(f"hang up: {exc}", file=sys.stderr)
        return 2
    env = {"HANGING_SIM_SCENE": str(Path(args.scene).resolve())} if args.scene else {}
    stop = threading.Event()
    install_stop_handlers(stop)
    return run(graph, stop, extra_env=env, log_dir=Path(args.log_dir) if args.log_dir else None)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hanging-supervisor", description=__doc__)
    add_arguments(parser)
    return up(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())

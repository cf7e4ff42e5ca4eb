"""Bus flags shared by every entry point: --mode --connect --listen --zenoh-config --cfg --robot.

In deployment the same settings come from the environment: HANGING_ZENOH_MODE,
HANGING_ZENOH_CONNECT, HANGING_ZENOH_LISTEN (comma separated), HANGING_ZENOH_CONFIG,
HANGING_ROBOT.
"""

from __future__ import annotations

import argparse
import logging
import os

from .bus import BusConfig


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    env = os.environ
    g = parser.add_argument_group("bus")
    g.add_argument("--mode", choices=("peer", "client", "router"), default=None)
    g.add_argument("--connect", action="append", default=None,
                   help="Zenoh endpoint to connect to (repeatable), e.g. tcp/10.0.0.2:7447")
    g.add_argument("--listen", action="append", default=None, help="endpoint to listen on")
    g.add_argument("--zenoh-config", default=env.get("HANGING_ZENOH_CONFIG", ""),
                   help="a Zenoh JSON5 config file (flags override it)")
    g.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE",
                   help="raw Zenoh config override, VALUE in JSON5, e.g. transport/shared_memory/enabled:false")
    g.add_argument("--robot", default=env.get("HANGING_ROBOT", "sim_0"))
    g.add_argument("--instance", default=env.get("HANGING_INSTANCE", "main"),
                   help="instance name when several copies of a service run")
    g.add_argument("--log-level", default=env.get("HANGING_LOG_LEVEL", "INFO"))


def _endpoints(flag: list[str] | None, env_name: str, default: tuple[str, ...]) -> tuple[str, ...]:
    if flag:
        return tuple(flag)
    if os.environ.get(env_name):
        return tuple(e for e in os.environ[env_name].split(",") if e)
    return default


def bus_config_from_args(args: argparse.Namespace) -> BusConfig:
    base = BusConfig()
    args.mode_given = args.mode is not None or "HANGING_ZENOH_MODE" in os.environ
    if args.mode is None:
        args.mode = os.environ.get("HANGING_ZENOH_MODE", "peer")
    overrides = []
    for item in args.cfg:
        key, sep, value = item.partition(":")
        if not sep:
            raise SystemExit(f"--cfg {item!r}: expected KEY:VALUE")
        overrides.append((key, value))
    from_file = bool(args.zenoh_config)  # a config file's endpoints win over our defaults
    return BusConfig(
        mode=args.mode if (args.mode_given or not from_file) else "",
        connect=_endpoints(args.connect, "HANGING_ZENOH_CONNECT", () if from_file else base.connect),
        listen=_endpoints(args.listen, "HANGING_ZENOH_LISTEN",
                          () if (from_file or args.mode == "client") else base.listen),
        config_file=args.zenoh_config,
        overrides=tuple(overrides),
        robot=args.robot,
    )


def setup_logging(level: str = "INFO") -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                        datefmt="%H:%M:%S")

"""hanging-sim: the SAPIEN simulation service."""

from __future__ import annotations

import argparse

from hanging.bus import run_service
from hanging.cli_args import add_bus_arguments, bus_config_from_args, setup_logging
from hanging.config import load_config

from .config import SimConfig


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hanging-sim", description=__doc__)
    add_bus_arguments(parser)
    parser.add_argument("--config", default=None, help="TOML file of SimConfig fields")
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    cfg = load_config(SimConfig, args.config, "sim")

    def build(rt):
        from .node import SimNode  # SAPIEN loads here, after logging and signals are set up
        return SimNode(rt, cfg)

    return run_service("sim", bus_config_from_args(args), build, instance=args.instance)


if __name__ == "__main__":
    raise SystemExit(main())

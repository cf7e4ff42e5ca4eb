"""A tiny service for supervisor tests: alive on the bus, echoes nothing, counts ticks."""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "shared"))

from hanging.bus import run_service  # noqa: E402
from hanging.cli_args import add_bus_arguments, bus_config_from_args  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    parser.add_argument("--name", default="tiny")
    args = parser.parse_args()

    def build(runtime):
        runtime.every(0.2, lambda: runtime.counters.extra.__setitem__(
            "ticks", runtime.counters.extra.get("ticks", 0) + 1))
        return None

    return run_service(args.name, bus_config_from_args(args), build, instance=args.instance)


if __name__ == "__main__":
    raise SystemExit(main())

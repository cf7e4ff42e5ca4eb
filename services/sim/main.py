"""hanging-sim: the SAPIEN simulation service."""

from hanging.service import service_main

from .config import SimConfig


def main(argv: list[str] | None = None) -> int:
    return service_main("sim", SimConfig, "services.sim.node:SimNode", __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())

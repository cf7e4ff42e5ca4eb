"""hanging-pose-solver: poses that make a supporter support an object (solve queryable)."""

from hanging.service import service_main

from .config import PoseSolverConfig


def main(argv: list[str] | None = None) -> int:
    return service_main("pose_solver", PoseSolverConfig, "services.pose_solver.node:PoseSolverNode",
                        __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())

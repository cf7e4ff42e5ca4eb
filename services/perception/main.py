"""hanging-perception: taskable perception (segmentation network, optical flow, contact)."""

from hanging.service import service_main

from .config import PerceptionConfig


def main(argv: list[str] | None = None) -> int:
    return service_main("perception", PerceptionConfig, "services.perception.node:PerceptionNode",
                        __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())

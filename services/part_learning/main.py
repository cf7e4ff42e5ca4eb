"""hanging-part-learning: functional-part exemplars, retraining and model announcements."""

from hanging.service import service_main

from .config import PartLearningConfig


def main(argv: list[str] | None = None) -> int:
    return service_main("part_learning", PartLearningConfig,
                        "services.part_learning.node:PartLearningNode", __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())

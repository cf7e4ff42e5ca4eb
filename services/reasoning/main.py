"""hanging-reasoning: image-schematic beliefs, expectations as queries, goals and decisions."""

from hanging.service import service_main

from .config import ReasoningConfig


def main(argv: list[str] | None = None) -> int:
    return service_main("reasoning", ReasoningConfig, "services.reasoning.node:ReasoningNode",
                        __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())

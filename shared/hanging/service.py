"""The common entry point of every service: flags, config, logging, bus, node, shutdown."""

from __future__ import annotations

import argparse
import importlib

from .bus import run_service
from .cli_args import add_bus_arguments, bus_config_from_args, setup_logging
from .config import load_config


def service_main(service: str, config_cls: type, node: str, description: str = "",
                 argv: list[str] | None = None) -> int:
    """Run one service: ``node`` is "module:Class", built as ``Class(runtime, config)``.

    The node's module is imported only after flags, config and logging are in place, so heavy
    imports (SAPIEN, torch) never happen for ``--help`` or a config error.
    """
    parser = argparse.ArgumentParser(prog=f"hanging-{service.replace('_', '-')}",
                                     description=description)
    add_bus_arguments(parser)
    parser.add_argument("--config", default=None,
                        help=f"TOML file of {config_cls.__name__} fields "
                             f"(env HANGING_{service.upper()}_<FIELD> overrides)")
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    cfg = load_config(config_cls, args.config, service)
    module_name, _, class_name = node.partition(":")

    def build(rt):
        return getattr(importlib.import_module(module_name), class_name)(rt, cfg)

    return run_service(service, bus_config_from_args(args), build, instance=args.instance)

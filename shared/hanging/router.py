"""The embedded Zenoh router: a plain process the supervisor starts and restarts.

No ``zenohd`` binary is needed: a Python session in router mode routes for every service on
this machine. Default endpoint tcp/127.0.0.1:7447 (loopback only).
"""

from __future__ import annotations

import argparse
import threading

from .bus import DEFAULT_ROUTER, BusConfig, install_stop_handlers, open_session
from .cli_args import setup_logging


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hanging-router", description=__doc__)
    parser.add_argument("--listen", action="append", default=None)
    parser.add_argument("--connect", action="append", default=[],
                        help="other routers to link with (several machines)")
    parser.add_argument("--zenoh-config", default="")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    stop = threading.Event()
    install_stop_handlers(stop)
    # With a config file, its listen endpoints apply unless --listen is given.
    default_listen = [] if args.zenoh_config else [DEFAULT_ROUTER]
    cfg = BusConfig(mode="router", listen=tuple(args.listen or default_listen),
                    connect=tuple(args.connect), config_file=args.zenoh_config)
    with open_session(cfg):
        print(f"router listening on {', '.join(cfg.listen)}", flush=True)
        stop.wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

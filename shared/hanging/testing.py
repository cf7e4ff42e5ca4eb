"""Helpers for tests: free ports and loopback bus configs (real Zenoh, scouting off)."""

from __future__ import annotations

import socket

from .bus import BusConfig, router_config


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loopback_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def loopback_router(endpoint: str) -> BusConfig:
    return router_config(endpoint)


def loopback_peer(endpoint: str, robot: str = "sim_0") -> BusConfig:
    return BusConfig(mode="peer", connect=(endpoint,), listen=("tcp/127.0.0.1:0",), robot=robot)


def wait_until(predicate, timeout: float = 5.0, period: float = 0.02) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` seconds have passed."""
    import time
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return bool(predicate())

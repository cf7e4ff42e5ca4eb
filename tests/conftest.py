import pytest

from hanging.bus import open_session
from hanging.testing import loopback_endpoint, loopback_peer, loopback_router


@pytest.fixture
def router_endpoint():
    """A real Zenoh router on a free loopback port, multicast scouting off."""
    ep = loopback_endpoint()
    with open_session(loopback_router(ep)):
        yield ep


@pytest.fixture
def peer_factory(router_endpoint):
    sessions = []

    def make(robot: str = "sim_0"):
        s = open_session(loopback_peer(router_endpoint, robot))
        sessions.append(s)
        return s

    yield make
    for s in sessions:
        s.close()

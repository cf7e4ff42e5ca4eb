"""Two Linux network namespaces joined by one veth link: two "hosts" on one machine.

The addresses exist only inside the namespaces; each namespace has its own loopback, so both
hosts can run a router on 127.0.0.1:7447 as two real machines would.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from contextlib import contextmanager
from dataclasses import dataclass


def sh(*cmd, check=True):
    return subprocess.run(cmd, check=check, capture_output=True, text=True)


def why_no_netns() -> str:
    """Empty if namespaces can be made here, else the reason (for pytest.skip)."""
    if os.geteuid() != 0:
        return "needs root for ip netns"
    if shutil.which("ip") is None:
        return "needs iproute2"
    r = sh("ip", "netns", "add", "hang_probe", check=False)
    if r.returncode != 0:
        return f"ip netns unavailable: {r.stderr.strip()}"
    sh("ip", "netns", "del", "hang_probe", check=False)
    return ""


@dataclass(frozen=True)
class TwoHosts:
    ns1: str
    ns2: str
    ip1: str
    ip2: str
    veth1: str
    veth2: str

    def exec(self, ns: str, *cmd: str) -> list[str]:
        """The command line that runs ``cmd`` inside namespace ``ns``."""
        return ["ip", "netns", "exec", ns, *cmd]

    def cut(self) -> None:
        sh("ip", "-n", self.ns1, "link", "set", self.veth1, "down")

    def restore(self) -> None:
        sh("ip", "-n", self.ns1, "link", "set", self.veth1, "up")

    def reachable(self) -> bool:
        """h2 can reach h1's address (one ping, one second)."""
        return sh(*self.exec(self.ns2, "ping", "-c", "1", "-W", "1", self.ip1),
                  check=False).returncode == 0


@contextmanager
def two_hosts(ns1: str, ns2: str, ip1: str, ip2: str, veth1: str, veth2: str):
    hosts = TwoHosts(ns1, ns2, ip1, ip2, veth1, veth2)
    for ns in (ns1, ns2):
        sh("ip", "netns", "del", ns, check=False)
        sh("ip", "netns", "add", ns)
        sh("ip", "-n", ns, "link", "set", "lo", "up")
    try:
        sh("ip", "link", "add", veth1, "netns", ns1, "type", "veth", "peer", "name", veth2,
           "netns", ns2)
        sh("ip", "-n", ns1, "addr", "add", f"{ip1}/24", "dev", veth1)
        sh("ip", "-n", ns2, "addr", "add", f"{ip2}/24", "dev", veth2)
        sh("ip", "-n", ns1, "link", "set", veth1, "up")
        sh("ip", "-n", ns2, "link", "set", veth2, "up")
        yield hosts
    finally:
        for ns in (ns1, ns2):  # nothing may outlive the test: kill what still runs inside
            for pid in sh("ip", "netns", "pids", ns, check=False).stdout.split():
                subprocess.run(["kill", "-9", pid], check=False)
            sh("ip", "netns", "del", ns, check=False)

"""Taskable perception (issue 4); see README.md.

libgomp (torch's OpenMP on Linux) makes idle worker threads spin for a while before they
sleep. On this project's 2 shared cores, with the sim, other services and tests competing, a
2-thread torch spinning on a core someone else needs made the network 5-10x slower (measured:
U-Net inference p50 802 ms spinning vs 98 ms passive, a training step 5-7 s vs 0.6-1.1 s).
Passive waiting costs microseconds per parallel region when the machine is idle. libgomp reads
the variable when torch is first imported, so it is set here, before any perception module
imports torch; an explicit setting in the environment wins.
"""

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

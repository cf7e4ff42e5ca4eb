"""The sim core stays pure: importing it loads neither zenoh nor msgpack."""

import subprocess
import sys


def test_core_imports_no_bus_libraries():
    code = (
        "import sys, services.sim.core, services.sim.scene, services.sim.bench; "
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('zenoh', 'msgpack')); "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr

"""The solved pose in the real SAPIEN simulation: physics decides whether the mug hangs.

Masks come from the simulation's ground truth as a stand-in for perceived masks (the solver
sees only the depth pixels they cut out); the verdict is the simulation's own is_hooked.
"""

from __future__ import annotations

import pytest

from services.pose_solver.bench import hang_trial, set_down_trial
from services.pose_solver.config import PoseSolverConfig

pytestmark = pytest.mark.render


@pytest.fixture(scope="module", autouse=True)
def _renderer():
    from services.sim.core import rendering_available

    ok, why = rendering_available()
    if not ok:
        pytest.skip(f"SAPIEN cannot render here: {why}")


def test_part_mode_pose_hangs_the_mug_on_the_hook():
    result = hang_trial(1002, "part", PoseSolverConfig(), tries=1)
    assert result["ok"], result.get("reason") or result.get("error")
    first = result["outcomes"][0]
    assert first["placed"]
    assert first["hooked"], first  # after 3 s of simulated time
    assert first["touching"] and not first["on_floor"], first


def test_set_down_takes_the_mug_off_the_hook_onto_the_table():
    result = set_down_trial(1500, PoseSolverConfig(), tries=1)
    assert result["ok"], result.get("reason") or result.get("error")
    first = result["outcomes"][0]
    assert first["on_table"] and not first["hooked"] and not first["on_floor"], first
    # ... standing on its base: this mug hangs lying on its side, and was set down so, on a
    # stable tripod of side and handle, before the solver knew a body of revolution stands
    assert first["upright"], first

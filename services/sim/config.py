"""Simulation service settings (TOML file, then HANGING_SIM_<FIELD> env overrides)."""

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class SimConfig:
    scene: str = "services/sim/scenes/hook_wall.json"  # a scene file, or "random:<seed>"
    rate_hz: float = 15.0  # camera frames per second (real-time clock)
    clock: str = "realtime"  # "realtime" | "lockstep" (advance only on a `step` action)
    timestep: float = 1 / 500  # physics step, s
    camera: str = "head_cam"
    publish_ground_truth: bool = True  # on the separate sim/gt key space (evaluation only)

    def __post_init__(self) -> None:
        if self.clock not in ("realtime", "lockstep"):
            raise ValueError(f"clock must be 'realtime' or 'lockstep', not {self.clock!r}")
        if not 0.1 <= self.rate_hz <= 120:
            raise ValueError(f"rate_hz {self.rate_hz} outside [0.1, 120]")

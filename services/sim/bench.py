"""Simulation benchmark: render and physics timings of the real SimWorld (never a test).

``run(out_path)`` writes JSON with render ms (RGB + depth + segmentation, i.e. one
``SimWorld.render`` call) at 320x240 and 640x480 and physics ms per step with 10 dynamic mugs,
both while they are moving (falling and tumbling) and once they have settled, and in the
demo's scene while the robot carries a mug and turns its head (every step advances both
motions). Each
resolution renders in a new world: ``first_render_s`` of the first is the process's first
picture (SAPIEN's BRDF table, 4-6 s on software Vulkan), of the second a later world's.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from hanging.schema import Pose

from services.sim import poses
from services.sim.core import SimWorld, rendering_available
from services.sim.scene import GeometrySpec, ObjectSpec, Scene, load_scene, random_scene

HOOK_WALL = Path(__file__).resolve().parent / "scenes" / "hook_wall.json"


def _stats(ms: list[float]) -> dict:
    arr = np.asarray(ms)
    return {
        "mean_ms": round(float(arr.mean()), 3),
        "p50_ms": round(float(np.percentile(arr, 50)), 3),
        "p90_ms": round(float(np.percentile(arr, 90)), 3),
        "n": len(ms),
    }


def _render_timing(width: int, height: int, renders: int, steps_between: int) -> dict:
    scene = load_scene(HOOK_WALL)
    cams = tuple(dataclasses.replace(c, width=width, height=height) for c in scene.robot.cameras)
    scene = dataclasses.replace(scene, robot=dataclasses.replace(scene.robot, cameras=cams))
    world = SimWorld(scene, render=True)
    t0 = time.perf_counter()
    world.render()
    first = time.perf_counter() - t0
    ms = []
    for _ in range(renders):
        world.step(steps_between)
        t0 = time.perf_counter()
        world.render()
        ms.append((time.perf_counter() - t0) * 1000)
    return {"first_render_s": round(first, 3), **_stats(ms)}


def _ten_falling_mugs() -> Scene:
    """Ten procedural mugs dropped from different heights and tilts: all dynamic, all moving."""
    rng = np.random.default_rng(0)
    base = random_scene(0, hooks=3, hanging=2, on_table=4, on_floor=4)
    mugs = []
    for i in range(10):
        params = {"radius": 0.04, "height": 0.1, "handle_shape": ["round", "square", "d"][i % 3]}
        rot = poses.rotation(
            Pose((0, 0, 0), tuple(rng.normal(size=4) / 2 + np.array([1, 0, 0, 0])))
        )
        pos = (0.3 + 0.12 * (i % 5), -0.15 + 0.3 * (i // 5), 0.3 + 0.1 * i)
        mugs.append(
            ObjectSpec(
                f"mug_{i + 1}",
                "Mug",
                GeometrySpec("mug", params),
                poses.make_pose(pos, rot),
                body="dynamic",
                mass=0.3,
            )
        )
    return Scene("ten_falling_mugs", tuple(mugs), robot=base.robot)


def _carrying_timing(steps: int) -> float:
    """ms per physics step in the hook-wall scene while the gripper carries a mug and the
    head camera moves."""
    from hanging.schema import Action

    world = SimWorld(load_scene(HOOK_WALL), render=False)
    world.settle(0.2)
    if not world.apply(Action("p", "pick", "mug_3")).ok:
        raise RuntimeError("sim bench: the gripper could not pick mug_3 of the hook-wall scene")
    duration = steps * world.timestep * 1.5  # the motions last beyond the measured steps
    world.apply(Action("c", "carry", pose=Pose((0.5, -0.2, 1.1)), params=(("duration", duration),)))
    world.apply(Action("m", "move_camera", params=(("vy", 0.05), ("duration", duration))))
    t0 = time.perf_counter()
    world.step(steps)
    return (time.perf_counter() - t0) * 1000 / steps


def _physics_timing(steps: int) -> dict:
    world = SimWorld(_ten_falling_mugs(), render=False)
    t0 = time.perf_counter()
    world.step(steps)
    moving = (time.perf_counter() - t0) * 1000 / steps
    world.settle(3.0)
    t0 = time.perf_counter()
    world.step(steps)
    settled = (time.perf_counter() - t0) * 1000 / steps
    hook = SimWorld(random_scene(0, hooks=3, hanging=2, on_table=4, on_floor=4), render=False)
    dynamic = sum(1 for o in hook.scene.objects if o.body == "dynamic")
    t0 = time.perf_counter()
    hook.step(steps)
    scene_ms = (time.perf_counter() - t0) * 1000 / steps
    return {
        "dynamic_objects": 10,
        "timestep_s": world.timestep,
        "steps": steps,
        "moving_ms_per_step": round(moving, 4),
        "settled_ms_per_step": round(settled, 4),
        "random_scene_dynamic_objects": dynamic,
        "random_scene_ms_per_step": round(scene_ms, 4),
        "carrying_ms_per_step": round(_carrying_timing(steps), 4),
    }


def run(
    out_path: str, renders: int = 30, steps: int = 500, rate_hz: float = 15.0, **_ignored
) -> dict:
    """Measure and write JSON to ``out_path``; returns the same dict."""
    result: dict = {
        "service": "sim",
        "host": platform.node(),
        "cpu_count": os.cpu_count(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    result["physics"] = _physics_timing(steps)
    ok, why = rendering_available()
    if ok:
        steps_per_frame = max(1, round(1.0 / (rate_hz * 1 / 500)))
        result["render"] = {
            f"{w}x{h}": _render_timing(w, h, renders, steps_per_frame)
            for w, h in ((320, 240), (640, 480))
        }
        # what the core alone allows: one frame = the physics steps of one frame period + render
        for r in result["render"].values():
            frame_ms = (
                r["mean_ms"] + steps_per_frame * result["physics"]["random_scene_ms_per_step"]
            )
            r["max_frames_per_s"] = round(1000 / frame_ms, 1)
    else:
        result["render"] = {"skipped": why}
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, suffix=".json.tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(result, f, indent=2)
    os.chmod(tmp, 0o644)  # mkstemp makes 0600
    os.replace(tmp, out)
    return result


if __name__ == "__main__":
    import sys

    print(json.dumps(run(sys.argv[1] if len(sys.argv) > 1 else "sim_bench.json"), indent=2))

"""Scene builders and fixtures shared by the sim tests."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hanging.schema import Pose

from services.sim import assets, poses
from services.sim.core import rendering_available
from services.sim.scene import GeometrySpec, ObjectSpec, Scene, hang_pose

HOOK_POSE = Pose((1.0, 0.0, 1.2), (0.0, 0.0, 0.0, 1.0))  # on the wall, pointing -x
WALL = ObjectSpec(
    "wall_1", "Wall", GeometrySpec("box", {"size": [0.1, 2.0, 2.5]}), Pose((1.05, 0.0, 1.25))
)


def hook_spec(kind: str = "peg", **params) -> ObjectSpec:
    return ObjectSpec(
        "hook_1",
        "Hook",
        GeometrySpec("hook", {"kind": kind, "length": 0.14, "radius": 0.006, **params}),
        HOOK_POSE,
    )


def hanging_mug_scene(kind: str = "peg", handle_shape: str = "round") -> Scene:
    hook = hook_spec(kind)
    geom = hook.geometry.build()
    seg = (
        geom.hook_segments[len(geom.hook_segments) // 2]
        if kind == "s_hook"
        else geom.hook_segments[0]
    )
    mug_params = {"handle_shape": handle_shape}
    pose = hang_pose(
        assets.make_mug(**mug_params), poses.transform_points(HOOK_POSE, seg), 0.7, 0.006
    )
    mug = ObjectSpec(
        "mug_1", "Mug", GeometrySpec("mug", mug_params), pose, body="dynamic", mass=0.3
    )
    return Scene("hanging_test", (WALL, hook, mug))


def body_on_tip_scene(offset: float = 0.02) -> Scene:
    """The mug's bottom on the peg's tip, ``offset`` m off its axis (handle nowhere near)."""
    hook = hook_spec("peg", tilt_deg=10.0)
    geom = hook.geometry.build()
    tip = poses.transform_points(HOOK_POSE, geom.hook_segments[0])[1]
    pts = poses.transform_points(HOOK_POSE, np.concatenate(geom.pieces))
    top = pts[np.linalg.norm(pts[:, :2] - tip[:2], axis=1) < 0.01][:, 2].max()
    mug = ObjectSpec(
        "mug_1",
        "Mug",
        GeometrySpec("mug", {}),
        Pose((tip[0] + offset, tip[1], top + 0.001)),
        body="dynamic",
        mass=0.3,
    )
    return Scene("tip_test", (WALL, hook, mug))


@pytest.fixture
def scenes():
    """The builders above, for tests (importlib mode cannot import this module by name)."""
    return SimpleNamespace(
        hanging_mug=hanging_mug_scene, body_on_tip=body_on_tip_scene, hook=hook_spec, wall=WALL
    )


@pytest.fixture(scope="session")
def needs_render():
    ok, why = rendering_available()
    if not ok:
        pytest.skip(f"no Vulkan device for SAPIEN rendering: {why}")

"""Shared synthetic scene for the pose solver tests: a procedural mug on the floor and an
L-shaped peg hook (trimesh meshes), seen by three ray-cast depth cameras (open3d)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh


def _load_synthetic():
    spec = importlib.util.spec_from_file_location("pose_solver_synthetic",
                                                  Path(__file__).with_name("synthetic.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def synth():
    return _load_synthetic()


EYES = [(0.7, -0.3, 0.7), (0.7, 0.6, 0.6), (-0.1, 0.7, 0.7)]


@pytest.fixture(scope="session")
def hook_scene(synth):
    """(mug, mug pose matrix, hook, frames, mask sets) with the mug upright on the floor."""
    mug, hook = synth.make_mug(), synth.make_hook()
    pose = np.eye(4)
    pose[:3, :3] = trimesh.transformations.rotation_matrix(0.7, [0, 0, 1])[:3, :3]
    pose[:3, 3] = [0.35, 0.25, 0.0]
    frames, masks = synth.hook_scene_views(mug, pose, hook, EYES, 320, 240)
    return mug, pose, hook, frames, masks


@pytest.fixture(scope="session")
def hook_clouds(hook_scene):
    from services.pose_solver.geometry import clouds_from_views

    _, _, _, frames, masks = hook_scene
    return clouds_from_views(frames, masks, "mug_1", "hook_1", voxel_m=0.003)

"""Assets: convex pieces that keep the handle hole, hooks, CoACD cache, inertia from geometry."""

from pathlib import Path

import numpy as np
import pytest
from hanging.schema import Pose
from scipy.spatial import ConvexHull

from services.sim import assets
from services.sim.core import BuildError, SimWorld
from services.sim.scene import GeometrySpec, ObjectSpec, Scene, load_scene

SCENES = Path(__file__).resolve().parents[2] / "services" / "sim" / "scenes"


def _inside_any(pieces, points) -> np.ndarray:
    """Whether each point lies inside any convex piece (half-space test on the hull facets)."""
    points = np.atleast_2d(points)
    inside = np.zeros(len(points), dtype=bool)
    for piece in pieces:
        eq = ConvexHull(piece).equations
        inside |= np.all(points @ eq[:, :3].T + eq[:, 3] <= 1e-9, axis=1)
    return inside


def _rod_points(centre, radius, axis=1, half_length=0.03):
    """Points on the surface of a rod through ``centre`` along ``axis``."""
    th = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    out = []
    for t in np.linspace(-half_length, half_length, 13):
        for a in th:
            p = np.array(centre, dtype=float)
            p[axis] += t
            others = [i for i in range(3) if i != axis]
            p[others[0]] += radius * np.cos(a)
            p[others[1]] += radius * np.sin(a)
            out.append(p)
    return np.array(out)


@pytest.mark.parametrize("shape", assets.HANDLE_SHAPES)
def test_mug_handle_hole_is_open(shape):
    mug = assets.make_mug(
        handle_shape=shape, handle_reach=0.03, handle_height=0.05, handle_thickness=0.008
    )
    hole = mug.handle_opening
    centre = np.array(
        [(hole[:, 0].min() + hole[:, 0].max()) / 2, 0.0, (hole[:, 2].min() + hole[:, 2].max()) / 2]
    )
    # a 7 mm rod through the hole touches no collision piece; a solid hull would fill it
    assert not _inside_any(mug.pieces, _rod_points(centre, 0.007)).any()
    assert _inside_any([np.concatenate(mug.pieces)], centre[None])[0]
    # the handle really surrounds the hole: pieces above and below and outside it
    assert _inside_any(
        mug.pieces,
        np.array(
            [
                [centre[0], 0, hole[:, 2].max() + 0.003],
                [centre[0], 0, hole[:, 2].min() - 0.003],
                [hole[:, 0].max() + 0.003, 0, centre[2]],
            ]
        ),
    ).all()


def test_mug_handle_triangles_are_labelled():
    mug = assets.make_mug(radius=0.04)
    handle = mug.visual_faces[mug.visual_part == 1]
    assert 0 < len(handle) < len(mug.visual_faces)
    assert (mug.visual_vertices[handle].mean(axis=1)[:, 0] > 0.04 - 0.006).all()  # outside the body


def test_bad_mug_parameters_are_rejected():
    with pytest.raises(assets.AssetError, match="handle_shape"):
        assets.make_mug(handle_shape="star")
    with pytest.raises(assets.AssetError, match="hole would be under 1 cm"):
        assets.make_mug(handle_reach=0.012, handle_thickness=0.008)
    with pytest.raises(assets.AssetError, match="kind must be one of"):
        assets.make_hook(kind="anchor")


@pytest.mark.parametrize("kind", assets.HOOK_KINDS)
def test_hooks_have_pieces_and_segments(kind):
    hook = assets.make_hook(kind=kind)
    assert len(hook.pieces) >= 2 and hook.hook_segments.shape[1:] == (2, 3)
    # the hang segments lie inside the hook's own material
    mids = hook.hook_segments.mean(axis=1)
    assert _inside_any(hook.pieces, mids).all()


def test_beer_mug_coacd_is_cached_and_keeps_the_hole():
    spec = load_scene(SCENES / "beermug_rack.json").object("beermug_1").geometry
    key = assets.mesh_hash(spec.mesh, list(spec.scale), spec.up_axis, assets.COACD_THRESHOLD)
    assert (assets.COACD_CACHE_DIR / f"{key}.npz").is_file(), (
        "precompute: python -m services.sim.assets precompute"
    )
    geom = spec.build()
    assert len(geom.pieces) > 10
    hole = geom.handle_opening
    centre = np.array(
        [(hole[:, 0].min() + hole[:, 0].max()) / 2, 0.0, (hole[:, 2].min() + hole[:, 2].max()) / 2]
    )
    assert not _inside_any(
        geom.pieces, _rod_points(centre, 0.0102)
    ).any()  # the NDF peg radius fits
    assert geom.visual_part.sum() > 0


def test_rack_components_are_separate_hulls():
    geom = load_scene(SCENES / "beermug_rack.json").object("rack_1").geometry.build()
    assert len(geom.pieces) >= 3  # pole, peg, base plate: never one hull across the peg
    seg = geom.hook_segments[0]
    assert _inside_any(geom.pieces, seg.mean(axis=0)[None])[0]


def test_dynamic_bodies_get_geometric_inertia_and_capped_depenetration():
    scene = load_scene(SCENES / "beermug_rack.json")
    world = SimWorld(scene, render=False)
    body = world._objects["beermug_1"].body
    assert body.mass == pytest.approx(0.2, rel=1e-3)
    assert max(body.inertia) < 1e-3  # the URDF's 0.019 was ~30x too large
    assert body.max_depenetration_velocity == pytest.approx(1.0)
    assert len(body.collision_shapes) == len(world._objects["beermug_1"].geometry.pieces)


def test_degenerate_geometry_fails_loudly():
    flat = ObjectSpec(
        "box_1",
        "Box",
        GeometrySpec("box", {"size": [0.1, 0.1, 0.0]}),
        Pose((0, 0, 1)),
        body="dynamic",
    )
    with pytest.raises(BuildError, match="box_1"):
        SimWorld(Scene("flat", (flat,)), render=False)

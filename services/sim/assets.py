"""Geometry for simulated objects: procedural mugs, hooks, tables, boxes and external meshes.

Everything is built as a list of CONVEX PIECES (vertex arrays in the object frame), because
PhysX only simulates dynamic bodies with convex shapes, and one convex hull of a mug fills the
handle hole (see docs/scenes.md and ../shared stack notes). Procedural mugs are made of body
ring segments + a bottom disc + handle segments, so the hole survives by construction.

Ground truth that only evaluation may use is attached here too: which visual triangles form a
mug's handle (``visual_part``), the polygon of the handle opening, and the axis segments of
hooks (``hook_segments``), from which ``SimWorld.is_hooked`` decides whether a hook passes
through a handle.

External meshes: dynamic bodies get a CoACD decomposition cached on disk by a hash of the mesh
bytes and the parameters (``assets/coacd_cache``); static ones get one convex hull per
connected component (a rack becomes pole + peg + plate), which avoids the explosions a static
triangle mesh caused. Precompute the cache for shipped scenes with
``python -m services.sim.assets precompute services/sim/scenes/*.json``.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

REPO_ROOT = Path(__file__).resolve().parents[2]
COACD_CACHE_DIR = REPO_ROOT / "assets" / "coacd_cache"
COACD_THRESHOLD = 0.05  # CoACD concavity threshold; 0.05 keeps the beer mug's handle hole


class AssetError(ValueError):
    """A generator got bad parameters or a mesh could not be turned into collision pieces."""


@dataclass(frozen=True, eq=False)
class Geometry:
    """Collision and visual geometry of one object, in its own frame (metres).

    ``pieces``: convex collision pieces (each an (N, 3) float array).
    ``triangle_mesh``: optional (vertices, faces) used as a non-convex collision mesh instead
    of pieces; only for static bodies.
    ``visual_vertices``/``visual_faces``: the render mesh; ``visual_part[i]`` is 1 when
    triangle i is part of a mug handle (evaluation ground truth), else 0.
    ``handle_opening``: (K, 3) planar polygon spanning the handle hole, or None.
    ``hook_segments``: (S, 2, 3) axis segments of the parts that mugs hang on, or None.
    """

    pieces: tuple[np.ndarray, ...]
    visual_vertices: np.ndarray
    visual_faces: np.ndarray
    visual_part: np.ndarray
    triangle_mesh: tuple[np.ndarray, np.ndarray] | None = None
    handle_opening: np.ndarray | None = None
    hook_segments: np.ndarray | None = None

    def __post_init__(self) -> None:
        # geometry is cached and shared between worlds: make its arrays read-only
        arrays = [
            *self.pieces,
            self.visual_vertices,
            self.visual_faces,
            self.visual_part,
            *(self.triangle_mesh or ()),
            self.handle_opening,
            self.hook_segments,
        ]
        for a in arrays:
            if a is not None:
                a.flags.writeable = False

    @property
    def volume(self) -> float:
        # qhull's own volume: trimesh's hull repairs and re-checks each piece (0.04 s a mug)
        return float(sum(_hull_volume(p) for p in self.pieces))

    @property
    def bounds(self) -> np.ndarray:
        pts = (
            np.concatenate([*self.pieces, self.visual_vertices])
            if self.pieces
            else self.visual_vertices
        )
        return np.stack([pts.min(axis=0), pts.max(axis=0)])


# ----------------------------------------------------------------------------- helpers


def _hull_volume(points: np.ndarray) -> float:
    try:
        return float(ConvexHull(points).volume)
    except QhullError:  # flat or too few points
        return 0.0


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    return trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))


def _from_pieces(pieces: list[np.ndarray], part_of_piece: list[int], **extra) -> Geometry:
    """Visual mesh = the union of the pieces' hulls; part labels follow the pieces."""
    verts, faces, parts = [], [], []
    offset = 0
    clean = []
    for piece, part in zip(pieces, part_of_piece, strict=True):
        hull = _hull(piece)
        if hull.volume <= 1e-12:
            raise AssetError(f"degenerate convex piece with {len(piece)} points (zero volume)")
        clean.append(np.asarray(hull.vertices, dtype=np.float64))
        verts.append(hull.vertices)
        faces.append(hull.faces + offset)
        parts.append(np.full(len(hull.faces), part, dtype=np.uint8))
        offset += len(hull.vertices)
    return Geometry(
        pieces=tuple(clean),
        visual_vertices=np.concatenate(verts),
        visual_faces=np.concatenate(faces),
        visual_part=np.concatenate(parts),
        **extra,
    )


def box_points(half: tuple[float, float, float], center=(0.0, 0.0, 0.0)) -> np.ndarray:
    hx, hy, hz = half
    corners = np.array(
        [[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    )
    return corners + np.asarray(center, dtype=np.float64)


def _section(
    center: np.ndarray, u: np.ndarray, v: np.ndarray, radius: float, sides: int = 8
) -> np.ndarray:
    angles = np.arange(sides) * 2 * math.pi / sides
    return center + radius * (np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v)


def rod_pieces(path: np.ndarray, radius: float, sides: int = 8) -> list[np.ndarray]:
    """One convex prism per polyline segment, each extended by radius/2 so joints overlap."""
    path = np.asarray(path, dtype=np.float64)
    pieces = []
    for a, b in zip(path[:-1], path[1:]):
        d = b - a
        length = float(np.linalg.norm(d))
        if length < 1e-9:
            continue
        d = d / length
        helper = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        u = np.cross(d, helper)
        u /= np.linalg.norm(u)
        v = np.cross(d, u)
        a2, b2 = a - d * radius * 0.5, b + d * radius * 0.5
        pieces.append(
            np.concatenate([_section(a2, u, v, radius, sides), _section(b2, u, v, radius, sides)])
        )
    return pieces


def _check_positive(name: str, **values: float) -> None:
    for key, value in values.items():
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise AssetError(f"{name}: {key} must be a positive number, got {value!r}")


# ----------------------------------------------------------------------------- mugs

HANDLE_SHAPES = ("round", "square", "d")


def _handle_path(
    shape: str, x0: float, x_wall: float, reach: float, z_top: float, z_bot: float, n: int = 10
) -> np.ndarray:
    """Points (x, z) of a handle curve from (x0, z_top) round to (x0, z_bot).

    ``x_wall`` is the body surface, ``reach`` how far the curve sticks out beyond it.
    """
    zc, half = (z_top + z_bot) / 2, (z_top - z_bot) / 2
    if shape == "round":
        th = np.linspace(math.pi / 2, -math.pi / 2, n + 1)
        arc = np.stack([x_wall + reach * np.cos(th), zc + half * np.sin(th)], axis=1)
        return np.concatenate([[[x0, z_top]], arc, [[x0, z_bot]]])
    if shape == "square":
        return np.array(
            [[x0, z_top], [x_wall + reach, z_top], [x_wall + reach, z_bot], [x0, z_bot]]
        )
    if shape == "d":
        rc = 0.5 * min(reach, half)
        xo = x_wall + reach
        th1 = np.linspace(math.pi / 2, 0, 5)
        th2 = np.linspace(0, -math.pi / 2, 5)
        c1 = np.stack([xo - rc + rc * np.cos(th1), z_top - rc + rc * np.sin(th1)], axis=1)
        c2 = np.stack([xo - rc + rc * np.cos(th2), z_bot + rc + rc * np.sin(th2)], axis=1)
        return np.concatenate([[[x0, z_top]], c1, c2, [[x0, z_bot]]])
    raise AssetError(f"mug: handle_shape must be one of {HANDLE_SHAPES}, got {shape!r}")


def make_mug(
    radius: float = 0.04,
    height: float = 0.10,
    wall: float = 0.005,
    handle_shape: str = "round",
    handle_height: float = 0.06,
    handle_reach: float = 0.035,
    handle_thickness: float = 0.008,
    segments: int = 20,
) -> Geometry:
    """A mug standing on z = 0, axis z, handle along +x.

    ``handle_height``/``handle_reach`` are the centre-line extents of the handle (vertical span
    between its attachment points; how far it sticks out beyond the body). The hole is what
    is left inside after subtracting half the handle thickness.
    """
    _check_positive(
        "mug",
        radius=radius,
        height=height,
        wall=wall,
        handle_height=handle_height,
        handle_reach=handle_reach,
        handle_thickness=handle_thickness,
    )
    if wall >= radius * 0.5:
        raise AssetError(f"mug: wall {wall} must be less than half the radius {radius}")
    if handle_height + handle_thickness > height:
        raise AssetError(
            f"mug: handle_height {handle_height} + thickness does not fit the body height {height}"
        )
    t = handle_thickness / 2
    if handle_reach - t < 0.01 or handle_height - 2 * t < 0.01:
        raise AssetError(
            "mug: handle hole would be under 1 cm; increase handle_reach/handle_height"
        )
    pieces: list[np.ndarray] = []
    parts: list[int] = []
    # bottom disc
    ang = np.linspace(0, 2 * math.pi, segments, endpoint=False)
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    pieces.append(
        np.concatenate([np.c_[ring, np.zeros(segments)], np.c_[ring, np.full(segments, wall)]])
    )
    parts.append(0)
    # wall ring segments: outer arc (3 points) and inner chord, bottom to rim
    inner = radius - wall
    for i in range(segments):
        a0, a1 = ang[i], ang[i] + 2 * math.pi / segments
        am = (a0 + a1) / 2
        xy = [(radius * math.cos(a), radius * math.sin(a)) for a in (a0, am, a1)]
        xy += [(inner * math.cos(a), inner * math.sin(a)) for a in (a0, a1)]
        xy = np.array(xy)
        pieces.append(
            np.concatenate([np.c_[xy, np.full(5, wall * 0.5)], np.c_[xy, np.full(5, height)]])
        )
        parts.append(0)
    # handle along +x, in the plane y = 0, attached to the wall
    z_mid = height * 0.55
    z_top, z_bot = z_mid + handle_height / 2, z_mid - handle_height / 2
    centre = _handle_path(handle_shape, radius - wall / 2, radius, handle_reach, z_top, z_bot)
    path3 = np.c_[centre[:, 0], np.zeros(len(centre)), centre[:, 1]]
    for piece in rod_pieces(path3, t, sides=8):
        pieces.append(piece)
        parts.append(1)
    hole = _handle_path(handle_shape, radius, radius, handle_reach - t, z_top - t, z_bot + t)
    opening = np.c_[hole[:, 0], np.zeros(len(hole)), hole[:, 1]]
    return _from_pieces(pieces, parts, handle_opening=opening)


# ----------------------------------------------------------------------------- hooks

HOOK_KINDS = ("peg", "l_hook", "s_hook", "coat_rack_arm")


def make_hook(
    kind: str = "peg",
    length: float = 0.12,
    radius: float = 0.006,
    tilt_deg: float = 10.0,
    tip_height: float = 0.03,
    plate: bool = True,
) -> Geometry:
    """A wall hook: origin on the wall surface, +x out of the wall, z up.

    peg: a straight rod tilted up by ``tilt_deg``. l_hook: a horizontal arm with an upturned
    tip of ``tip_height``. s_hook: an S of wire hanging from a bracket, mugs hang in its lower
    bowl. coat_rack_arm: a rod tilted up (default 35 deg) with a knob at the end.
    ``hook_segments`` are the rod segments a handle can hang on.
    """
    _check_positive("hook", length=length, radius=radius)
    pieces: list[np.ndarray] = []
    if plate:
        pieces.append(box_points((0.004, 0.025, 0.04), center=(0.004, 0.0, 0.0)))
    if kind == "peg":
        th = math.radians(tilt_deg)
        path = np.array([[0.0, 0, 0], [length * math.cos(th), 0, length * math.sin(th)]])
        hang = path
    elif kind == "l_hook":
        _check_positive("hook", tip_height=tip_height)
        path = np.array([[0.0, 0, 0], [length, 0, 0], [length, 0, tip_height]])
        hang = path[:2]
    elif kind == "coat_rack_arm":
        th = math.radians(tilt_deg if tilt_deg != 10.0 else 35.0)
        tip = np.array([length * math.cos(th), 0, length * math.sin(th)])
        path = np.array([[0.0, 0, 0], tip])
        hang = path
        knob = trimesh.creation.icosphere(subdivisions=1, radius=radius * 2.2).vertices + tip
        pieces.append(np.asarray(knob))
    elif kind == "s_hook":
        # bracket out of the wall ending in a rail along y at z = 0; the S hooks over the rail
        rail_r = 0.005
        ru, rl = rail_r + radius, max(0.025, radius * 4)
        x0 = max(length - ru - 2 * rl, 0.035)
        pieces.append(box_points((x0 / 2, 0.004, 0.004), center=(x0 / 2, 0.0, 0.0)))
        pieces.extend(rod_pieces(np.array([[x0, -0.03, 0.0], [x0, 0.03, 0.0]]), rail_r))
        th_u = np.linspace(math.pi, 0, 7)
        upper = np.stack([x0 + ru * np.cos(th_u), np.zeros(7), ru * np.sin(th_u)], axis=1)
        xl, zl = x0 + ru + rl, -0.05
        th_l = np.linspace(math.pi, 2 * math.pi, 9)
        lower = np.stack([xl + rl * np.cos(th_l), np.zeros(9), zl + rl * np.sin(th_l)], axis=1)
        tip = np.array([[xl + rl, 0, zl + 0.015]])
        path = np.concatenate([upper, lower, tip])
        hang = lower
    else:
        raise AssetError(f"hook: kind must be one of {HOOK_KINDS}, got {kind!r}")
    pieces.extend(rod_pieces(path, radius))
    segments = np.stack([hang[:-1], hang[1:]], axis=1)
    return _from_pieces(pieces, [0] * len(pieces), hook_segments=segments)


def make_coat_rack(
    height: float = 1.6,
    arms: int = 4,
    arm_length: float = 0.14,
    radius: float = 0.008,
    arm_heights: tuple[float, ...] | list[float] = (),
) -> Geometry:
    """A free-standing rack: base plate, vertical pole, ``arms`` arms tilted up round the pole."""
    _check_positive("coat_rack", height=height, arm_length=arm_length, radius=radius)
    pole_r = 0.02
    pieces = [box_points((0.2, 0.2, 0.015), center=(0, 0, 0.015))]
    pieces += rod_pieces(np.array([[0, 0, 0.03], [0, 0, height]]), pole_r, sides=12)
    heights = list(arm_heights) or [height - 0.15 - 0.12 * (i % 2) for i in range(arms)]
    segs = []
    for i in range(arms):
        yaw = 2 * math.pi * i / arms
        d = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        th = math.radians(30)
        start = np.array([0, 0, heights[i]]) + d * pole_r * 0.5
        tip = start + arm_length * (d * math.cos(th) + np.array([0, 0, math.sin(th)]))
        pieces += rod_pieces(np.array([start, tip]), radius)
        pieces.append(
            np.asarray(trimesh.creation.icosphere(subdivisions=1, radius=radius * 2).vertices) + tip
        )
        segs.append([start, tip])
    return _from_pieces(pieces, [0] * len(pieces), hook_segments=np.array(segs))


# ----------------------------------------------------------------------------- furniture


def make_box(size: tuple[float, float, float] | list[float]) -> Geometry:
    if len(size) != 3:
        raise AssetError(f"box: size must be 3 numbers, got {size!r}")
    _check_positive("box", sx=size[0], sy=size[1], sz=size[2])
    return _from_pieces([box_points(tuple(s / 2 for s in size))], [0])


def make_table(
    size: tuple[float, float] | list[float] = (0.8, 0.6),
    height: float = 0.72,
    top_thickness: float = 0.03,
    leg: float = 0.04,
) -> Geometry:
    """A table standing on z = 0 with its top surface at ``height``."""
    if len(size) != 2:
        raise AssetError(f"table: size must be 2 numbers (x, y), got {size!r}")
    _check_positive(
        "table", sx=size[0], sy=size[1], height=height, top_thickness=top_thickness, leg=leg
    )
    sx, sy = size[0] / 2, size[1] / 2
    pieces = [box_points((sx, sy, top_thickness / 2), center=(0, 0, height - top_thickness / 2))]
    leg_h = (height - top_thickness) / 2
    for cx in (-sx + leg, sx - leg):
        for cy in (-sy + leg, sy - leg):
            pieces.append(box_points((leg / 2, leg / 2, leg_h), center=(cx, cy, leg_h)))
    return _from_pieces(pieces, [0] * len(pieces))


GENERATORS = {
    "mug": make_mug,
    "hook": make_hook,
    "coat_rack": make_coat_rack,
    "box": make_box,
    "table": make_table,
}


def procedural(generator: str, params: dict) -> Geometry:
    if generator not in GENERATORS:
        raise AssetError(f"unknown generator {generator!r}; known: {sorted(GENERATORS)}")
    try:
        key = json.dumps(params, sort_keys=True)
    except TypeError:
        raise AssetError(f"{generator}: params must be JSON data, got {params!r}") from None
    return _procedural_cached(generator, key)


@functools.lru_cache(maxsize=256)
def _procedural_cached(generator: str, params_json: str) -> Geometry:
    """Resets and repeated scenes rebuild the same geometry: build it once per process."""
    try:
        return GENERATORS[generator](**json.loads(params_json))
    except TypeError as exc:  # unknown parameter names
        raise AssetError(f"{generator}: {exc}") from None


# ----------------------------------------------------------------------------- external meshes

UP_AXES = ("z", "y")
COLLISION_MODES = ("coacd", "components", "convex_parts", "hull", "mesh")


def _load_mesh(path: Path, scale: np.ndarray, up_axis: str) -> trimesh.Trimesh:
    try:
        mesh = trimesh.load(str(path), force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types for bad files
        raise AssetError(f"{path.name}: cannot read mesh ({exc})") from None
    if len(mesh.faces) == 0:
        raise AssetError(f"{path.name}: mesh has no triangles")
    mesh = mesh.copy()
    if up_axis == "y":  # y-up (GLB/OBJ exports) -> z-up: rotate +90 deg about x
        mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    mesh.apply_scale(scale)
    return mesh


def _obj_groups(path: Path) -> list[np.ndarray]:
    """Vertices of each ``o``/``g`` group of an OBJ file (each group one convex piece)."""
    vertices, groups, current = [], {}, "default"
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            vertices.append([float(x) for x in line.split()[1:4]])
        elif line.startswith(("o ", "g ")):
            current = line[2:].strip() + f"#{len(groups)}"
        elif line.startswith("f "):
            groups.setdefault(current, set()).update(
                int(t.split("/")[0]) - 1 for t in line.split()[1:]
            )
    verts = np.array(vertices, dtype=np.float64)
    return [verts[sorted(ids)] for ids in groups.values()]


def mesh_hash(path: Path, *params) -> str:
    digest = hashlib.sha256(path.read_bytes())
    digest.update(json.dumps([str(p) for p in params]).encode())
    return digest.hexdigest()[:20]


def coacd_pieces(
    mesh: trimesh.Trimesh, key: str, cache_dir: Path = COACD_CACHE_DIR
) -> list[np.ndarray]:
    """CoACD decomposition, cached as ``<key>.npz``. Computing it takes tens of seconds."""
    cache = cache_dir / f"{key}.npz"
    if cache.exists():
        with np.load(cache) as data:
            return [data[k] for k in sorted(data.files, key=lambda s: int(s.split("_")[1]))]
    import coacd  # imported lazily: only needed on a cache miss

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), threshold=COACD_THRESHOLD
    )
    pieces = [np.asarray(v, dtype=np.float64) for v, _ in parts]
    if not pieces:
        raise AssetError(f"CoACD returned no pieces for cache key {key}")
    cache_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=cache_dir, suffix=".npz")
    os.close(fd)
    np.savez(tmp, **{f"piece_{i}": p for i, p in enumerate(pieces)})
    os.chmod(tmp, 0o644)  # mkstemp makes 0600; the cache is shared and committed
    os.replace(tmp, cache)
    return pieces


def _part_labels(
    vertices: np.ndarray, faces: np.ndarray, part_box: np.ndarray | None
) -> np.ndarray:
    if part_box is None:
        return np.zeros(len(faces), dtype=np.uint8)
    centroids = vertices[faces].mean(axis=1)
    inside = np.all((centroids >= part_box[0]) & (centroids <= part_box[1]), axis=1)
    return inside.astype(np.uint8)


def external(
    path: Path,
    scale: np.ndarray,
    up_axis: str,
    collision: str,
    collision_path: Path | None = None,
    handle_box: np.ndarray | None = None,
    handle_opening: np.ndarray | None = None,
    hook_segments: np.ndarray | None = None,
) -> Geometry:
    """Geometry of an external mesh file; ``collision`` picks how its collision is made.

    coacd: CoACD pieces (cached); components: one hull per connected component;
    convex_parts: each ``o``/``g`` group of ``collision_path`` (an OBJ) is one piece;
    hull: one convex hull (fills holes!); mesh: the triangle mesh itself (static only).
    ``handle_box`` (2x3, object frame after scaling) marks handle triangles for part labels.
    """
    if up_axis not in UP_AXES:
        raise AssetError(f"up_axis must be one of {UP_AXES}, got {up_axis!r}")
    mesh = _load_mesh(path, scale, up_axis)
    src = collision_path or path
    triangle_mesh = None
    if collision == "coacd":
        pieces = coacd_pieces(
            _load_mesh(src, scale, up_axis),
            mesh_hash(src, scale.tolist(), up_axis, COACD_THRESHOLD),
        )
    elif collision == "components":
        pieces = [
            np.asarray(c.vertices)
            for c in _load_mesh(src, scale, up_axis).split(only_watertight=False)
        ]
    elif collision == "convex_parts":
        if src.suffix.lower() != ".obj":
            raise AssetError(f"{src.name}: convex_parts needs an OBJ with one group per piece")
        pieces = [p * scale for p in _obj_groups(src)]
        if up_axis == "y":
            pieces = [p[:, [0, 2, 1]] * np.array([1, -1, 1]) for p in pieces]
    elif collision == "hull":
        pieces = [np.asarray(_load_mesh(src, scale, up_axis).convex_hull.vertices)]
    elif collision == "mesh":
        cm = _load_mesh(src, scale, up_axis)
        pieces, triangle_mesh = [], (np.asarray(cm.vertices), np.asarray(cm.faces))
    else:
        raise AssetError(f"collision must be one of {COLLISION_MODES}, got {collision!r}")
    good = []
    with np.errstate(invalid="ignore", divide="ignore"):  # flat parts (plates of zero volume)
        for p in pieces:
            hull = _hull(p) if len(p) >= 4 else None
            if hull is not None and hull.volume > 1e-10:
                good.append(np.asarray(hull.vertices))
    if not good and triangle_mesh is None:
        raise AssetError(f"{src.name}: {collision} produced no usable convex piece")
    verts, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    return Geometry(
        pieces=tuple(good),
        visual_vertices=verts,
        visual_faces=faces,
        visual_part=_part_labels(verts, faces, handle_box),
        triangle_mesh=triangle_mesh,
        handle_opening=handle_opening,
        hook_segments=hook_segments,
    )


def _precompute(scene_paths: list[str]) -> None:
    from services.sim.scene import load_scene  # local import: scene imports this module

    for scene_path in scene_paths:
        scene = load_scene(scene_path)
        for obj in scene.objects:
            if obj.geometry.mesh is not None and obj.geometry.collision == "coacd":
                geom = obj.geometry.build()
                print(f"{scene_path}: {obj.id}: {len(geom.pieces)} CoACD pieces cached")


if __name__ == "__main__":  # CoACD may spawn workers; keep this guard
    if len(sys.argv) >= 3 and sys.argv[1] == "precompute":
        _precompute(sys.argv[2:])
    else:
        print("usage: python -m services.sim.assets precompute SCENE.json [...]")

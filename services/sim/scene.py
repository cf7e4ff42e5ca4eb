"""Scene files (JSON, documented in docs/scenes.md) and the randomised hook-scene generator.

``load_scene(path)`` validates everything at load and raises ``SceneError`` whose message names
the file and the field, e.g. ``hook_wall.json: objects[3].pose.position: expected 3 numbers``.
``random_scene(seed, **options)`` builds a hook scene from a seed (same seed, same scene).
"""

from __future__ import annotations

import json
import math
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from hanging.schema import Pose
from scipy.spatial.transform import Rotation

from services.sim import assets, poses

BODY_TYPES = ("static", "kinematic", "dynamic")
ID_PATTERN = re.compile(r"^[a-z][a-z0-9]*(_[a-z0-9]+)*$")
CLASS_PATTERN = re.compile(r"^[A-Z][A-Za-z0-9]*$")
RESERVED_IDS = ("floor", "gripper")


class SceneError(ValueError):
    """A scene file is invalid; the message names the file and the field."""


@dataclass(frozen=True, eq=False)
class GeometrySpec:
    """Either a procedural ``generator`` with ``params`` or an external ``mesh`` file."""

    generator: str | None = None
    params: dict = field(default_factory=dict)
    mesh: Path | None = None
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    up_axis: str = "z"
    collision: str = "coacd"  # for meshes: coacd | components | convex_parts | hull | mesh
    collision_mesh: Path | None = None
    handle_box: np.ndarray | None = None  # (2, 3) min/max corner, object frame
    handle_opening: np.ndarray | None = None  # (K, 3) polygon, object frame
    hook_segments: np.ndarray | None = None  # (S, 2, 3), object frame

    def build(self) -> assets.Geometry:
        if self.generator is not None:
            return assets.procedural(self.generator, self.params)
        return assets.external(
            self.mesh,
            np.asarray(self.scale),
            self.up_axis,
            self.collision,
            self.collision_mesh,
            self.handle_box,
            self.handle_opening,
            self.hook_segments,
        )


@dataclass(frozen=True, eq=False)
class ObjectSpec:
    id: str
    cls: str  # ontology class label: Mug, Hook, Table, Wall, Rack, ...
    geometry: GeometrySpec
    pose: Pose = Pose()
    body: str = "static"
    mass: float | None = None  # kg; None: density 500 kg/m^3 times the geometric volume
    friction: float = 0.8
    restitution: float = 0.0
    color: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)


@dataclass(frozen=True)
class CameraSpec:
    name: str = "head_cam"
    width: int = 320
    height: int = 240
    fx: float = 0.0  # 0: derived from fovy_deg
    fy: float = 0.0
    cx: float = 0.0  # 0: image centre
    cy: float = 0.0
    fovy_deg: float = 60.0
    near: float = 0.05
    far: float = 10.0
    pose: Pose = Pose()  # camera-to-world, OpenCV optical axes

    def focal(self) -> tuple[float, float, float, float]:
        fy = self.fy or (self.height / 2) / math.tan(math.radians(self.fovy_deg) / 2)
        fx = self.fx or fy
        return fx, fy, self.cx or self.width / 2, self.cy or self.height / 2


ROBOT_BASE = (0.3, 0.0, 0.4)  # random scenes' robot base (random_scene says why)


@dataclass(frozen=True)
class RobotSpec:
    base: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reach: float = 1.8  # metres from the base the gripper can get to
    gripper_pose: Pose = Pose(position=(0.3, 0.0, 1.0))
    gripper_size: tuple[float, float, float] = (0.04, 0.08, 0.04)
    cameras: tuple[CameraSpec, ...] = (CameraSpec(),)


@dataclass(frozen=True)
class FloorSpec:
    size: tuple[float, float] = (8.0, 8.0)
    friction: float = 0.8
    color: tuple[float, float, float, float] = (0.55, 0.5, 0.45, 1.0)


@dataclass(frozen=True, eq=False)
class Scene:
    name: str
    objects: tuple[ObjectSpec, ...]
    floor: FloorSpec = FloorSpec()
    robot: RobotSpec = RobotSpec()
    source: str = ""  # file it came from, or "random_scene(seed=...)"
    seed: int | None = None  # set for generated scenes: reset(seed) regenerates
    options: dict = field(default_factory=dict)  # random_scene options, for regeneration

    def object(self, obj_id: str) -> ObjectSpec:
        for obj in self.objects:
            if obj.id == obj_id:
                return obj
        raise KeyError(obj_id)


# ----------------------------------------------------------------------------- loading


class _Reader:
    """Typed access to parsed JSON that raises SceneError naming the file and the field."""

    def __init__(self, file_name: str, base_dir: Path):
        self.file_name, self.base_dir = file_name, base_dir

    def fail(self, where: str, msg: str):
        raise SceneError(f"{self.file_name}: {where}: {msg}")

    def obj(self, value, where: str, allowed: set[str]) -> dict:
        if not isinstance(value, dict):
            self.fail(where, f"expected an object, got {type(value).__name__}")
        unknown = sorted(set(value) - allowed)
        if unknown:
            self.fail(
                f"{where}.{unknown[0]}" if where else unknown[0],
                f"unknown field (allowed: {', '.join(sorted(allowed))})",
            )
        return value

    def number(self, value, where: str, lo: float = -math.inf, hi: float = math.inf) -> float:
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
        ):
            self.fail(where, f"expected a number, got {value!r}")
        if not lo <= value <= hi:
            self.fail(where, f"{value} is outside [{lo}, {hi}]")
        return float(value)

    def vec(
        self, value, where: str, n: int, lo: float = -math.inf, hi: float = math.inf
    ) -> tuple[float, ...]:
        if (
            not isinstance(value, list)
            or len(value) != n
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)
        ):
            self.fail(where, f"expected {n} numbers, got {value!r}")
        return tuple(self.number(v, f"{where}[{i}]", lo, hi) for i, v in enumerate(value))

    def string(
        self,
        value,
        where: str,
        choices: tuple[str, ...] | None = None,
        pattern: re.Pattern | None = None,
    ) -> str:
        if not isinstance(value, str):
            self.fail(where, f"expected a string, got {value!r}")
        if choices is not None and value not in choices:
            self.fail(where, f"{value!r} is not one of {', '.join(choices)}")
        if pattern is not None and not pattern.match(value):
            self.fail(where, f"{value!r} does not match {pattern.pattern}")
        return value

    def path(self, value, where: str) -> Path:
        rel = self.string(value, where)
        path = (self.base_dir / rel).resolve()
        if not path.is_file():
            self.fail(where, f"file not found: {path}")
        return path

    def pose(self, value, where: str, allow_look_at: bool = False) -> Pose:
        allowed = {"position", "orientation"} | ({"look_at"} if allow_look_at else set())
        d = self.obj(value, where, allowed)
        if "position" not in d:
            self.fail(f"{where}.position", "missing")
        pos = self.vec(d["position"], f"{where}.position", 3, -100, 100)
        if "look_at" in d:
            if "orientation" in d:
                self.fail(f"{where}.look_at", "give either orientation or look_at, not both")
            target = self.vec(d["look_at"], f"{where}.look_at", 3, -100, 100)
            try:
                return poses.look_at(pos, target)
            except ValueError as exc:
                self.fail(f"{where}.look_at", str(exc))
        quat = np.asarray(self.vec(d.get("orientation", [1, 0, 0, 0]), f"{where}.orientation", 4))
        norm = float(np.linalg.norm(quat))
        if norm < 1e-6:
            self.fail(f"{where}.orientation", "quaternion (w, x, y, z) has zero length")
        return Pose(position=pos, orientation=tuple(float(q) for q in quat / norm))

    def color(self, value, where: str) -> tuple[float, float, float, float]:
        if isinstance(value, list) and len(value) == 3:
            value = [*value, 1.0]
        return self.vec(value, where, 4, 0.0, 1.0)


def _geometry(r: _Reader, d, where: str) -> GeometrySpec:
    d = r.obj(
        d,
        where,
        {
            "generator",
            "params",
            "mesh",
            "scale",
            "up_axis",
            "collision",
            "collision_mesh",
            "handle",
            "hook_segments",
        },
    )
    has_gen, has_mesh = "generator" in d, "mesh" in d
    if has_gen == has_mesh:
        r.fail(where, "give exactly one of 'generator' or 'mesh'")
    if has_gen:
        gen = r.string(d["generator"], f"{where}.generator", tuple(sorted(assets.GENERATORS)))
        params = d.get("params", {})
        if not isinstance(params, dict):
            r.fail(f"{where}.params", "expected an object")
        spec = GeometrySpec(generator=gen, params=params)
    else:
        scale = d.get("scale", 1.0)
        scale = (
            (r.number(scale, f"{where}.scale", 1e-4, 1e3),) * 3
            if not isinstance(scale, list)
            else r.vec(scale, f"{where}.scale", 3, 1e-4, 1e3)
        )
        handle = r.obj(d.get("handle", {}), f"{where}.handle", {"box", "opening"})
        box = opening = segments = None
        if "box" in handle:
            box = np.array(
                [
                    r.vec(c, f"{where}.handle.box[{i}]", 3)
                    for i, c in enumerate(_list(r, handle["box"], f"{where}.handle.box", 2))
                ]
            )
        if "opening" in handle:
            opening = np.array(
                [
                    r.vec(c, f"{where}.handle.opening[{i}]", 3)
                    for i, c in enumerate(
                        _list(r, handle["opening"], f"{where}.handle.opening", None, 3)
                    )
                ]
            )
        if "hook_segments" in d:
            segs = _list(r, d["hook_segments"], f"{where}.hook_segments", None, 1)
            segments = np.array(
                [
                    [
                        r.vec(p, f"{where}.hook_segments[{i}][{j}]", 3)
                        for j, p in enumerate(_list(r, s, f"{where}.hook_segments[{i}]", 2))
                    ]
                    for i, s in enumerate(segs)
                ]
            )
        spec = GeometrySpec(
            mesh=r.path(d["mesh"], f"{where}.mesh"),
            scale=scale,
            up_axis=r.string(d.get("up_axis", "z"), f"{where}.up_axis", assets.UP_AXES),
            collision=r.string(
                d.get("collision", "coacd"), f"{where}.collision", assets.COLLISION_MODES
            ),
            collision_mesh=r.path(d["collision_mesh"], f"{where}.collision_mesh")
            if "collision_mesh" in d
            else None,
            handle_box=box,
            handle_opening=opening,
            hook_segments=segments,
        )
    return spec


def _list(r: _Reader, value, where: str, n: int | None = None, at_least: int = 0) -> list:
    if not isinstance(value, list) or (n is not None and len(value) != n) or len(value) < at_least:
        want = f"{n} items" if n is not None else f"a list of at least {at_least} items"
        r.fail(where, f"expected {want}, got {value!r}")
    return value


def _object(r: _Reader, d, where: str) -> ObjectSpec:
    d = r.obj(
        d,
        where,
        {"id", "class", "geometry", "pose", "body", "mass", "friction", "restitution", "color"},
    )
    for key in ("id", "class", "geometry"):
        if key not in d:
            r.fail(f"{where}.{key}", "missing")
    obj_id = r.string(d["id"], f"{where}.id", pattern=ID_PATTERN)
    if obj_id in RESERVED_IDS:
        r.fail(f"{where}.id", f"{obj_id!r} is reserved")
    body = r.string(d.get("body", "static"), f"{where}.body", BODY_TYPES)
    mass = r.number(d["mass"], f"{where}.mass", 1e-4, 1e4) if "mass" in d else None
    return ObjectSpec(
        id=obj_id,
        cls=r.string(d["class"], f"{where}.class", pattern=CLASS_PATTERN),
        geometry=_geometry(r, d["geometry"], f"{where}.geometry"),
        pose=r.pose(d.get("pose", {"position": [0, 0, 0]}), f"{where}.pose"),
        body=body,
        mass=mass,
        friction=r.number(d.get("friction", 0.8), f"{where}.friction", 0.0, 5.0),
        restitution=r.number(d.get("restitution", 0.0), f"{where}.restitution", 0.0, 1.0),
        color=r.color(d.get("color", [0.7, 0.7, 0.7, 1.0]), f"{where}.color"),
    )


def _camera(r: _Reader, d, where: str) -> CameraSpec:
    d = r.obj(
        d, where, {"name", "resolution", "fovy_deg", "fx", "fy", "cx", "cy", "near", "far", "pose"}
    )
    if "fovy_deg" in d and ("fx" in d or "fy" in d):
        r.fail(f"{where}.fovy_deg", "give either fovy_deg or fx/fy, not both")
    width, height = (
        int(v) for v in r.vec(d.get("resolution", [320, 240]), f"{where}.resolution", 2, 16, 4096)
    )
    near = r.number(d.get("near", 0.05), f"{where}.near", 1e-3, 10)
    far = r.number(d.get("far", 10.0), f"{where}.far", near + 1e-3, 1000)
    return CameraSpec(
        name=r.string(d.get("name", "head_cam"), f"{where}.name", pattern=ID_PATTERN),
        width=width,
        height=height,
        fovy_deg=r.number(d.get("fovy_deg", 60.0), f"{where}.fovy_deg", 1, 170),
        fx=r.number(d.get("fx", 0.0), f"{where}.fx", 0, 1e5),
        fy=r.number(d.get("fy", 0.0), f"{where}.fy", 0, 1e5),
        cx=r.number(d.get("cx", 0.0), f"{where}.cx", 0, width),
        cy=r.number(d.get("cy", 0.0), f"{where}.cy", 0, height),
        near=near,
        far=far,
        pose=r.pose(
            d.get("pose", {"position": [0, 0, 1.2], "look_at": [1, 0, 1]}),
            f"{where}.pose",
            allow_look_at=True,
        ),
    )


def _robot(r: _Reader, d, where: str) -> RobotSpec:
    d = r.obj(d, where, {"base", "reach", "gripper", "cameras"})
    grip = r.obj(d.get("gripper", {}), f"{where}.gripper", {"pose", "size"})
    cams = _list(r, d.get("cameras", [{}]), f"{where}.cameras", None, 1)
    cameras = tuple(_camera(r, c, f"{where}.cameras[{i}]") for i, c in enumerate(cams))
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        r.fail(f"{where}.cameras", f"duplicate camera names {names}")
    return RobotSpec(
        base=r.vec(d.get("base", [0, 0, 0]), f"{where}.base", 3, -100, 100),
        reach=r.number(d.get("reach", 1.8), f"{where}.reach", 0.1, 20),
        gripper_pose=r.pose(grip.get("pose", {"position": [0.3, 0, 1.0]}), f"{where}.gripper.pose"),
        gripper_size=r.vec(
            grip.get("size", [0.04, 0.08, 0.04]), f"{where}.gripper.size", 3, 1e-3, 1
        ),
        cameras=cameras,
    )


def parse_scene(data, file_name: str = "<scene>", base_dir: Path | str = ".") -> Scene:
    r = _Reader(file_name, Path(base_dir))
    d = r.obj(data, "", {"name", "floor", "objects", "robot"})
    floor = r.obj(d.get("floor", {}), "floor", {"size", "friction", "color"})
    objs = _list(r, d.get("objects", []), "objects")
    objects = tuple(_object(r, o, f"objects[{i}]") for i, o in enumerate(objs))
    seen: dict[str, int] = {}
    for i, obj in enumerate(objects):
        if obj.id in seen:
            r.fail(f"objects[{i}].id", f"duplicate id {obj.id!r} (also objects[{seen[obj.id]}])")
        seen[obj.id] = i
        if (
            obj.geometry.collision == "mesh"
            and obj.geometry.mesh is not None
            and obj.body == "dynamic"
        ):
            r.fail(
                f"objects[{i}].geometry.collision",
                "'mesh' (triangle mesh) works only for static or kinematic bodies",
            )
    return Scene(
        name=r.string(d.get("name", Path(file_name).stem), "name"),
        objects=objects,
        floor=FloorSpec(
            size=r.vec(floor.get("size", [8.0, 8.0]), "floor.size", 2, 0.1, 1000),
            friction=r.number(floor.get("friction", 0.8), "floor.friction", 0, 5),
            color=r.color(floor.get("color", [0.55, 0.5, 0.45, 1.0]), "floor.color"),
        ),
        robot=_robot(r, d.get("robot", {}), "robot"),
        source=file_name,
    )


def load_scene(path: str | os.PathLike, build_geometry: bool = True) -> Scene:
    """Read and validate a scene file; with ``build_geometry`` also build every object's
    geometry (procedural parameters, mesh files, CoACD cache) so that those fail here too."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SceneError(f"{path.name}: cannot read ({exc.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SceneError(
            f"{path.name}: line {exc.lineno} column {exc.colno}: invalid JSON ({exc.msg})"
        ) from None
    scene = parse_scene(data, path.name, path.parent)
    scene = Scene(scene.name, scene.objects, scene.floor, scene.robot, source=str(path))
    if build_geometry:
        check_geometry(scene)
    return scene


def check_geometry(scene: Scene) -> None:
    """Build every object's geometry now so that bad generator params fail at load."""
    name = Path(scene.source).name or scene.name
    for i, obj in enumerate(scene.objects):
        try:
            obj.geometry.build()
        except assets.AssetError as exc:
            raise SceneError(f"{name}: objects[{i}].geometry: {exc}") from None


# ----------------------------------------------------------------------------- hanging poses


def hang_pose(
    mug: assets.Geometry, segment_world: np.ndarray, fraction: float, hook_radius: float
) -> Pose:
    """A mug pose with the hook segment through its handle hole, resting near the hole's top.

    The handle (+x of the mug) points up; the hole's normal (mug y) runs along the segment.
    """
    if mug.handle_opening is None:
        raise ValueError("hang_pose: the mug has no handle opening")
    p0, p1 = np.asarray(segment_world[0]), np.asarray(segment_world[1])
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    up = np.array([0.0, 0.0, 1.0])
    x_axis = up - d * (up @ d)
    x_axis /= np.linalg.norm(x_axis)
    rot = Rotation.from_matrix(np.stack([x_axis, d, np.cross(x_axis, d)], axis=1))
    hole = mug.handle_opening
    x_in = hole[:, 0].max()
    z_mid = (hole[:, 2].max() + hole[:, 2].min()) / 2
    anchor = np.array(
        [x_in - hook_radius - 0.004, 0.0, z_mid]
    )  # mug-frame point that sits on the hook
    point = p0 + fraction * (p1 - p0)
    return poses.make_pose(point - rot.apply(anchor), rot)


# ----------------------------------------------------------------------------- random scenes

MUG_COLORS = [
    (0.85, 0.2, 0.2),
    (0.2, 0.45, 0.85),
    (0.95, 0.8, 0.2),
    (0.25, 0.7, 0.35),
    (0.9, 0.9, 0.88),
    (0.6, 0.3, 0.7),
    (0.95, 0.5, 0.15),
    (0.15, 0.15, 0.18),
]


def _random_mug_params(rng: np.random.Generator) -> dict:
    radius = float(rng.uniform(0.033, 0.048))
    height = float(rng.uniform(0.085, 0.12))
    thick = float(rng.uniform(0.007, 0.01))
    return {
        "radius": round(radius, 4),
        "height": round(height, 4),
        "wall": round(float(rng.uniform(0.004, 0.007)), 4),
        "handle_shape": str(rng.choice(assets.HANDLE_SHAPES)),
        "handle_height": round(float(rng.uniform(0.045, min(0.07, height - thick - 0.015))), 4),
        "handle_reach": round(float(rng.uniform(0.028, 0.042)), 4),
        "handle_thickness": round(thick, 4),
    }


def random_scene(seed: int, **options) -> Scene:
    """A randomised hook scene: a wall with hooks (or a coat rack), hanging mugs, a table.

    Options (defaults): hooks=3, hanging=2, on_table=2, on_floor=1, support="wall" | "rack",
    resolution=(320, 240), robot_base=ROBOT_BASE. Hook kinds, heights and lengths, mug sizes,
    handle shapes and colours and the camera placement are drawn from
    ``numpy.random.default_rng(seed)``.
    """
    opts = {
        "hooks": 3,
        "hanging": 2,
        "on_table": 2,
        "on_floor": 1,
        "support": "wall",
        "resolution": (320, 240),
        "robot_base": ROBOT_BASE,
    }
    unknown = set(options) - set(opts)
    if unknown:
        raise TypeError(f"random_scene: unknown options {sorted(unknown)}")
    opts.update(options)
    if opts["hanging"] > opts["hooks"] and opts["support"] == "wall":
        raise ValueError("random_scene: more hanging mugs than hooks")
    rng = np.random.default_rng(seed)
    objects: list[ObjectSpec] = []
    wall_x = 1.1
    yaw180 = (0.0, 0.0, 0.0, 1.0)  # hooks point -x, out of the wall towards the robot
    hang_sites: list[tuple[str, np.ndarray, float]] = []  # (hook id, world segment, hook radius)
    if opts["support"] == "wall":
        objects.append(
            ObjectSpec(
                "wall_1",
                "Wall",
                GeometrySpec("box", {"size": [0.1, 3.0, 2.5]}),
                Pose((wall_x + 0.05, 0.0, 1.25)),
                color=(0.85, 0.85, 0.8, 1.0),
            )
        )
        ys = np.linspace(-0.45, 0.45, opts["hooks"]) if opts["hooks"] > 1 else np.array([0.0])
        for i, y in enumerate(ys, start=1):
            kind = str(rng.choice(assets.HOOK_KINDS))
            params = {
                "kind": kind,
                "length": round(float(rng.uniform(0.12, 0.16)), 3),
                "radius": round(float(rng.uniform(0.005, 0.008)), 4),
            }
            if kind == "peg":
                params["tilt_deg"] = round(float(rng.uniform(5, 15)), 1)
            pose = Pose(
                (
                    wall_x,
                    float(y + rng.uniform(-0.03, 0.03)),
                    round(float(rng.uniform(1.0, 1.45)), 3),
                ),
                yaw180,
            )
            spec = ObjectSpec(
                f"hook_{i}",
                "Hook",
                GeometrySpec("hook", params),
                pose,
                color=(0.3, 0.3, 0.32, 1.0),
                friction=0.6,
            )
            objects.append(spec)
            geom = spec.geometry.build()
            seg = (
                geom.hook_segments[len(geom.hook_segments) // 2]
                if kind == "s_hook"
                else geom.hook_segments[0]
            )
            hang_sites.append((spec.id, poses.transform_points(pose, seg), params["radius"]))
    else:
        params = {"height": 1.6, "arms": max(opts["hooks"], 2), "arm_length": 0.16}
        pose = Pose(
            (0.9, 0.0, 0.0),
            poses.wxyz(Rotation.from_euler("z", float(rng.uniform(0, 90)), degrees=True)),
        )
        spec = ObjectSpec(
            "rack_1", "Rack", GeometrySpec("coat_rack", params), pose, color=(0.45, 0.3, 0.2, 1.0)
        )
        objects.append(spec)
        geom = spec.geometry.build()
        for seg in geom.hook_segments:
            hang_sites.append((spec.id, poses.transform_points(pose, seg), 0.008))
    table_x = round(float(rng.uniform(0.55, 0.7)), 3)
    table_y = round(float(rng.choice([-0.55, 0.55])), 3)
    table_h = 0.72
    objects.append(
        ObjectSpec(
            "table_1",
            "Table",
            GeometrySpec("table", {"size": [0.6, 0.5], "height": table_h}),
            Pose((table_x, table_y, 0.0)),
            color=(0.6, 0.45, 0.3, 1.0),
        )
    )
    mug_n = 0

    def add_mug(pose_fn) -> None:
        nonlocal mug_n
        mug_n += 1
        params = _random_mug_params(rng)
        color = MUG_COLORS[int(rng.integers(len(MUG_COLORS)))]
        geom = assets.make_mug(**params)
        objects.append(
            ObjectSpec(
                f"mug_{mug_n}",
                "Mug",
                GeometrySpec("mug", params),
                pose_fn(geom, params),
                body="dynamic",
                mass=round(float(rng.uniform(0.2, 0.35)), 3),
                friction=0.8,
                color=(*color, 1.0),
            )
        )

    for site in rng.permutation(len(hang_sites))[: opts["hanging"]]:
        _, seg, hook_r = hang_sites[int(site)]
        add_mug(lambda g, p, seg=seg, hook_r=hook_r: hang_pose(g, seg, 0.7, hook_r))
    slots = [(-0.15, -0.1), (0.15, 0.12), (0.0, 0.15), (-0.12, 0.12)]
    for i in range(opts["on_table"]):
        dx, dy = slots[i % len(slots)]
        yaw = float(rng.uniform(0, 360))
        add_mug(
            lambda g, p, dx=dx, dy=dy, yaw=yaw: poses.make_pose(
                (table_x + dx, table_y + dy, table_h + 0.001),
                Rotation.from_euler("z", yaw, degrees=True),
            )
        )
    for i in range(opts["on_floor"]):
        # on the floor, on the side away from the table, 14 cm apart, clear of a rack's base
        y0 = 0.05 if opts["support"] == "wall" else 0.35
        y = -np.sign(table_y) * (y0 + 0.14 * i) + float(rng.uniform(-0.02, 0.02))
        pos = (float(rng.uniform(0.6, 0.85)), float(y), 0.001)
        yaw = float(rng.uniform(0, 360))
        add_mug(
            lambda g, p, pos=pos, yaw=yaw: poses.make_pose(
                pos, Rotation.from_euler("z", yaw, degrees=True)
            )
        )
    eye = (
        float(rng.uniform(-0.45, -0.2)),
        float(rng.uniform(-0.2, 0.2)),
        float(rng.uniform(1.3, 1.5)),
    )
    look_z = (0.8, 0.95) if opts["support"] == "wall" else (0.95, 1.05)
    target = (wall_x - 0.3, 0.0, float(rng.uniform(*look_z)))
    w, h = opts["resolution"]
    camera = CameraSpec(width=int(w), height=int(h), pose=poses.look_at(eye, target))
    gripper = Pose((0.3, float(np.sign(table_y)) * 0.5, 1.25))
    # The robot stands where it reaches every hook, mug and table spot of the scene (its
    # base 0.3 m towards the wall, on a 0.4 m pedestal: at most 1.52 m to any hook or mug
    # top over 70 scenes). At the origin half of them were beyond 1.65 m and hanging mugs
    # out of its reach (a lift path off such a hook cannot be followed).
    robot = RobotSpec(base=tuple(float(v) for v in opts["robot_base"]), gripper_pose=gripper,
                      cameras=(camera,))
    return Scene(
        f"random_{seed}",
        tuple(objects),
        robot=robot,
        source=f"random_scene(seed={seed})",
        seed=int(seed),
        options=dict(options),
    )


# ----------------------------------------------------------------------------- saving


def _pose_json(p: Pose) -> dict:
    return {
        "position": [round(v, 6) for v in p.position],
        "orientation": [round(v, 6) for v in p.orientation],
    }


def scene_to_json(scene: Scene, base_dir: Path | str = ".") -> dict:
    """The scene as JSON data (mesh paths relative to ``base_dir``), loadable by parse_scene."""
    base_dir = Path(base_dir).resolve()
    objs = []
    for o in scene.objects:
        g = o.geometry
        if g.generator is not None:
            geom = {"generator": g.generator, "params": g.params}
        else:
            geom = {
                "mesh": os.path.relpath(g.mesh, base_dir),
                "scale": list(g.scale),
                "up_axis": g.up_axis,
                "collision": g.collision,
            }
            if g.collision_mesh is not None:
                geom["collision_mesh"] = os.path.relpath(g.collision_mesh, base_dir)
            handle = {
                k: v.tolist()
                for k, v in (("box", g.handle_box), ("opening", g.handle_opening))
                if v is not None
            }
            if handle:
                geom["handle"] = handle
            if g.hook_segments is not None:
                geom["hook_segments"] = g.hook_segments.tolist()
        d = {
            "id": o.id,
            "class": o.cls,
            "geometry": geom,
            "pose": _pose_json(o.pose),
            "body": o.body,
            "friction": o.friction,
            "restitution": o.restitution,
            "color": list(o.color),
        }
        if o.mass is not None:
            d["mass"] = o.mass
        objs.append(d)
    r = scene.robot
    cams = [
        {
            "name": c.name,
            "resolution": [c.width, c.height],
            **({"fx": c.fx, "fy": c.fy} if c.fx else {"fovy_deg": c.fovy_deg}),
            "near": c.near,
            "far": c.far,
            "pose": _pose_json(c.pose),
        }
        for c in r.cameras
    ]
    return {
        "name": scene.name,
        "floor": {
            "size": list(scene.floor.size),
            "friction": scene.floor.friction,
            "color": list(scene.floor.color),
        },
        "objects": objs,
        "robot": {
            "base": list(r.base),
            "reach": r.reach,
            "gripper": {"pose": _pose_json(r.gripper_pose), "size": list(r.gripper_size)},
            "cameras": cams,
        },
    }


def save_scene(scene: Scene, path: str | os.PathLike) -> None:
    """Write the scene as a JSON scene file, atomically."""
    path = Path(path)
    text = json.dumps(scene_to_json(scene, path.parent), indent=1)
    # keep short number lists on one line: a scene file is read by people
    text = re.sub(
        r"\[\s+([-0-9.e,\s]+?)\s+\]", lambda m: "[" + " ".join(m.group(1).split()) + "]", text
    )
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".json.tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text + "\n")
    os.chmod(tmp, 0o644)  # mkstemp makes 0600
    os.replace(tmp, path)

"""The simulated world: a SAPIEN 3 scene (PhysX on the CPU, optional Vulkan rendering).

Pure: never imports zenoh or msgpack. Time is simulation time, advanced only by ``step``
(lock-step); a real-time clock is the node's business (it calls ``step`` at the wall rate).

Ground-truth accessors (``object_pose``, ``true_contacts``, ``is_hooked``, ``is_on_floor``,
the GroundTruthFrame of ``render``) are for training labels and evaluation only; the agent's
services must never see them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dataclasses import replace

import cv2
import numpy as np
import sapien
from hanging.schema import (Action, ActionResult, CameraIntrinsics, Frame, GroundTruthFrame, Pose,
                            RobotDescription)

from services.sim import assets, poses
from services.sim.placements import rearranged
from services.sim.scene import CameraSpec, ObjectSpec, Scene, random_scene

FLOOR_ID, GRIPPER_ID = "floor", "gripper"
DEFAULT_DENSITY = 500.0  # kg/m^3 when an object gives no mass
CONTACT_SEPARATION = 0.002  # m: contact points closer than this count as touching
WORKSPACE_Z = (0.0, 2.5)  # m: heights the gripper can reach
# look_at: when the asked viewpoint is out of reach, closer ones (shares of the distance),
# then ones swung round by a little (degrees; not far: a hook's far side is inside the wall)
LOOK_SCALES = (1.0, 0.85, 0.7)
# A look that moves the head sees its target from at least this far above its level: the
# head does not crouch below what it looks at. (Coming from a mug on the table to a wall hook
# the head had kept the table's height and looked up at the hook: the base model, trained on
# views from 10-50 degrees above, took the wall for floor and a hook's plate for a mug.)
MIN_LOOK_ELEVATION_DEG = 10.0
LOOK_SWINGS_DEG = (0, 15, -15, 30, -30, 45, -45)
# ... and not from inside an object (the head is this far clear of its box), nor from where a
# large fixed object (a wall, a table top: a box this big in two of its sizes) stands between
# the head and the target. Demo looks had swung round a wall hook and taken the head into the
# wall: the renderer saw its mugs from 0.25 m, through the wall's back.
HEAD_CLEARANCE_M = 0.05
SCREEN_SIZE_M = 0.5


class BuildError(RuntimeError):
    """An object could not be turned into a working SAPIEN actor."""


class RenderUnavailable(RuntimeError):
    """SAPIEN found no Vulkan device (render=False still works)."""


def rendering_available() -> tuple[bool, str]:
    """Whether a SAPIEN RenderSystem can be created here, and why not."""
    try:
        sapien.render.RenderSystem()
    except Exception as exc:  # SAPIEN raises RuntimeError with the Vulkan reason
        return False, str(exc)
    return True, ""


_KEPT_RENDER_SYSTEM: list = []  # one idle RenderSystem for the process's lifetime (_render_system)


def _render_system():
    """A new RenderSystem, and SAPIEN's render engine kept alive between worlds.

    The engine lives while any RenderSystem does, and with it the BRDF lookup table it
    computes on a scene's first picture: 92 % of that picture's 4-6 s on software Vulkan
    (measured with py-spy). Without one kept, each new world of a process (dataset rendering,
    the benches, the tests) paid it again; with it a new world's first picture takes 0.03 s."""
    system = sapien.render.RenderSystem()
    if not _KEPT_RENDER_SYSTEM:
        _KEPT_RENDER_SYSTEM.append(sapien.render.RenderSystem())
    return system


def _sp(pose: Pose) -> sapien.Pose:
    return sapien.Pose(p=list(pose.position), q=list(pose.orientation))


def _pose(sp: sapien.Pose) -> Pose:
    return Pose(tuple(float(v) for v in sp.p), tuple(float(v) for v in sp.q))


def _flat_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, ...]:
    """Unshared vertices with face normals: flat shading for faceted convex pieces."""
    tri = vertices[faces].reshape(-1, 3).astype(np.float32)
    n = np.cross(
        vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]]
    )
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    normals = np.repeat(n, 3, axis=0).astype(np.float32)
    idx = np.arange(len(tri), dtype=np.uint32).reshape(-1, 3)
    return tri, idx, normals, np.zeros((len(tri), 2), np.float32)


@dataclass
class _Motion:
    """A gripper or camera motion advanced by step(): linear in position, slerp in rotation."""

    start: Pose
    target: Pose
    start_step: int
    n_steps: int
    _path: tuple[np.ndarray, np.ndarray] | None = None  # poses.interpolate_path, made once

    def pose_after(self, steps: int) -> tuple[Pose, bool]:
        """The pose ``steps`` physics steps after the start, and whether the motion is done."""
        k = min(max(steps, 1), self.n_steps)
        if self._path is None:
            self._path = poses.interpolate_path(self.start, self.target, self.n_steps)
        pos, quat = self._path
        pose = Pose(tuple(float(v) for v in pos[k - 1]), tuple(float(v) for v in quat[k - 1]))
        return pose, steps >= self.n_steps


@dataclass
class _Object:
    spec: ObjectSpec
    geometry: assets.Geometry | None
    entity: sapien.Entity
    body: sapien.physx.PhysxRigidBaseComponent | None
    handle_shape_ids: tuple[int, ...] = ()


# Angular damping of every dynamic body (1/s; PhysX's default is 0.05). A handle turning on
# a hook rod slides on almost nothing there, and PhysX has no rolling friction: with 0.05 the
# demo scene's hanging mugs swung for 25 s (over 0.05 rad/s), a real mug for a few. With 2.0,
# 7 s, all still hooked; in demo run full171 perception then ran its network on half as many
# frames (474 against 899-1065 in full169-170: still pictures are reused).
ANGULAR_DAMPING = 2.0


class SimWorld:
    """One simulated scene. ``render=False`` builds physics only and needs no Vulkan."""

    def __init__(
        self,
        scene: Scene,
        render: bool = True,
        timestep: float = 1 / 500,
        max_depenetration_velocity: float = 1.0,
        solver_position_iterations: int = 12,
        angular_damping: float = ANGULAR_DAMPING,
    ):
        if not 1e-5 <= timestep <= 0.05:
            raise ValueError(f"timestep {timestep} s is outside [1e-5, 0.05]")
        self.render_enabled = render
        self.timestep = timestep
        self.max_depenetration_velocity = max_depenetration_velocity
        self.solver_position_iterations = solver_position_iterations
        self.angular_damping = angular_damping
        self._file_scene = scene  # what a reset of a scene file starts from
        self._build(scene)

    # ------------------------------------------------------------------ building

    def _build(self, scene: Scene) -> None:
        self.scene = scene
        # deterministic PhysX: same inserts + same actions -> same states (lock-step replay)
        sapien.physx.set_scene_config(enable_enhanced_determinism=True, cpu_workers=0)
        systems = [sapien.physx.PhysxCpuSystem()]
        if self.render_enabled:
            try:
                systems.append(_render_system())
            except Exception as exc:
                raise RenderUnavailable(
                    f"SAPIEN rendering unavailable ({exc}); use render=False"
                ) from None
        self._sapien = sapien.Scene(systems)
        self._sapien.set_timestep(self.timestep)
        if self.render_enabled:
            self._sapien.set_ambient_light([0.35, 0.35, 0.35])
            self._sapien.add_directional_light([0.4, 0.3, -1.0], [0.75, 0.75, 0.72])
            self._sapien.add_directional_light([-0.5, -0.2, -0.4], [0.25, 0.25, 0.28])
        self._objects: dict[str, _Object] = {}
        self._local_boxes: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # id -> (lo, hi)
        self._add_floor(scene)
        for spec in scene.objects:
            self._objects[spec.id] = self._add_object(spec)
        self._gripper_pose = scene.robot.gripper_pose
        self._add_gripper(scene)
        self._cameras: dict[str, tuple[CameraSpec, Pose, object]] = {}
        for cam in scene.robot.cameras:
            self._add_camera(cam)
        self._steps = 0
        self._frame_id = 0
        self._hooked_cache: tuple[float, tuple[str, ...]] | None = None  # (sim time, mugs)
        self._fcl_shape_cache: dict[str, list] = {}  # object id -> fcl meshes (true_gap)
        self._motion: _Motion | None = None  # the gripper's
        self._camera_motions: dict[str, _Motion] = {}
        self._held: str | None = None
        self._grasp: Pose | None = None  # object pose in the gripper frame while held
        self._pick_pose: Pose | None = None  # the held object's pose when it was picked
        self._by_render_id = self._render_lookup()

    def _add_floor(self, scene: Scene) -> None:
        entity = sapien.Entity()
        entity.name = FLOOR_ID
        body = sapien.physx.PhysxRigidStaticComponent()
        mat = sapien.physx.PhysxMaterial(scene.floor.friction, scene.floor.friction, 0.0)
        body.attach(self._plane(mat))
        entity.add_component(body)
        if self.render_enabled:
            sx, sy = scene.floor.size
            rb = sapien.render.RenderBodyComponent()
            rb.attach(self._floor_visual(sx, sy, scene.floor.color))
            entity.add_component(rb)
        self._sapien.add_entity(entity)
        self._objects[FLOOR_ID] = _Object(ObjectSpec(FLOOR_ID, "Floor", None), None, entity, body)

    @staticmethod
    def _plane(mat) -> sapien.physx.PhysxCollisionShapePlane:
        # a PhysX plane's normal is its local +x: turn it to +z
        shape = sapien.physx.PhysxCollisionShapePlane(mat)
        shape.set_local_pose(sapien.Pose(q=[0.7071068, 0, -0.7071068, 0]))
        return shape

    @staticmethod
    def _floor_visual(sx, sy, color) -> sapien.render.RenderShapeBox:
        shape = sapien.render.RenderShapeBox(
            [sx / 2, sy / 2, 0.005], sapien.render.RenderMaterial(base_color=list(color))
        )
        shape.set_local_pose(sapien.Pose([0, 0, -0.005]))
        return shape

    def _add_object(self, spec: ObjectSpec) -> _Object:
        try:
            geom = spec.geometry.build()
        except assets.AssetError as exc:
            raise BuildError(f"{spec.id}: {exc}") from None
        mat = sapien.physx.PhysxMaterial(spec.friction, spec.friction, spec.restitution)
        entity = sapien.Entity()
        entity.name = spec.id
        if spec.body == "static":
            body = sapien.physx.PhysxRigidStaticComponent()
        else:
            body = sapien.physx.PhysxRigidDynamicComponent()
        volume = geom.volume
        density = DEFAULT_DENSITY if spec.mass is None else spec.mass / max(volume, 1e-9)
        expected = 0
        if geom.triangle_mesh is not None and spec.body != "dynamic":
            v, f = geom.triangle_mesh
            body.attach(
                sapien.physx.PhysxCollisionShapeTriangleMesh(
                    v.astype(np.float32), f.astype(np.uint32), np.ones(3, np.float32), mat
                )
            )
            expected = 1
        else:
            for piece in geom.pieces:
                shape = sapien.physx.PhysxCollisionShapeConvexMesh(
                    piece.astype(np.float32), np.ones(3, np.float32), mat
                )
                # PhysX then computes mass, centre of mass and inertia from the pieces
                shape.set_density(density)
                body.attach(shape)
            expected = len(geom.pieces)
        n_shapes = len(body.collision_shapes)
        if n_shapes == 0 or n_shapes != expected:
            raise BuildError(
                f"{spec.id}: {n_shapes} collision shapes from {expected} pieces (cooking failed)"
            )
        if isinstance(body, sapien.physx.PhysxRigidDynamicComponent):
            if not body.mass > 0:
                raise BuildError(f"{spec.id}: computed mass {body.mass} is not positive")
            if spec.mass is not None:  # PhysX's cooked hulls differ a little from ours: rescale
                scale = spec.mass / body.mass
                body.set_mass(spec.mass)
                body.set_inertia(np.asarray(body.inertia) * scale)
            body.set_max_depenetration_velocity(self.max_depenetration_velocity)
            body.set_solver_position_iterations(self.solver_position_iterations)
            body.set_solver_velocity_iterations(2)
            body.set_angular_damping(self.angular_damping)
            if spec.body == "kinematic":
                body.set_kinematic(True)
        entity.add_component(body)
        handle_shapes = []
        if self.render_enabled:
            rb = sapien.render.RenderBodyComponent()
            material = sapien.render.RenderMaterial(base_color=list(spec.color), roughness=0.6)
            for part in (0, 1):
                faces = geom.visual_faces[geom.visual_part == part]
                if len(faces):
                    shape = sapien.render.RenderShapeTriangleMesh(
                        *_flat_mesh(geom.visual_vertices, faces), material
                    )
                    rb.attach(shape)
                    if part == 1:
                        handle_shapes.append(shape)
            entity.add_component(rb)
        entity.set_pose(_sp(spec.pose))
        self._sapien.add_entity(entity)
        # render shape ids exist once the entity is in the scene; segmentation channel 0 uses them
        handle_ids = tuple(int(s.per_scene_id) for s in handle_shapes)
        return _Object(spec, geom, entity, body, handle_ids)

    def _add_gripper(self, scene: Scene) -> None:
        """The robot's gripper: visible, moved kinematically, with no collision of its own
        (a held object is kinematic and does the pushing)."""
        entity = sapien.Entity()
        entity.name = GRIPPER_ID
        if self.render_enabled:
            rb = sapien.render.RenderBodyComponent()
            hx, hy, hz = (s / 2 for s in scene.robot.gripper_size)
            rb.attach(
                sapien.render.RenderShapeBox(
                    [hx, hy, hz], sapien.render.RenderMaterial(base_color=[0.15, 0.15, 0.2, 1.0])
                )
            )
            entity.add_component(rb)
        entity.set_pose(_sp(self._gripper_pose))
        self._sapien.add_entity(entity)
        self._objects[GRIPPER_ID] = _Object(
            ObjectSpec(GRIPPER_ID, "Gripper", None), None, entity, None
        )

    def _add_camera(self, cam: CameraSpec) -> None:
        component = None
        if self.render_enabled:
            entity = sapien.Entity()
            entity.name = f"camera_{cam.name}"
            component = sapien.render.RenderCameraComponent(cam.width, cam.height)
            fx, fy, cx, cy = cam.focal()
            component.set_focal_lengths(fx, fy)
            component.set_principal_point(cx, cy)
            component.near, component.far = cam.near, cam.far
            entity.add_component(component)
            self._sapien.add_entity(entity)
        self._cameras[cam.name] = (cam, cam.pose, component)
        self._set_camera_pose(cam.name, cam.pose)

    def _set_camera_pose(self, name: str, pose_cv: Pose) -> None:
        cam, _, component = self._cameras[name]
        self._cameras[name] = (cam, pose_cv, component)
        if component is not None:
            m = poses.to_matrix(pose_cv)
            m[:3, :3] = m[:3, :3] @ poses.CV_TO_SAPIEN_CAMERA.T
            component.entity.set_pose(_sp(poses.from_matrix(m)))

    def _render_lookup(self) -> np.ndarray:
        """Entity per_scene_id -> 1-based index into object_ids (0 = background)."""
        size = max(int(e.per_scene_id) for e in self._sapien.entities) + 1
        lut = np.zeros(size, dtype=np.int32)
        for i, obj_id in enumerate(self.object_ids, start=1):
            lut[int(self._objects[obj_id].entity.per_scene_id)] = i
        return lut

    # ------------------------------------------------------------------ state

    @property
    def object_ids(self) -> tuple[str, ...]:
        """Every object: the floor, the scene's objects in file order, the gripper."""
        return tuple(self._objects)

    def object_class(self, obj_id: str) -> str:
        return self._objects[obj_id].spec.cls

    @property
    def time(self) -> float:
        """Simulation time in seconds."""
        return self._steps * self.timestep

    @property
    def busy(self) -> bool:
        """True while a carry or timed camera motion is under way; step() until it is False."""
        return self._motion is not None or bool(self._camera_motions)

    @property
    def held_object(self) -> str | None:
        return self._held

    @property
    def gripper_pose(self) -> Pose:
        return self._gripper_pose

    def camera_pose(self, camera: str = "head_cam") -> Pose:
        return self._cameras[camera][1]

    def step(self, n: int = 1) -> None:
        for _ in range(int(n)):
            self._advance_gripper()
            self._sapien.step()
            self._steps += 1
        # cameras move nothing physical: their pose matters at the next picture only
        self._advance_cameras()

    def settle(self, seconds: float) -> None:
        self.step(max(0, round(seconds / self.timestep)))

    def _advance_cameras(self) -> None:
        for name, cm in list(self._camera_motions.items()):
            pose, done = cm.pose_after(self._steps - cm.start_step)
            self._set_camera_pose(name, pose)
            if done:
                del self._camera_motions[name]

    def _advance_gripper(self) -> None:
        m = self._motion
        if m is None:
            return
        self._gripper_pose, done = m.pose_after(self._steps + 1 - m.start_step)
        if self._held is not None:
            body = self._objects[self._held].body
            # sapien's own pose product: poses.compose's scipy round trip cost 0.2 ms a step
            body.set_kinematic_target(_sp(self._gripper_pose) * _sp(self._grasp))
        if done:
            self._motion = None

    # ------------------------------------------------------------------ rendering

    def render(self, camera: str = "head_cam") -> tuple[Frame, GroundTruthFrame]:
        if not self.render_enabled:
            raise RenderUnavailable("this SimWorld was built with render=False")
        if camera not in self._cameras:
            raise KeyError(f"unknown camera {camera!r}; cameras: {sorted(self._cameras)}")
        spec, pose_cv, component = self._cameras[camera]
        self._objects[GRIPPER_ID].entity.set_pose(_sp(self._gripper_pose))
        self._sapien.update_render()
        component.take_picture()
        rgba = component.get_picture("Color")
        position = component.get_picture("Position")
        seg = component.get_picture("Segmentation")
        # colours in [0, 1] to bytes, rounded and saturated in one pass (the renderer gives no
        # negative colour; numpy's clip-scale-round took six times as long, the same bytes)
        rgb = cv2.cvtColor(cv2.convertScaleAbs(rgba, alpha=255.0), cv2.COLOR_RGBA2RGB)
        depth = (-position[..., 2]).astype(np.float32)
        depth[position[..., 3] >= 1.0] = 0.0  # nothing hit: the far plane
        entity_ids = seg[..., 1].astype(np.int64)
        lut = self._by_render_id
        instance = np.where(
            entity_ids < len(lut), lut[np.minimum(entity_ids, len(lut) - 1)], 0
        ).astype(np.int32)
        handle_ids = [i for o in self._objects.values() for i in o.handle_shape_ids]
        part = np.isin(seg[..., 0], handle_ids).astype(np.uint8)
        k = component.get_intrinsic_matrix()
        intr = CameraIntrinsics(
            spec.width, spec.height, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])
        )
        self._frame_id += 1
        ids = self.object_ids
        frame = Frame(self._frame_id, self.time, camera, rgb, depth, intr, pose_cv, self._gripper_pose)
        gt = GroundTruthFrame(
            self._frame_id,
            self.time,
            camera,
            instance,
            ids,
            tuple(self.object_class(i) for i in ids),
            part,
            tuple(self.object_pose(i) for i in ids),
            self._hooked_for_frame(),
        )
        return frame, gt

    # ------------------------------------------------------ ground truth (evaluation only)

    def object_pose(self, obj_id: str) -> Pose:
        if obj_id == GRIPPER_ID:
            return self._gripper_pose
        return _pose(self._objects[obj_id].entity.get_pose())

    def _world_points(self, obj_id: str) -> np.ndarray:
        geom = self._objects[obj_id].geometry
        if obj_id == GRIPPER_ID:
            local = assets.box_points(tuple(s / 2 for s in self.scene.robot.gripper_size))
        elif geom is None:
            raise ValueError(f"{obj_id} has no geometry of its own")
        else:
            local = _local_points(geom)
        return poses.transform_points(self.object_pose(obj_id), local)

    def true_contacts(self) -> set[frozenset[str]]:
        """Pairs of object ids whose collision shapes touch (from the last physics step)."""
        pairs = set()
        for contact in self._sapien.get_contacts():
            a, b = (body.entity.name for body in contact.bodies)
            if a != b and any(p.separation < CONTACT_SEPARATION for p in contact.points):
                pairs.add(frozenset((a, b)))
        return pairs

    def truly_touching(self, a: str, b: str, contacts: set[frozenset[str]] | None = None) -> bool:
        """Whether ``a`` and ``b`` touch (evaluation): in the physics contact set
        (``contacts``: ``true_contacts()``, passed in to share one per step), or, for two
        bodies physics never moves (static ones, the floor, the kinematic gripper), with their
        shapes within ``CONTACT_SEPARATION``: the engine computes no contact between such, so
        a wall standing on the floor never "touched" it (perception bench: a false contact
        at a true gap of 0.0 mm)."""
        if frozenset((a, b)) in (self.true_contacts() if contacts is None else contacts):
            return True
        if any(self._objects[i].spec.body == "dynamic" for i in (a, b)):
            return False
        return self.true_gap(a, b) < CONTACT_SEPARATION

    def true_gap(self, a: str, b: str) -> float:
        """Distance in metres between two objects' collision shapes, 0 where they touch or
        overlap (evaluation: how near a miss a contact answer was). A mug and a wall: 1 ms, a
        mug and a hook: 4 ms (after the first call, which builds the hulls)."""
        if FLOOR_ID in (a, b):
            other = b if a == FLOOR_ID else a
            return max(0.0, float(self._world_points(other)[:, 2].min()))
        import fcl

        placed = []
        for obj_id in (a, b):
            m = poses.to_matrix(self.object_pose(obj_id))
            tf = fcl.Transform(m[:3, :3], m[:3, 3])
            placed.append([fcl.CollisionObject(piece, tf) for piece in self._fcl_shapes(obj_id)])
        gap = min(fcl.distance(pa, pb, fcl.DistanceRequest(), fcl.DistanceResult())
                  for pa in placed[0] for pb in placed[1])
        return max(0.0, float(gap))

    def _fcl_shapes(self, obj_id: str) -> list:
        """fcl meshes of an object's collision shapes in its own frame: the hulls of its convex
        pieces, or its triangle mesh (static non-convex bodies); built once per object."""
        cached = self._fcl_shape_cache.get(obj_id)
        if cached is None:
            import fcl
            import trimesh

            geom = self._objects[obj_id].geometry
            if obj_id == GRIPPER_ID:
                clouds = [assets.box_points(tuple(s / 2 for s in self.scene.robot.gripper_size))]
            elif geom is None:
                raise ValueError(f"{obj_id} has no geometry of its own")
            else:
                clouds = list(geom.pieces)
            hulls = (trimesh.convex.convex_hull(np.asarray(c, dtype=np.float64)) for c in clouds)
            meshes = [(h.vertices, h.faces) for h in hulls] if clouds else [geom.triangle_mesh]
            cached = []
            for verts, faces in meshes:
                model = fcl.BVHModel()
                model.beginModel(len(verts), len(faces))
                model.addSubModel(np.asarray(verts, np.float64), np.asarray(faces, np.int64))
                model.endModel()
                cached.append(model)
            self._fcl_shape_cache[obj_id] = cached
        return cached

    def is_on_floor(self, obj_id: str) -> bool:
        """Touching the floor, or with its lowest point within 5 mm of it."""
        if obj_id == FLOOR_ID:
            return False
        if frozenset((obj_id, FLOOR_ID)) in self.true_contacts():
            return True
        return bool(self._world_points(obj_id)[:, 2].min() < 0.005)

    def is_hooked(self, mug_id: str, hook_id: str) -> bool:
        """Whether a hook segment passes through the mug's handle opening (not merely touches)."""
        mug, hook = self._objects[mug_id], self._objects[hook_id]
        if mug.geometry is None or mug.geometry.handle_opening is None:
            raise ValueError(f"{mug_id} has no handle opening")
        if hook.geometry is None or hook.geometry.hook_segments is None:
            raise ValueError(f"{hook_id} has no hook segments")
        return self._handle_opening(mug_id).crossed_by(self._hook_segments(hook_id))

    def _handle_opening(self, mug_id: str) -> Opening:
        """The mug's handle opening in the world frame."""
        opening = self._objects[mug_id].geometry.handle_opening
        return Opening(poses.transform_points(self.object_pose(mug_id), opening))

    def _hook_segments(self, hook_id: str) -> np.ndarray:
        """The hook's segments (k, 2, 3) in the world frame."""
        segments = self._objects[hook_id].geometry.hook_segments
        return poses.transform_points(self.object_pose(hook_id), segments.reshape(-1, 3)).reshape(-1, 2, 3)

    def _hooked_for_frame(self) -> tuple[str, ...]:
        """``hooked_mugs`` for the ground-truth frames, recomputed every 0.2 s of simulated
        time (3 ms for 5 mugs and 4 hooks: at 15 Hz, 4 % of a core for evaluation alone)."""
        cached = self._hooked_cache
        if cached is None or abs(self.time - cached[0]) >= 0.2:
            cached = self._hooked_cache = (self.time, self.hooked_mugs())
        return cached[1]

    def hooked_mugs(self) -> tuple[str, ...]:
        """The mugs some hook passes through the handle opening of (``is_hooked``)."""
        def has(o, attr):
            return o.geometry is not None and getattr(o.geometry, attr) is not None
        mugs = [i for i, o in self._objects.items() if has(o, "handle_opening")]
        # each object's geometry moved to the world once (is_hooked per pair: 3 ms a call)
        hooks = [self._hook_segments(i) for i, o in self._objects.items() if has(o, "hook_segments")]
        hooked = []
        for m in mugs:
            opening = self._handle_opening(m)
            if any(opening.crossed_by(h) for h in hooks):
                hooked.append(m)
        return tuple(hooked)

    # ------------------------------------------------------------------ actions

    def apply(self, action: Action) -> ActionResult:
        """Carry out an action; bad actions give ok=False with a reason and change nothing."""
        handler = getattr(self, f"_act_{action.kind}", None)
        if handler is None:
            return self._result(action, False, f"unknown action kind {action.kind!r}")
        try:
            handler(action, dict(action.params))
        except _Refused as exc:
            return self._result(action, False, str(exc))
        except Exception as exc:  # never let a bad action take the simulation down
            return self._result(action, False, f"{type(exc).__name__}: {exc}")
        return self._result(action, True, "")

    def _result(self, action: Action, ok: bool, reason: str) -> ActionResult:
        return ActionResult(action.action_id, ok, reason, self.time)

    def _object(self, obj_id: str, movable: bool = False) -> _Object:
        if not obj_id:
            raise _Refused("this action needs an object_id")
        if obj_id not in self._objects or obj_id == GRIPPER_ID:
            raise _Refused(f"unknown object id {obj_id!r}")
        obj = self._objects[obj_id]
        if movable and obj.spec.body != "dynamic":
            raise _Refused(
                f"{obj_id} is a {obj.spec.body if obj.geometry else 'static'} body: it cannot move"
            )
        return obj

    def _check_params(self, params: dict, allowed: set[str]) -> None:
        extra = sorted(set(params) - allowed)
        if extra:
            raise _Refused(
                f"unknown parameter {extra[0]!r} (allowed: {', '.join(sorted(allowed)) or 'none'})"
            )

    def robot_description(self) -> RobotDescription:
        """What the robot can reach (the same limits ``_check_reachable`` enforces) and
        whether its gripper is closed (it is while it holds something)."""
        r = self.scene.robot
        return RobotDescription(tuple(float(v) for v in r.base), float(r.reach), *WORKSPACE_Z,
                                gripper_closed=self._held is not None,
                                grasp_above_m=float(r.gripper_size[2]) / 2,  # as pick does
                                home=r.gripper_pose,
                                gripper_size=tuple(float(v) for v in r.gripper_size))

    def _check_reachable(self, pose: Pose | None, what: str) -> Pose:
        if pose is None:
            raise _Refused(f"{what} needs a pose")
        if not poses.is_finite(pose):
            raise _Refused(f"{what}: pose has non-finite values or a zero quaternion")
        p = np.asarray(pose.position)
        base = np.asarray(self.scene.robot.base)
        dist = float(np.linalg.norm(p - base))
        if dist > self.scene.robot.reach:
            raise _Refused(
                f"{what}: position {tuple(round(float(v), 3) for v in p)} is {dist:.2f} m from the base, "
                f"beyond its reach of {self.scene.robot.reach:.2f} m"
            )
        if not WORKSPACE_Z[0] <= p[2] <= WORKSPACE_Z[1]:
            raise _Refused(f"{what}: height {p[2]:.3f} m is outside the workspace {WORKSPACE_Z}")
        w, x, y, z = pose.orientation
        n = math.sqrt(w * w + x * x + y * y + z * z)
        return Pose(pose.position, (w / n, x / n, y / n, z / n))

    def _act_step(self, action: Action, params: dict) -> None:
        self._check_params(params, {"n"})
        n = params.get("n", 1)
        if n != int(n) or not 1 <= n <= 1_000_000:
            raise _Refused(f"step: n must be a whole number in [1, 1000000], got {n}")
        self.step(int(n))

    def _act_reset(self, action: Action, params: dict) -> None:
        self._check_params(params, {"seed"})
        seed = params.get("seed", self.scene.seed if self.scene.seed is not None else 0)
        if seed != int(seed) or seed < 0:
            raise _Refused(f"reset: seed must be a non-negative whole number, got {seed}")
        if self.scene.seed is not None:  # a generated scene: the seed picks a new one
            self._build(random_scene(int(seed), **self.scene.options))
        elif "seed" in params:  # a scene file, its loose objects put down anew (placements.py)
            self._build(rearranged(self._file_scene, int(seed), self._local_points))
        else:  # a scene file: start it again
            self._build(self._file_scene)

    def _local_points(self, spec: ObjectSpec) -> np.ndarray:
        """An object's points in its own frame (its collision pieces, else its mesh)."""
        geom = self._objects[spec.id].geometry
        if geom is None:
            return np.zeros((1, 3))
        return np.concatenate(geom.pieces) if geom.pieces else geom.triangle_mesh[0]

    def _act_move_camera(self, action: Action, params: dict) -> None:
        """Camera ``object_id`` (default head_cam) to ``pose`` (OpenCV camera-to-world) at once,
        or over ``duration`` s; without a pose, at velocity ``vx``, ``vy``, ``vz`` m/s for
        ``duration`` s (default 1). Timed moves advance with step(); busy is True meanwhile."""
        self._check_params(params, {"duration", "vx", "vy", "vz"})
        name = action.object_id or "head_cam"
        if name not in self._cameras:
            raise _Refused(f"unknown camera {name!r}")
        start = self.camera_pose(name)
        duration = float(params.get("duration", 0.0 if action.pose is not None else 1.0))
        if not 0 <= duration <= 60:
            raise _Refused(f"move_camera: duration must be in [0, 60] s, got {duration}")
        if action.pose is not None:
            if {"vx", "vy", "vz"} & set(params):
                raise _Refused("move_camera: give a pose or a velocity, not both")
            if not poses.is_finite(action.pose):
                raise _Refused("move_camera: pose has non-finite values or a zero quaternion")
            target = poses.make_pose(action.pose.position, poses.rotation(action.pose))
        else:
            v = np.array([params.get(k, 0.0) for k in ("vx", "vy", "vz")], dtype=float)
            if not np.all(np.isfinite(v)) or not 0 < np.linalg.norm(v) <= 2.0 or duration == 0:
                raise _Refused(
                    "move_camera needs a pose, or a velocity of at most 2 m/s and a duration"
                )
            target = Pose(
                tuple(float(x) for x in np.add(start.position, v * duration)), start.orientation
            )
        if np.abs(target.position).max() > 20:
            raise _Refused(f"move_camera: position {target.position} is outside the scene")
        if duration == 0:
            self._camera_motions.pop(name, None)
            self._set_camera_pose(name, target)
        else:
            n_steps = max(1, round(duration / self.timestep))
            self._camera_motions[name] = _Motion(start, target, self._steps, n_steps)

    def _act_look_at(self, action: Action, params: dict) -> None:
        """Turn the head camera to a target; with ``distance`` (m) the robot also moves its
        head to that distance from the target, and ``azimuth`` (degrees) swings the viewpoint
        around the vertical through the target (new views of the same thing). ``bearing``
        (degrees) picks the side absolutely instead: 0 is the side of the target that faces
        the robot's base, 90 a quarter turn counter-clockwise seen from above (a body-centred
        direction the robot knows without seeing anything). ``elevation`` (degrees above the
        target's horizontal) sets the height of the viewpoint (from above, the top of a hook
        that slopes up towards the robot shows)."""
        self._check_params(params, {"x", "y", "z", "distance", "azimuth", "bearing", "elevation"})
        if action.object_id:
            obj = self._object(action.object_id)
            target = (
                self._world_points(action.object_id).mean(axis=0)
                if obj.geometry
                else np.array(self.object_pose(action.object_id).position)
            )
        elif {"x", "y", "z"} <= set(params):
            target = np.array([params["x"], params["y"], params["z"]], dtype=float)
        else:
            raise _Refused("look_at needs an object_id or params x, y, z")
        eye = np.asarray(self.camera_pose("head_cam").position, dtype=float)
        if np.linalg.norm(target - eye) < 1e-3:
            raise _Refused("look_at: target is at the camera position")
        if {"distance", "azimuth", "bearing", "elevation"} & set(params):
            dist = float(params.get("distance", np.linalg.norm(eye - target)))
            if not 0.15 <= dist <= 5.0:
                raise _Refused(f"look_at: distance must be in [0.15, 5] m, got {dist}")
            offset = eye - target
            if "bearing" in params:
                offset = self._bearing_offset(target, offset, float(params["bearing"]))
            if "elevation" in params:
                elevation = float(params["elevation"])
                if not MIN_LOOK_ELEVATION_DEG <= elevation <= 85.0:
                    raise _Refused(f"look_at: elevation must be in [{MIN_LOOK_ELEVATION_DEG:g}, 85] "
                                   f"degrees, got {elevation}")
                offset = _at_elevation(offset, elevation)
            else:
                offset = _at_least_elevation(offset, MIN_LOOK_ELEVATION_DEG)
            eye = self._reachable_eye(target, offset, float(params.get("azimuth", 0.0)), dist)
        self._camera_motions.pop("head_cam", None)
        self._set_camera_pose("head_cam", poses.look_at(eye, target))

    def _bearing_offset(self, target: np.ndarray, offset: np.ndarray, bearing_deg: float) -> np.ndarray:
        """A viewing direction from ``target`` on the side ``bearing_deg`` from the one that
        faces the base, at the elevation of the current ``offset``."""
        to_base = np.asarray(self.scene.robot.base, dtype=float)[:2] - target[:2]
        if np.linalg.norm(to_base) < 1e-6:
            to_base = offset[:2] if np.linalg.norm(offset[:2]) > 1e-6 else np.array([1.0, 0.0])
        a = np.arctan2(to_base[1], to_base[0]) + np.radians(bearing_deg)
        horizontal = max(float(np.linalg.norm(offset[:2])), 1e-3)
        return np.array([np.cos(a) * horizontal, np.sin(a) * horizontal, offset[2]])

    def _reachable_eye(self, target: np.ndarray, offset: np.ndarray, azimuth_deg: float,
                       dist: float) -> np.ndarray:
        """The head position ``dist`` from ``target``, swung by ``azimuth_deg`` about the
        vertical. Where that is out of reach, the nearest reachable viewpoint: a little
        closer, then swung a little round (a robot steps aside rather than refusing to
        look); refused only when none of those is reachable."""
        why = ""
        for extra in LOOK_SWINGS_DEG:
            a = np.radians(azimuth_deg + extra)
            c, s_ = np.cos(a), np.sin(a)
            o = np.array([c * offset[0] - s_ * offset[1], s_ * offset[0] + c * offset[1], offset[2]])
            for scale in LOOK_SCALES:
                eye = target + o / np.linalg.norm(o) * max(0.15, dist * scale)
                try:
                    self._check_reachable(Pose(tuple(eye)), "look_at (head)")
                    blocked = self._sight_blocked(eye, target)
                    if blocked:
                        raise _Refused(f"look_at (head): {blocked}")
                    return eye
                except _Refused as exc:
                    why = why or str(exc)
        raise _Refused(f"{why}; no viewpoint closer or swung up to "
                       f"{max(LOOK_SWINGS_DEG)} degrees is reachable either")

    def _sight_blocked(self, eye: np.ndarray, target: np.ndarray) -> str:
        """Why the head at ``eye`` cannot see ``target``: it would be inside an object, or a
        wall or table top would stand between them ('' when it can). Boxes are each object's
        own bounds, in its frame (a turned wall stays thin)."""
        for oid, obj in self._objects.items():
            if obj.geometry is None:
                continue
            lo, hi = self._local_box(oid)
            e, t = poses.transform_points(poses.inverse(self.object_pose(oid)), np.stack([eye, target]))
            if poses.inside_box(e, lo - HEAD_CLEARANCE_M, hi + HEAD_CLEARANCE_M):
                return f"the viewpoint {tuple(np.round(eye, 3))} is inside {oid}"
            screen = np.sort(hi - lo)[1] >= SCREEN_SIZE_M
            if (screen and obj.spec.body == "static" and not poses.inside_box(t, lo, hi)
                    and poses.segment_crosses_box(e, t, lo, hi)):
                return f"{oid} stands between the viewpoint {tuple(np.round(eye, 3))} and the target"
        return ""

    def _local_box(self, obj_id: str) -> tuple[np.ndarray, np.ndarray]:
        if obj_id not in self._local_boxes:
            local = _local_points(self._objects[obj_id].geometry)
            self._local_boxes[obj_id] = (local.min(axis=0), local.max(axis=0))
        return self._local_boxes[obj_id]

    def _act_pick(self, action: Action, params: dict) -> None:
        """Grasp an object: by id, or (as an agent that only sees does) the movable object
        nearest to the point ``x, y, z`` (within 8 cm)."""
        self._check_params(params, {"x", "y", "z"})
        if not action.object_id and {"x", "y", "z"} <= set(params):
            action = replace(action, object_id=self._nearest_movable(
                np.array([params["x"], params["y"], params["z"]], dtype=float)))
        obj = self._object(action.object_id, movable=True)
        if self._held is not None:
            raise _Refused(f"the gripper already holds {self._held}")
        # the gripper holds the object from above its centre of mass (so it hangs level);
        # the mean of its hull vertices was pulled towards the finely tessellated handle
        com = (obj.entity.get_pose() * obj.body.cmass_local_pose).p
        top = np.array([com[0], com[1],
                        self._world_points(action.object_id)[:, 2].max()
                        + self.scene.robot.gripper_size[2] / 2])
        grip = self._check_reachable(
            Pose(tuple(top), (1.0, 0.0, 0.0, 0.0)), f"pick {action.object_id}"
        )
        self._motion = None
        self._gripper_pose = grip
        self._held = action.object_id
        self._pick_pose = self.object_pose(action.object_id)
        self._grasp = poses.compose(poses.inverse(grip), self._pick_pose)
        obj.body.set_linear_velocity([0, 0, 0])
        obj.body.set_angular_velocity([0, 0, 0])
        obj.body.set_kinematic(True)
        obj.body.set_kinematic_target(obj.entity.get_pose())

    def _nearest_movable(self, point: np.ndarray, reach_m: float = 0.08) -> str:
        best, best_d = "", reach_m
        for oid, o in self._objects.items():
            if o.body is None or o.geometry is None or o.spec.body != "dynamic":
                continue
            d = float(np.min(np.linalg.norm(self._world_points(oid) - point, axis=1)))
            if d < best_d:
                best, best_d = oid, d
        if not best:
            raise _Refused(f"pick: nothing movable within {reach_m} m of {point.round(3).tolist()}")
        return best

    def _act_carry(self, action: Action, params: dict) -> None:
        """Move the gripper (and what it holds) so that the held object - or, holding nothing,
        the gripper - reaches ``pose``, over several steps at ``speed`` m/s (default 0.3) or in
        ``duration`` s. Returns at once; the motion advances with step() until busy is False."""
        self._check_params(params, {"speed", "duration", "relative"})
        target = self._check_reachable(self._target(action, params), "carry")
        if self._held is not None:
            grip_target = poses.compose(target, poses.inverse(self._grasp))
            self._check_reachable(grip_target, "carry (gripper)")
        else:
            grip_target = target
        start = self._gripper_pose
        dist = float(np.linalg.norm(np.subtract(grip_target.position, start.position)))
        angle = (poses.rotation(start).inv() * poses.rotation(grip_target)).magnitude()
        if "duration" in params:
            duration = float(params["duration"])
            if not 0 < duration <= 60:
                raise _Refused(f"carry: duration must be in (0, 60] s, got {duration}")
        else:
            speed = float(params.get("speed", 0.3))
            if not 0 < speed <= 2.0:
                raise _Refused(f"carry: speed must be in (0, 2] m/s, got {speed}")
            duration = max(dist / speed, angle / 1.5)
        n_steps = max(1, round(duration / self.timestep))
        self._motion = _Motion(start, grip_target, self._steps, n_steps)

    def _act_place(self, action: Action, params: dict) -> None:
        """Put the object at ``pose`` (teleport), release it, and let physics act from the
        next step on; ``settle`` s (default 0) of physics run before the reply."""
        self._check_params(params, {"settle", "relative"})
        obj = self._object(action.object_id, movable=True)
        pose = self._check_reachable(self._target(action, params), f"place {action.object_id}")
        settle = float(params.get("settle", 0.0))
        if not 0 <= settle <= 30:
            raise _Refused(f"place: settle must be in [0, 30] s, got {settle}")
        if self._held == action.object_id:
            self._release()
        obj.body.set_kinematic(False)
        obj.entity.set_pose(_sp(pose))
        obj.body.set_linear_velocity([0, 0, 0])
        obj.body.set_angular_velocity([0, 0, 0])
        obj.body.wake_up()
        if settle:
            self.settle(settle)

    def _target(self, action: Action, params: dict) -> Pose | None:
        """The action's target pose. With ``relative=1`` the pose is a rigid transform, in the
        world frame, of the object as it was when picked (or as it is, if not held): what an
        agent that only sees points can ask for, without knowing the object's own frame."""
        if not params.get("relative") or action.pose is None:
            return action.pose
        obj_id = action.object_id or self._held
        if obj_id is None:
            raise _Refused("a relative pose needs an object (or something held)")
        base = self._pick_pose if (obj_id == self._held and self._pick_pose) else self.object_pose(obj_id)
        return poses.compose(action.pose, base)

    def _act_release(self, action: Action, params: dict) -> None:
        self._check_params(params, set())
        if self._held is None:
            raise _Refused("release: the gripper holds nothing")
        if action.object_id and action.object_id != self._held:
            raise _Refused(f"release: the gripper holds {self._held}, not {action.object_id}")
        self._release()

    def _release(self) -> None:
        body = self._objects[self._held].body
        body.set_kinematic(False)
        body.set_linear_velocity([0, 0, 0])
        body.set_angular_velocity([0, 0, 0])
        body.wake_up()
        self._held, self._grasp, self._motion = None, None, None

    def _act_push(self, action: Action, params: dict) -> None:
        """Add a velocity (params vx, vy, vz in m/s, at most 3 m/s) to an object."""
        self._check_params(params, {"vx", "vy", "vz"})
        obj = self._object(action.object_id, movable=True)
        if self._held == action.object_id:
            raise _Refused(f"push: {action.object_id} is held by the gripper")
        v = np.array(
            [params.get("vx", 0.0), params.get("vy", 0.0), params.get("vz", 0.0)], dtype=float
        )
        if not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0 or np.linalg.norm(v) > 3.0:
            raise _Refused(f"push: velocity {v.tolist()} must be non-zero and at most 3 m/s")
        obj.body.set_linear_velocity((np.asarray(obj.body.linear_velocity) + v).tolist())
        obj.body.wake_up()


def _local_points(geom: assets.Geometry) -> np.ndarray:
    """An object's points in its own frame: its convex pieces' vertices, or its mesh's."""
    return np.concatenate(geom.pieces) if geom.pieces else geom.triangle_mesh[0]


class _Refused(Exception):
    """An action that cannot be carried out; becomes ActionResult(ok=False, reason)."""


class Opening:
    """A planar polygon (n, 3; implicitly closed), its plane fitted once, that segments may
    pass through (one plane fit per mug-hook pair took 8 % of the simulation's time)."""

    def __init__(self, polygon: np.ndarray):
        self.centre = polygon.mean(axis=0)
        _, _, vt = np.linalg.svd(polygon - self.centre)
        self.normal, self.u, self.v = vt[2], vt[0], vt[1]
        rel = polygon - self.centre
        self.corners = np.stack([rel @ self.u, rel @ self.v], axis=1)

    def crossed_by(self, segments: np.ndarray) -> bool:
        """Whether one of the segments (k, 2, 3) crosses the inside of the polygon."""
        p0, p1 = segments[:, 0], segments[:, 1]
        s0, s1 = (p0 - self.centre) @ self.normal, (p1 - self.centre) @ self.normal
        crossing = (s0 * s1 <= 0) & (s0 != s1)
        if not crossing.any():
            return False
        p0, p1, s0, s1 = p0[crossing], p1[crossing], s0[crossing], s1[crossing]
        hits = p0 + (s0 / (s0 - s1))[:, None] * (p1 - p0) - self.centre
        a, b = self.corners, np.roll(self.corners, -1, axis=0)
        for x, y in zip(hits @ self.u, hits @ self.v):
            # crossing number: the edges a ray from the hit towards +x crosses
            straddles = (a[:, 1] > y) != (b[:, 1] > y)
            with np.errstate(divide="ignore", invalid="ignore"):
                at = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
            if np.count_nonzero(straddles & (x < at)) % 2:
                return True
        return False


def _at_least_elevation(offset: np.ndarray, min_deg: float) -> np.ndarray:
    """``offset`` (target to eye) raised, keeping its length and compass direction, so that the
    eye is at least ``min_deg`` above the target's horizontal."""
    if np.degrees(np.arctan2(offset[2], float(np.linalg.norm(offset[:2])))) >= min_deg:
        return offset
    return _at_elevation(offset, min_deg)


def _at_elevation(offset: np.ndarray, deg: float) -> np.ndarray:
    """``offset`` (target to eye) turned up or down, keeping its length and compass direction,
    so that the eye is ``deg`` above the target's horizontal."""
    horizontal = float(np.linalg.norm(offset[:2]))
    length = float(np.linalg.norm(offset))
    if length < 1e-9:
        return offset
    direction = offset[:2] / horizontal if horizontal > 1e-9 else np.array([1.0, 0.0])
    el = np.radians(deg)
    return np.array([*(direction * np.cos(el) * length), np.sin(el) * length])

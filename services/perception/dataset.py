"""Training and evaluation frames rendered by the simulation, with ground-truth class labels.

Ground truth is used here for training labels and for evaluation only; the running agent never
sees it. Each randomised scene (``services.sim.scene.random_scene``) is settled for a moment and
photographed from random camera poses: most look at a random object (mugs and hooks are
preferred, so the small classes are well represented), some at the scene's default target, and
(``agent_look_p``, off by default) some are the agent's own looks: the sim's ``look_at`` action
at a mug, hook or table from 0.4-0.9 m on one of the sides the reasoner's goals ask for (nearer
and more from the side than the random views; the perception bench's goal looks are such views).
"Lift" scenes (``lift=True``) show what the agent's own manipulation makes: halfway through the
views the gripper picks a mug and lifts it into the air, and later views show it held.
"""


from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from hanging.schema import Action, Frame, GroundTruthFrame

# Whole-object classes, index = network output channel. The sim's ontology class labels.
CLASSES: tuple[str, ...] = (
    "background", "Floor", "Wall", "Table", "Mug", "Hook", "Rack", "Gripper",
)
FOCUS_CLASSES = ("Mug", "Hook", "Rack")
# Share of the views after the first that are the agent's own looks (agent_look). Off by
# default: two base models trained with them (0.3 of 8 views; 0.3 of 11) read the floor under
# a close look better (perception bench goal looks, Floor IoU 0.43 -> 0.88 / 0.67) but mugs
# worse (Mug IoU 0.88 -> 0.84 / 0.82; Hook 0.77 -> 0.79 / 0.74): perception README, session 24.
AGENT_LOOK_P = 0.0
AGENT_LOOK_M = (0.4, 0.9)  # the reasoner's goals look from 0.45 m (search 0.8 m)
AGENT_LOOK_BEARINGS = (None, 0.0, 90.0, -90.0, 180.0)  # None: keep the side the head is on


@dataclass(frozen=True, slots=True, eq=False)
class Dataset:
    rgb: np.ndarray  # (N, H, W, 3) uint8
    depth: np.ndarray  # (N, H, W) float32
    labels: np.ndarray  # (N, H, W) uint8 class indices into ``classes``
    classes: tuple[str, ...]
    scene_seeds: tuple[int, ...]

    def __len__(self) -> int:
        return len(self.rgb)

    def content_hash(self) -> str:
        """SHA-256 over every image, depth and label byte and the class list."""
        h = hashlib.sha256(",".join(self.classes).encode())
        for a in (self.rgb, self.depth, self.labels):
            h.update(str(a.shape).encode())
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()


def class_labels(gt: GroundTruthFrame, classes: tuple[str, ...]) -> np.ndarray:
    """Per-pixel class indices from the sim's instance image; unknown classes are background."""
    index = {c: i for i, c in enumerate(classes)}
    lut = np.zeros(len(gt.object_ids) + 1, np.uint8)
    for i, cls in enumerate(gt.object_classes, start=1):
        lut[i] = index.get(cls, 0)
    return lut[gt.instance]


def random_view(rng: np.random.Generator, world, scene, default_pose, focus_point=None):
    """A camera pose looking at a random object (or at ``focus_point``, a world point), or a
    jittered version of the default view."""
    from services.sim import poses

    if focus_point is None and rng.random() < 0.3:
        p = np.asarray(default_pose.position) + rng.normal(0, [0.1, 0.15, 0.1])
        m = poses.to_matrix(default_pose)
        target = p + m[:3, 2] * 1.2 + rng.normal(0, 0.08, 3)
        return poses.look_at(p, target)
    if focus_point is not None:
        target = np.asarray(focus_point, float) + rng.normal(0, 0.05, 3)
    else:
        focus = [o for o in scene.objects if o.cls in FOCUS_CLASSES] or list(scene.objects)
        obj = focus[int(rng.integers(len(focus)))]
        target = np.asarray(obj.pose.position) + rng.normal(0, 0.05, 3)
    dist = rng.uniform(0.6, 1.6)
    # from the robot's side of the room (-x), above, any azimuth in a 140 deg fan
    az = np.deg2rad(rng.uniform(-70, 70))
    el = np.deg2rad(rng.uniform(10, 50))
    eye = target + dist * np.array([-np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
    eye[2] = max(eye[2], 0.15)
    return poses.look_at(eye, target)


def agent_look(rng: np.random.Generator, world, scene) -> bool:
    """Turn the head as the agent's goals do (reasoning/goals.py): ``look_at`` a random mug,
    hook or table from 0.4-0.9 m, on a random side; False when the sim refuses (unreachable)."""
    focus = [o.id for o in scene.objects if o.cls in ("Mug", "Hook", "Table")]
    if not focus:
        return False
    params = [("distance", float(rng.uniform(*AGENT_LOOK_M)))]
    bearing = AGENT_LOOK_BEARINGS[int(rng.integers(len(AGENT_LOOK_BEARINGS)))]
    if bearing is not None:
        params.append(("bearing", bearing))
    target = focus[int(rng.integers(len(focus)))]
    return world.apply(Action("agent-look", "look_at", target, params=tuple(params))).ok


def _lift_a_mug(world, scene, rng: np.random.Generator, tag: str) -> np.ndarray | None:
    """Pick a random movable mug and carry it to a random point in the air; its position, or
    None when no mug can be picked (the robot's reach). The agent's own manipulation makes
    frames no static scene has: a mug in the gripper, seen from near, in mid-air."""
    from hanging.schema import Pose

    mugs = [o.id for o in scene.objects if o.cls == "Mug"]
    for i in rng.permutation(len(mugs)):
        if world.apply(Action(f"{tag}-pick", "pick", object_id=mugs[i])).ok:
            break
    else:
        return None
    held = world.held_object
    start = np.asarray(world.object_pose(held).position)
    goal = start + np.array([*rng.uniform(-0.25, 0.25, 2), rng.uniform(0.15, 0.45)])
    carry = Action(f"{tag}-carry", "carry", pose=Pose(tuple(goal), world.object_pose(held).orientation),
                   params=(("duration", 0.1),))
    if world.apply(carry).ok:
        while world.busy:
            world.step(10)
    return np.asarray(world.object_pose(held).position)


def render_scene_views(
    seed: int, views: int, rng: np.random.Generator, resolution=(320, 240), settle_steps: int = 60,
    lift: bool = False, agent_look_p: float = AGENT_LOOK_P,
) -> list[tuple[Frame, GroundTruthFrame]]:
    """``views`` frames of one random scene. With ``lift`` the second half of the views is
    taken after the gripper lifted a mug, every other one looking at that mug. A share
    ``agent_look_p`` of the others are the agent's own looks (agent_look)."""
    from services.sim.core import SimWorld
    from services.sim.scene import random_scene

    # The training scenes keep the robot at the origin, as the base models were trained: from
    # there its lifts take mugs off the table and floor. Trained with the scenes' nearer base
    # (random_scene), whose lifts can also reach the hanging mugs and pull them through their
    # hooks, the quick demo's base model took hanging mugs to be held by the wall (no
    # MugSuppByHook exemplar in three CI runs; one run with the origin: 52)
    scene = random_scene(seed, resolution=tuple(resolution), robot_base=(0.0, 0.0, 0.0))
    world = SimWorld(scene, render=True)
    try:
        world.step(settle_steps)
        default_pose = scene.robot.cameras[0].pose
        lift_at = (views + 1) // 2 if lift and views >= 2 else views
        held_at = None
        out = []
        for k in range(views):
            if k == lift_at:
                held_at = _lift_a_mug(world, scene, rng, f"view-{seed}")
            focus = held_at if held_at is not None and k % 2 == 0 else None
            if k == 0 or (held_at is not None and k == lift_at):
                world.apply(Action(f"view-{seed}-{k}", "move_camera", pose=default_pose))
            elif (focus is not None or agent_look_p <= 0 or rng.random() >= agent_look_p
                  or not agent_look(rng, world, scene)):
                pose = random_view(rng, world, scene, default_pose, focus)
                world.apply(Action(f"view-{seed}-{k}", "move_camera", pose=pose))
            out.append(world.render(scene.robot.cameras[0].name))
        return out
    finally:
        close = getattr(world, "close", None)
        if close is not None:
            close()


def render_dataset(
    seeds: list[int] | range,
    views_per_scene: int,
    *,
    classes: tuple[str, ...] = CLASSES,
    resolution=(320, 240),
    view_seed: int = 0,
    on_scene=None,
    lift: bool = False,
    agent_look_p: float = AGENT_LOOK_P,
) -> Dataset:
    """Render ``views_per_scene`` frames of each seeded random scene. ``on_scene(i, n)`` reports
    progress."""
    rng = np.random.default_rng(view_seed)
    rgb, depth, labels = [], [], []
    seeds = list(seeds)
    for i, seed in enumerate(seeds):
        for frame, gt in render_scene_views(seed, views_per_scene, rng, resolution, lift=lift,
                                            agent_look_p=agent_look_p):
            rgb.append(frame.rgb)
            depth.append(frame.depth.astype(np.float32))
            labels.append(class_labels(gt, classes))
        if on_scene is not None:
            on_scene(i + 1, len(seeds))
    return Dataset(np.stack(rgb), np.stack(depth), np.stack(labels), classes, tuple(seeds))


def save_dataset(path, ds: Dataset) -> None:
    """Atomic .npz cache of a dataset."""
    import os

    tmp = f"{path}.tmp-{os.getpid()}.npz"
    np.savez_compressed(tmp, rgb=ds.rgb, depth=ds.depth, labels=ds.labels,
                        classes=np.array(ds.classes), seeds=np.array(ds.scene_seeds))
    os.replace(tmp, path)


def load_dataset(path) -> Dataset:
    with np.load(path) as z:
        return Dataset(z["rgb"], z["depth"], z["labels"], tuple(str(c) for c in z["classes"]),
                       tuple(int(s) for s in z["seeds"]))

"""Simulation bus adapter: frames out at a fixed rate (latest-only), actions in (queryable)."""

from __future__ import annotations

from hanging import keys
from hanging.bus import Runtime
from hanging.schema import Action, ActionResult, GroundTruthQuery, GroundTruthReport

from .config import SimConfig
from .core import SimWorld
from .scene import load_scene, random_scene


def build_scene(spec: str):
    if spec.startswith("random:"):
        return random_scene(int(spec.split(":", 1)[1]))
    return load_scene(spec)


class SimNode:
    def __init__(self, rt: Runtime, cfg: SimConfig, world: SimWorld | None = None):
        self.rt, self.cfg = rt, cfg
        self.world = world or SimWorld(build_scene(cfg.scene), render=True, timestep=cfg.timestep)
        self.steps_per_frame = max(1, round(1.0 / (cfg.rate_hz * cfg.timestep)))
        # Frames: DROP under congestion - a slow reader gets the newest, never a queue.
        self.frames = rt.publisher(keys.frames(rt.robot, cfg.camera), drop_when_congested=True)
        self.gt = (
            rt.publisher(keys.ground_truth(rt.robot, cfg.camera), drop_when_congested=True)
            if cfg.publish_ground_truth
            else None
        )
        rt.queryable(keys.sim_action(rt.robot), Action, self.on_action)
        # Evaluation only (demo report, benchmarks): the agent's services never ask this.
        rt.queryable(keys.ground_truth_eval(rt.robot), GroundTruthQuery, self.on_ground_truth)
        # where the gripper can go, for the pose solver (state: repeated for late joiners)
        self.robot = rt.publisher(keys.robot_description(rt.robot))
        rt.every(1.0, lambda: self.robot.put(self.world.robot_description()), name="robot-description")
        self._last_positions: dict[str, tuple] = {}
        if cfg.clock == "realtime":
            rt.every(1.0 / cfg.rate_hz, self.tick, name="physics+render")
        self.publish_frame()

    def tick(self) -> None:
        self._last_positions = {i: self.world.object_pose(i).position for i in self.world.object_ids}
        self.world.step(self.steps_per_frame)
        self.publish_frame()

    def on_ground_truth(self, q: GroundTruthQuery, _env) -> GroundTruthReport:
        w = self.world
        for oid in (q.object_id, q.supporter_id):
            if oid and oid not in w.object_ids:
                return GroundTruthReport(
                    q.object_id, q.supporter_id, False, reason=f"unknown object {oid!r}"
                )
        pose = w.object_pose(q.object_id)
        before = self._last_positions.get(q.object_id, pose.position)
        moved = sum((a - b) ** 2 for a, b in zip(pose.position, before)) ** 0.5
        dt = self.steps_per_frame * self.cfg.timestep
        report = dict(on_floor=w.is_on_floor(q.object_id), at_rest=moved / dt < 0.01, pose=pose)
        if q.supporter_id:
            report["touching"] = frozenset((q.object_id, q.supporter_id)) in w.true_contacts()
            try:
                report["hooked"] = w.is_hooked(q.object_id, q.supporter_id)
            except ValueError as exc:  # not a mug/hook pair: "hooked" does not apply
                report["reason"] = str(exc)
        return GroundTruthReport(q.object_id, q.supporter_id, True, **report)

    def publish_frame(self) -> None:
        frame, gt = self.world.render(self.cfg.camera)
        self.frames.put(frame)
        if self.gt is not None:
            self.gt.put(gt)
        self.rt.counters.extra["sim_time_s"] = round(self.world.time, 3)

    def on_action(self, action: Action, _env) -> ActionResult:
        held = self.world.held_object
        result = self.world.apply(action)
        if action.kind == "release" and result.ok and held is not None:
            # evaluation: was the pose the agent chose hooked before physics acted on it?
            # (a mug that falls later fell from a hooked pose, or was never hooked)
            pose = self.world.object_pose(held)
            self.rt.log.info("released %s at %s %s: %s (ground truth)", held,
                             tuple(round(v, 4) for v in pose.position),
                             tuple(round(v, 4) for v in pose.orientation),
                             "hooked" if held in self.world.hooked_mugs() else "not hooked")
        if action.kind == "step" and result.ok and self.cfg.clock == "lockstep":
            self.publish_frame()  # lock-step: a frame after every step request
        return result

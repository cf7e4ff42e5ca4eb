"""Pose-solver bus adapter: the solve queryable, fed by the views it has seen.

It keeps the most recent frames paired with perception's masks (by frame id). A request names
the object and the supporter; if the request carries no views, the solver merges the recent
views that show them. The object's pose is not known to the agent, so candidates are rigid
*transforms of what was seen* (object_pose = identity): the place action applies them to the
object's current pose (``relative=1``).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import replace
from pathlib import Path

from hanging import keys
from hanging.bus import Runtime
from hanging.codec import encode
from hanging.files import write_atomic
from hanging.schema import Frame, MaskSet, Pose, RobotDescription, SolveReply, SolveRequest

from .config import PoseSolverConfig
from .core import PoseSolver, error_reply
from .sightings import Sightings, renamed

MAX_VIEWS = 4


class PoseSolverNode:
    def __init__(self, rt: Runtime, cfg: PoseSolverConfig):
        self.rt, self.cfg = rt, cfg
        self.solver = PoseSolver(cfg)
        self.sightings = Sightings(cfg.part_class)
        self.frames: OrderedDict[int, Frame] = OrderedDict()
        self.views: OrderedDict[int, tuple[Frame, MaskSet]] = OrderedDict()
        # solves written to cfg.dump_dir, numbered on from a process before this one (a
        # restarted solver's numbers began at 1 again, beside the wedged one's dumps)
        self.dumped = dumps_in(cfg.dump_dir)
        rt.subscribe(keys.frames(rt.robot), Frame, self.on_frame, max_queue=16)
        rt.subscribe(keys.masks(rt.robot), MaskSet, self.on_masks)
        rt.subscribe(keys.robot_description(rt.robot), RobotDescription, self.on_robot)
        rt.queryable(keys.solve(rt.robot), SolveRequest, self.on_solve)

    def on_robot(self, robot: RobotDescription, _env) -> None:
        if self.solver.robot != robot:
            self.rt.log.info("robot: base %s, reach %.2f m", robot.base, robot.reach_m)
        self.solver.robot = robot

    def on_frame(self, frame: Frame, _env) -> None:
        self.frames[frame.frame_id] = frame
        while len(self.frames) > 30:
            self.frames.popitem(last=False)

    def on_masks(self, masks: MaskSet, _env) -> None:
        frame = self.frames.get(masks.frame_id)
        if frame is not None and masks.objects:
            self.sightings.remember(frame, masks)
            self.views[masks.frame_id] = (frame, masks)
            while len(self.views) > 60:
                self.views.popitem(last=False)

    def _current_ids(self, *named: str) -> dict[str, str]:
        """For each named id, the id it has in the recent views: itself, or the object of its
        class where it was last seen (sightings.py)."""
        present = {m.object_id for _, ms in self.views.values() for m in ms.objects}
        out = {}
        for oid in named:
            now = self.sightings.alias(oid, present)
            if now is not None:
                self.rt.log.info("solve: %s is not in the recent views; %s is where it was", oid, now)
                self.rt.counters.extra["aliased_ids"] = self.rt.counters.extra.get("aliased_ids", 0) + 1
            out[oid] = now or oid
        return out

    def _views_with(self, object_id: str, supporter_id: str) -> tuple[list[Frame], list[MaskSet]]:
        """Recent, distinct views that show the object or the supporter (at least one each
        when available): the two need not be in the same picture."""
        picked: list[tuple[Frame, MaskSet]] = []
        have = {object_id: 0, supporter_id: 0}
        for frame, masks in reversed(self.views.values()):
            present = {m.object_id for m in masks.objects} & set(have)
            if not present or not all(_apart(frame.camera_pose, f.camera_pose) for f, _ in picked):
                continue
            if len(picked) >= MAX_VIEWS - 1 and all(have[i] for i in present):
                continue  # keep the last slot for whatever is still missing
            picked.append((frame, masks))
            for i in present:
                have[i] += 1
            if len(picked) >= MAX_VIEWS:
                break
        return [f for f, _ in picked], [m for _, m in picked]

    def on_solve(self, req: SolveRequest, _env) -> SolveReply:
        if not req.frames:  # the views it has seen; candidates transform what they show
            ids = self._current_ids(req.object_id, req.supporter_id)
            frames, masks = self._views_with(ids[req.object_id], ids[req.supporter_id])
            for named, now in ids.items():  # the solver and the reply speak of what was asked
                if now != named:
                    masks = [renamed(ms, now, named, self.cfg.part_class) for ms in masks]
            if not frames:
                return error_reply(req.request_id, "not_in_view",
                                   f"no recent view shows {req.object_id!r} or {req.supporter_id!r}")
            req = replace(req, frames=tuple(frames), masks=tuple(masks),
                          object_pose=req.object_pose or Pose())
        name = self._dump_name(req) if self.cfg.dump_dir else ""
        if name:  # before the solve: a solve that never returns can be replayed offline
            self._dump(name, "request", req)
        reply = self.solver.handle(replace(req, time_limit_s=min(req.time_limit_s, self.cfg.time_limit_s)))
        self.rt.counters.extra.update(last_solve_s=round(reply.solve_s, 3),
                                      last_evaluated=reply.evaluated)
        if name:
            self._dump(name, "reply", reply)
        return reply

    def _dump_name(self, req: SolveRequest) -> str:
        # numbered: a goal that looks from another side asks again under the same id
        self.dumped += 1
        return f"{self.dumped:04d}-" + "".join(c if c.isalnum() or c in "-_" else "_"
                                               for c in req.request_id)

    def _dump(self, name: str, what: str, message) -> None:
        try:
            Path(self.cfg.dump_dir).mkdir(parents=True, exist_ok=True)
            write_atomic(Path(self.cfg.dump_dir) / f"{name}.{what}.msgpack", encode(message))
        except OSError as exc:  # a full disk must not stop the solver
            self.rt.log.warning("solve dump to %s failed: %s", self.cfg.dump_dir, exc)


def _apart(a: Pose, b: Pose, min_m: float = 0.05) -> bool:
    return sum((x - y) ** 2 for x, y in zip(a.position, b.position)) ** 0.5 >= min_m or \
        abs(sum(x * y for x, y in zip(a.orientation, b.orientation))) < 0.995


def dumps_in(folder: str) -> int:
    """The highest number of a solve dump in ``folder`` (0: none, or no folder)."""
    if not folder or not Path(folder).is_dir():
        return 0
    numbers = [int(p.name[:4]) for p in Path(folder).glob("[0-9][0-9][0-9][0-9]-*.msgpack")]
    return max(numbers, default=0)

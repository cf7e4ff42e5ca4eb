"""Pose solver core (pure): poses that make a supporter support an object.

Constraints, from the naive theory of support (margins in metres, > 0 means met):

* ``contact``: the moved geometry G comes within ``contact_tolerance_m`` of the supporter;
* ``above``: at the contact, G lies above the supporter (the supporter is below it);
* ``through_opening`` (mode ``part`` only): the supporter passes *under the part's opening*: the
  part has material above the supporter (resting on it) and below it in the same column, the
  object surrounds the supporter in the cross-section there, and the supporter sticks out past
  the part on both sides along its own axis (a hook through a handle, not a handle on a tip);
* ``no_overlap``: the whole moved object, as voxel-sized blobs, does not overlap the supporter
  or any obstacle (python-fcl), with ``clearance_m`` to spare.

Mode ``part``: G is the functional part (e.g. the perceived MugSuppByHook region). Mode
``whole``: G is the whole object and only contact, above and no_overlap apply, as a naive solver
would. The search is the same in both modes: orientations (yaw steps times a few tilts about the
object's horizontal principal axes) times resting placements (a downward-facing point of G set
one gap above a top-surface point of the supporter), a voxel-grid broad phase, then exact checks
of the best-ranked survivors. Ranking prefers placements whose centre of mass is close to
vertically below the contact (little swing after release).

A target pose is a rigid transform applied to the observed object: ``p' = R (p - pivot) + t``.
The reply gives the object frame's world pose after that transform, from ``object_pose``, the
object's current pose estimate. In mode ``part`` the best placements are then turned about the
supporter's axis until the centre of mass hangs below it (no swing after release).

Goal ``set_down``: the supporter is the table (its top = the highest horizontal RANSAC plane
of the supporter cloud); the lift path raises the part off the obstacle it hangs on and slides
it along that hook's axis past its free end (what the part says about how to leave), then the
object is set in a stable resting orientation (trimesh stable poses of the cloud's hull, centre
of mass inside the footprint) on a free spot of the table top.

API: ``solve(...)`` on clouds (pure, time via ``clock``), and ``PoseSolver.handle(SolveRequest)``
on frames + masks, for the bus queryable. Neither raises on bad input: a typed error reply has
``failing_constraint == "input"`` and ``reason`` starting with the problem.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import replace

import numpy as np
import open3d as o3d
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial.transform import Rotation

from hanging.revolution import toward_base
from hanging.schema import Pose, PoseCandidate, RobotDescription, SolveReply, SolveRequest
from services.pose_solver.collision import FclChecker, VoxelGrid
from services.pose_solver.config import PoseSolverConfig
from services.pose_solver.geometry import (BodyFit, GeometryError, clouds_from_views, fit_body,
                                           mass_centre, matrix_pose, pose_matrix, stable_poses,
                                           top_height)

GOALS = ("hang", "set_down")
MODES = ("part", "whole")
HANG_CONSTRAINTS = {"part": ("contact", "above", "through_opening", "no_overlap"),
                    "whole": ("contact", "above", "no_overlap")}
UP = np.array([0.0, 0.0, 1.0])


# A supporter's top surface faces up within 60 degrees (a 35-degree coat-rack arm's: 0.82).
TOP_NORMAL_Z = 0.5
STANDING_DEG = 20.0  # set_down: a body of revolution whose axis is this near vertical stands
DROP_VOXELS = 2  # set_down: how many voxels higher a place that touches the top is tried
LOW_END_Z = 0.09  # set_down: an axis at least this steep (5 degrees) has its base low
MIN_CHECKS_PAST_DEADLINE = 32  # set_down: exact collision checks made even when out of time


def error_reply(request_id: str, problem: str, detail: str, solve_s: float = 0.0) -> SolveReply:
    """A typed error: ``failing_constraint="input"`` and ``reason`` starting with the problem."""
    return SolveReply(request_id, ok=False, failing_constraint="input",
                      reason=f"{problem}: {detail}", solve_s=solve_s)


def solve(
    *,
    object_points: np.ndarray,
    part_points: np.ndarray,
    supporter_points: np.ndarray,
    obstacles: Mapping[str, np.ndarray],
    object_pose: Pose,
    goal: str = "hang",
    mode: str = "part",
    config: PoseSolverConfig = PoseSolverConfig(),
    request_id: str = "",
    max_candidates: int | None = None,
    time_limit_s: float | None = None,
    clock: Callable[[], float] = time.perf_counter,
    robot: RobotDescription | None = None,
    supporter_normals: np.ndarray | None = None,
    body: BodyFit | None = None,
) -> SolveReply:
    """Ranked poses for ``goal`` ("hang" on the supporter, or "set_down" on it as a table).
    With ``robot``, poses and paths the gripper cannot reach are left out ("reach"). With
    ``supporter_normals`` (outward, one per supporter point), only surface facing up is
    rested on. With ``body`` (the object's body of revolution fitted to its seen points, as
    ``clouds_from_views`` gives it), set_down stands it on its base without fitting again."""
    start = clock()
    if goal not in GOALS:
        return error_reply(request_id, "unknown_goal", f"{goal!r}, expected one of {GOALS}")
    if mode not in MODES:
        return error_reply(request_id, "unknown_mode", f"{mode!r}, expected one of {MODES}")
    clouds = {"object": object_points, "supporter": supporter_points}
    if mode == "part" or goal == "set_down":
        clouds["part"] = part_points
    for name, pts in clouds.items():
        pts = np.asarray(pts, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1:] != (3,) or not np.all(np.isfinite(pts)):
            return error_reply(request_id, "bad_cloud", f"{name} cloud must be finite (N, 3)")
        if len(pts) < (config.min_points // 2 if name == "part" else config.min_points):
            problem = {"object": "empty_mask", "part": "part_not_found",
                       "supporter": "supporter_out_of_view"}[name]
            return error_reply(request_id, problem, f"{name} cloud has {len(pts)} points")
    deadline = start + (config.time_limit_s if time_limit_s is None else time_limit_s)
    n_out = config.max_candidates if max_candidates is None else max_candidates
    search = _Search(np.asarray(object_points, float), np.asarray(part_points, float),
                     np.asarray(supporter_points, float), obstacles, object_pose, mode, config, robot,
                     supporter_normals, body)
    if goal == "hang":
        reply = search.hang(n_out, deadline, clock)
    else:
        reply = search.set_down(n_out, deadline, clock)
    return SolveReply(request_id, reply.ok, reply.candidates, reply.failing_constraint,
                      reply.reason, reply.evaluated, clock() - start)


class PoseSolver:
    """Request-level solver: SolveRequest (frames + masks) in, SolveReply out; never raises."""

    def __init__(self, config: PoseSolverConfig = PoseSolverConfig(),
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.config = config
        self.clock = clock
        self.robot: RobotDescription | None = None  # set by the node from the sim's description

    def handle(self, request: SolveRequest) -> SolveReply:
        cfg, start = self.config, self.clock()
        if request.goal not in GOALS:
            return error_reply(request.request_id, "unknown_goal",
                               f"{request.goal!r}, expected one of {GOALS}")
        if request.mode not in MODES:
            return error_reply(request.request_id, "unknown_mode",
                               f"{request.mode!r}, expected one of {MODES}")
        try:
            clouds = clouds_from_views(
                request.frames, request.masks, request.object_id, request.supporter_id,
                voxel_m=cfg.voxel_m, part_class=cfg.part_class,
                workspace_margin_m=cfg.workspace_margin_m if request.goal == "hang" else 0.6,
                min_points=cfg.min_points, revolve_unseen=cfg.revolve_unseen,
                need_part=request.mode == "part" or request.goal == "set_down",
                # hanging puts the part on the hook: only what sticks out of the body counts
                # (the set-down lift path uses the part as perceived)
                trim_part=cfg.trim_part_on_body and request.goal == "hang",
                grow_part=cfg.grow_part_to_protrusion and request.goal == "hang",
                # taking a hanging mug off: what its hook holds up is the part, if the part
                # head does not see it (live unhook goals failed part_not_found so)
                part_from_contact_m=cfg.held_part_contact_m if request.goal == "set_down" else 0.0,
                body_reach_m=cfg.body_reach_m if request.goal == "set_down" else 0.0)
        except GeometryError as exc:
            return error_reply(request.request_id, exc.problem, exc.detail, self.clock() - start)
        pose = request.object_pose
        if pose is None:
            pose = Pose(tuple(float(v) for v in clouds.object_points.mean(0)))
        remaining = request.time_limit_s - (self.clock() - start)
        reply = solve(object_points=clouds.object_points, part_points=clouds.part_points,
                      supporter_points=clouds.supporter_points, obstacles=clouds.obstacles,
                      supporter_normals=clouds.supporter_normals, body=clouds.body,
                      object_pose=pose, goal=request.goal, mode=request.mode, config=cfg,
                      request_id=request.request_id, max_candidates=request.max_candidates,
                      time_limit_s=max(remaining, 0.05), clock=self.clock, robot=self.robot)
        return replace(reply, solve_s=self.clock() - start)


def _worst(failures: Counter, checked: Counter, default: str) -> str:
    """The constraint that failed most: highest share of the candidates it was checked on."""
    rates = {k: failures[k] / checked[k] for k in failures if checked[k]}
    if not rates:
        return default
    return max(rates, key=lambda k: (rates[k], failures[k]))


def _fps(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of k farthest-point samples (deterministic: starts at the lowest point)."""
    if len(points) <= k:
        return np.arange(len(points))
    chosen = [int(np.argmin(points[:, 2]))]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(k - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return np.array(chosen)


def _keys(idx: np.ndarray) -> np.ndarray:
    """One int64 per cell of small integer coordinates (|i| < 4096)."""
    return ((idx[:, 0] + 4096) << 26) + ((idx[:, 1] + 4096) << 13) + (idx[:, 2] + 4096)


def _rot(axis: np.ndarray, deg: float) -> np.ndarray:
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.deg2rad(deg)).as_matrix()


def _line_frame(points: np.ndarray, centre: np.ndarray, radius: float,
                elongated: bool = False) -> np.ndarray | None:
    """Main direction of ``points`` near ``centre`` (a hook's local axis), unit, or None.

    With ``elongated``, None also where the points are not line-like (second principal spread
    above 0.4 of the first: a plate or a blob, nothing that can pass through an opening).
    """
    near = points[np.linalg.norm(points - centre, axis=1) < radius]
    if len(near) < 5:
        return None
    _, s, vt = np.linalg.svd(near - near.mean(0), full_matrices=False)
    if elongated and s[1] > 0.4 * s[0]:
        return None
    return vt[0]


class _Search:
    def __init__(self, obj, part, sup, obstacles, object_pose, mode, cfg: PoseSolverConfig,
                 robot: RobotDescription | None = None, sup_normals: np.ndarray | None = None,
                 body: BodyFit | None = None):
        self.cfg, self.mode, self.vox = cfg, mode, cfg.voxel_m
        self.body = body
        self.robot = robot
        self.obj, self.part, self.sup = obj, part, sup
        self.sup_normals = sup_normals if sup_normals is not None and len(sup_normals) == len(sup) \
            else None
        self.geom = part if mode == "part" else obj
        self.pivot = obj.mean(0)
        # centre of mass from a thin-walled body-of-revolution model of the cloud (the plain
        # centroid of surface samples sat 13 mm too high on sim mugs, tilting hung mugs 15 deg)
        self.com = mass_centre(obj, self.vox, part)
        self.pose = pose_matrix(object_pose)
        self.extent = float(np.linalg.norm(obj.max(0) - obj.min(0)))
        self.raw_obstacles = {k: np.asarray(p, float) for k, p in obstacles.items() if len(p)}
        self.sup_tree = cKDTree(sup)
        # where the gripper will hold the object (the robot takes it from above its centre):
        # reach is the gripper's. Checking the object's points alone let carries through whose
        # gripper was 1.81-1.82 m from the base (reach 1.80; 2 of 4 unhook trials in a run)
        # (solve() has refused empty clouds before a search is made). Over the body's axis
        # (through the centre of mass), not the seen points' mean: a view shows one side, and
        # the robot grips the middle of all of it (the seen side's mean lies up to 0.64 radii
        # towards the camera; live, 3 of 4 unhook carries had the gripper 1.81-1.82 m out),
        # above the object's top (the robot puts the gripper there)
        above = robot.grasp_above_m if robot else 0.0
        self.grip = np.array([*self.com[:2], top_height(obj, self.vox) + above])

    def out_of_reach(self, rot, centres) -> bool:
        """Whether the object, turned by ``rot`` with its centre at any of ``centres`` (world),
        would have a point farther from the robot's base than its reach (less
        ``reach_margin_m``), or its grip point would, or its centre is outside the working
        heights. The gripper holds the object above its top, so it and (nearly) all of the
        object must be within reach (live, a carry
        with the mug's centre 6 cm inside the reach was refused for the gripper: 1.80 m).
        Unknown robot: never."""
        if self.robot is None:
            return False
        c = np.atleast_2d(np.asarray(centres, float))
        shape = (self.obj[:: max(1, len(self.obj) // 300)] - self.pivot) @ rot.T
        pts = c[:, None, :] + shape[None, :, :]
        # the 90th percentile, not the farthest point: a perceived cloud has stray points (a
        # wall pixel taken for the mug put a hanging mug's lift path out of reach)
        base = np.asarray(self.robot.base, float)
        limit = self.robot.reach_m - self.cfg.reach_margin_m
        far = np.percentile(np.linalg.norm(pts - base, axis=2), 90, axis=1) > limit
        grip = c + (self.grip - self.pivot) @ rot.T
        far |= np.linalg.norm(grip - base, axis=1) > self.robot.reach_m - self.cfg.grip_margin_m
        return bool(far.any() or (c[:, 2] < self.robot.min_z).any() or (c[:, 2] > self.robot.max_z).any())

    def use_region(self, lo, hi, extra=()) -> None:
        """Collision geometry (grid + fcl) of the obstacles inside the box lo..hi, plus extra."""
        others = [p[np.all((p >= lo) & (p <= hi), axis=1)] for p in self.raw_obstacles.values()]
        self.obstacle_ids = list(self.raw_obstacles)
        self.obstacle_list = others
        parts = [p for p in (*extra, *others) if len(p)]
        self.env = np.concatenate(parts) if parts else np.zeros((1, 3)) + 1e3
        self.grid = VoxelGrid(self.env, self.vox, pad_m=self.extent + 0.02)
        self.fcl = FclChecker(self.obj - self.pivot, self.env, self.vox, self.cfg.clearance_m)
        self.evaluated = 0

    # ---------------------------------------------------------------- orientations
    def orientations(self) -> list[tuple[float, float, str, np.ndarray]]:
        xy = self.obj[:, :2] - self.pivot[:2]
        _, _, vt = np.linalg.svd(xy, full_matrices=False)
        a1 = np.array([vt[0, 0], vt[0, 1], 0.0])
        a2 = np.array([vt[1, 0], vt[1, 1], 0.0])
        tilts = [(t, "a2", _rot(a2, t)) for t in self.cfg.tilts_deg]
        tilts += [(t, "a1", _rot(a1, t)) for t in self.cfg.side_tilts_deg]
        out = []
        for tilt, axis_name, r_tilt in tilts:
            for yaw in np.arange(0.0, 360.0, self.cfg.yaw_step_deg):
                out.append((float(yaw), tilt, axis_name, _rot(UP, yaw) @ r_tilt))
        return out

    # ---------------------------------------------------------------- supporter features
    def supporter_tops(self) -> list[dict]:
        """Top-surface samples of the supporter with its local axis and extent along it."""
        idx = self.grid.index(self.sup)
        keys = set(map(tuple, idx))
        top = np.array([(i, j, k + 1) not in keys for i, j, k in idx])
        if self.sup_normals is not None:
            # seen facing up: a rod seen from below is a shell whose underside has the empty
            # inside above it (live, handles were rested there, inside a coat-rack arm sloping
            # up towards the head; the physics pushed them out and the mugs fell)
            top &= self.sup_normals[:, 2] >= TOP_NORMAL_Z  # and known: NaN is not a top
        cand = self.sup[top]
        tops = []
        for i in _fps(cand, self.cfg.supporter_points * 6):
            p = cand[i]
            axis = _line_frame(self.sup, p, 0.03, elongated=self.mode == "part")
            if axis is None:
                continue
            ax = self._axial(self.sup, p, axis, 0.015)
            if self.mode == "part" and (abs(axis[2]) > 0.7 or np.ptp(ax) < 0.03):
                continue  # through_opening needs a roughly horizontal, elongated supporter here
            tops.append({"point": p, "index": self.grid.index(p[None])[0], "axis": axis,
                         "span": (float(ax.min()), float(ax.max()))})
            if len(tops) >= self.cfg.supporter_points:
                break
        return tops

    def _axial(self, pts: np.ndarray, c: np.ndarray, axis: np.ndarray, radius: float):
        rel = pts - c
        a = rel @ axis
        r = np.linalg.norm(rel - np.outer(a, axis), axis=1)
        return a[r < radius]

    # ---------------------------------------------------------------- hang
    def hang(self, n_out: int, deadline: float, clock) -> SolveReply:
        cfg, vox = self.cfg, self.vox
        sup = self.sup
        reach = 1.5 * self.extent + 0.05
        self.use_region(sup.min(0) - reach, sup.max(0) + reach, [sup])
        tops = self.supporter_tops()
        if not tops:
            if self.mode == "part":
                return SolveReply("", False, failing_constraint="through_opening",
                                  reason="no roughly horizontal, elongated piece of the supporter "
                                         "that could pass through the part's opening")
            return SolveReply("", False, failing_constraint="contact",
                              reason="supporter has no top surface to rest on")
        t_idx = np.array([t["index"] for t in tops])
        t_axes = np.array([t["axis"] for t in tops])
        t_span = np.array([t["span"] for t in tops])
        t_horizontal = np.abs(t_axes[:, 2]) < 0.7  # a vertical supporter cannot pass under a part
        failures: Counter = Counter()
        checked: Counter = Counter()
        survivors = []
        timed_out = False
        lift = np.array([0, 0, 1 + cfg.gap_voxels])
        # broad phase gets 60 % of the time; exact checks of the best survivors the rest
        broad_deadline = clock() + 0.6 * (deadline - clock())
        for oi, (yaw, tilt, axis_name, rot) in enumerate(self.orientations()):
            if clock() > broad_deadline:
                timed_out = True
                break
            g_rel = (self.geom - self.pivot) @ rot.T
            g_idx = np.unique(np.rint(g_rel / vox).astype(np.int64), axis=0)
            keys = _keys(g_idx)
            below = np.isin(_keys(g_idx - [0, 0, 1]), keys)
            rest = g_idx[~below]  # downward-facing cells of G: where it can rest on something
            o_idx = np.rint((self.obj - self.pivot) @ rot.T / vox).astype(np.int64)
            if self.mode == "part":
                # a resting cell can only sit over an opening if the object (the part or the
                # body that closes the handle's loop) continues below it in the same column
                col = rest[:, 0] * 100003 + rest[:, 1]
                allcol = o_idx[:, 0] * 100003 + o_idx[:, 1]
                order = np.argsort(allcol)
                ucol, first = np.unique(allcol[order], return_index=True)
                colmin = np.minimum.reduceat(o_idx[order, 2], first)
                pos = np.minimum(np.searchsorted(ucol, col), len(ucol) - 1)
                lowest = np.where(ucol[pos] == col, colmin[pos], rest[:, 2])
                through = lowest <= rest[:, 2] - (cfg.gap_voxels + 3)
                failures["through_opening"] += int((~through).sum()) * len(tops)
                checked["through_opening"] += len(through) * len(tops)
                rest = rest[through]
            if len(rest) == 0:
                continue
            rest = rest[_fps(rest.astype(float), cfg.rest_points)]
            k = (t_idx[None, :, :] + lift - rest[:, None, :]).reshape(-1, 3)
            self.evaluated += len(k)
            ok = np.ones(len(k), dtype=bool)
            if self.mode == "part":
                # the supporter must stick out past the part on both sides along its axis
                pa = g_rel @ t_axes.T  # (N, T)
                ra = (rest * vox) @ t_axes.T  # (R, T)
                beyond = np.minimum(t_span[None, :, 1] - (pa.max(0)[None] - ra),
                                    (pa.min(0)[None] - ra) - t_span[None, :, 0])
                ok = (beyond > 0).reshape(-1) & np.tile(t_horizontal, len(rest))
                failures["through_opening"] += int((~ok).sum())
                checked["through_opening"] += len(ok)
            hits = np.ones(len(k), dtype=bool)
            hits[ok] = self.grid.hits_offsets(o_idx, k[ok])
            failures["no_overlap"] += int((hits & ok).sum())
            checked["no_overlap"] += int(ok.sum())
            free = np.nonzero(~hits)[0]
            if len(free) == 0:
                continue
            trans = self.grid.position(k[free])
            com = (self.com - self.pivot) @ rot.T + trans
            contact = t_idx[free % len(tops)]
            contact = self.grid.position(contact)
            swing = np.linalg.norm(com[:, :2] - contact[:, :2], axis=1)
            high = np.maximum(0.0, com[:, 2] - contact[:, 2])
            for j, ci in enumerate(free):
                survivors.append((-(swing[j] + high[j]), oi, rot, trans[j], int(ci) % len(tops)))
        survivors.sort(key=lambda s: s[0], reverse=True)
        good, per_orientation = [], Counter()
        for score, oi, rot, trans, ti in survivors:
            if len(good) >= n_out or clock() > deadline:
                timed_out = timed_out or clock() > deadline
                break
            if per_orientation[oi] >= 2:
                continue
            if self.mode == "part":
                rot, trans = self.equilibrium(rot, trans, tops[ti])
            margins = self.hang_margins(rot, trans, tops[ti])
            failed = [name for name in HANG_CONSTRAINTS[self.mode] if margins[name] <= 0]
            for name in HANG_CONSTRAINTS[self.mode]:
                checked[name] += 1
                if name in failed:
                    break
            if failed:
                failures[failed[0]] += 1
                continue
            per_orientation[oi] += 1
            com = (self.com - self.pivot) @ rot.T + trans
            contact = tops[ti]["point"]
            score = -(float(np.linalg.norm(com[:2] - contact[:2]))
                      + max(0.0, float(com[2] - contact[2])))
            candidate = self.hang_candidate(score, rot, trans, tops[ti], margins)
            checked["reach"] += 1
            if candidate is None:
                failures["reach"] += 1
                per_orientation[oi] -= 1
                continue
            good.append(candidate)
        if good:
            good.sort(key=lambda c: c.score, reverse=True)
            return SolveReply("", True, tuple(good), evaluated=self.evaluated,
                              reason="time_limit" if timed_out else "")
        worst = _worst(failures, checked, "contact")
        return SolveReply("", False, failing_constraint=worst, evaluated=self.evaluated,
                          reason=("time_limit; " if timed_out else "")
                          + "no pose meets all constraints; failures: "
                          + ", ".join(f"{k}={v}" for k, v in failures.most_common()))

    def equilibrium(self, rot, trans, top):
        """Turn the placement about the contact so the centre of mass hangs below it.

        A part threaded on a hook swings about the contact until its centre of mass is under
        it; placing it there keeps it from swinging (the simulation has little damping). Tries
        the full turn about the contact point (the handle can also tilt sideways on a tilted
        hook), then the turn about the hook's axis only, then half of that; keeps the first
        that does not overlap, else the placement as it was.
        """
        c, a = top["point"], top["axis"]
        v = (self.com - self.pivot) @ rot.T + trans - c
        if np.linalg.norm(v) < 1e-4:
            return rot, trans
        turns = []
        full = np.cross(v / np.linalg.norm(v), -UP)
        angle_full = float(np.arctan2(np.linalg.norm(full), v @ -UP / np.linalg.norm(v)))
        if np.linalg.norm(full) > 1e-6:
            turns.append(full / np.linalg.norm(full) * angle_full)
        vp = v - (v @ a) * a
        down = -UP - (-UP @ a) * a
        if np.linalg.norm(vp) > 1e-4 and np.linalg.norm(down) > 1e-3:
            vp, down = vp / np.linalg.norm(vp), down / np.linalg.norm(down)
            angle = float(np.arctan2(np.cross(vp, down) @ a, vp @ down))
            turns += [a * angle, a * angle * 0.5]
        for rotvec in turns:
            turn = Rotation.from_rotvec(rotvec).as_matrix()
            r2, t2 = turn @ rot, turn @ (trans - c) + c
            if not self._blocked(r2, t2):
                return r2, t2
        return rot, trans

    def hang_margins(self, rot, trans, top) -> dict[str, float]:
        cfg = self.cfg
        g = (self.geom - self.pivot) @ rot.T + trans
        d, nearest = self.sup_tree.query(g)
        margins = {"contact": cfg.contact_tolerance_m - float(d.min())}
        # above: the contact region of G lies higher than the supporter's contact region
        tol = cfg.contact_tolerance_m
        g_near = g[d < tol]
        s_near = self.sup[:0]
        if len(g_near):
            s_idx = np.unique(np.concatenate(
                [np.asarray(i, dtype=np.int64) for i in
                 self.sup_tree.query_ball_point(g_near, tol)] + [np.zeros(0, np.int64)]))
            s_near = self.sup[s_idx]
        margins["above"] = float(g_near[:, 2].mean() - s_near[:, 2].mean()) \
            if len(g_near) and len(s_near) else -tol
        if self.mode == "part":
            margins["through_opening"] = self.through_margin(rot, trans, g, top)
        clear = self.fcl.clearance_at(rot, trans)
        margins["no_overlap"] = clear if clear < 0 else clear + 1e-9
        return margins

    def through_margin(self, rot, trans, g, top) -> float:
        """> 0 when the supporter passes through the part's opening (see module doc)."""
        c, axis = top["point"], top["axis"]
        radius = 0.015
        s_ax = self._axial(self.sup, c, axis, radius)
        g_ax = self._axial(g, c, axis, 0.04)
        if len(s_ax) == 0 or len(g_ax) == 0:
            return -0.01
        beyond = min(s_ax.max() - g_ax.max(), g_ax.min() - s_ax.min())
        # the object must surround the supporter in the cross-section at the contact
        o = (self.obj - self.pivot) @ rot.T + trans - c
        a = o @ axis
        slab = o[np.abs(a - np.median(g_ax)) < max(np.ptp(g_ax) / 2, 2 * self.vox)]
        e1 = np.cross(axis, UP)
        if np.linalg.norm(e1) < 1e-6:
            return -0.01  # a vertical supporter cannot pass under anything
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        pr = np.column_stack([slab @ e1, slab @ e2])
        pr = pr[np.linalg.norm(pr, axis=1) < 0.05]
        angle = np.arctan2(pr[:, 1], pr[:, 0]) + np.pi
        sectors = np.unique((angle / (np.pi / 6)).astype(int) % 12)
        missing = max(0, 9 - len(sectors))
        if missing:
            return -0.005 * missing
        return float(beyond)

    def tip_direction(self, c: np.ndarray, axis: np.ndarray) -> np.ndarray:
        """Direction along the supporter's axis toward its free end (fewer off-axis points)."""
        s_ax = self._axial(self.sup, c, axis, 0.015)
        best, best_count = axis, np.inf
        for sign, end in ((1.0, s_ax.max()), (-1.0, s_ax.min())):
            e = c + axis * end
            d = np.linalg.norm(self.sup - e, axis=1)
            rel = self.sup - c
            a = rel @ axis
            off = np.linalg.norm(rel - np.outer(a, axis), axis=1) > 0.02
            count = int(((d < 0.04) & off).sum())
            if count < best_count:
                best, best_count = sign * axis, count
        return best

    def hang_candidate(self, score, rot, trans, top, margins) -> PoseCandidate | None:
        """The candidate with its approach path (along the hook from past its free end), or
        None when the robot cannot reach the pose or the path."""
        tip = self.tip_direction(top["point"], top["axis"])
        g = (self.geom - self.pivot) @ rot.T + trans
        along = (g - top["point"]) @ tip
        s_end = self._axial(self.sup, top["point"], tip, 0.015).max()
        slide = float(s_end - along.min() + self.cfg.exit_margin_m)
        up = UP * self.cfg.lift_m
        waypoints = [trans + tip * slide + up, trans + up, trans]
        if self.out_of_reach(rot, waypoints):
            return None
        blocked = sum(self._blocked(rot, w) for w in np.linspace(waypoints[0], waypoints[1], 8))
        margins = dict(margins, approach_clear=self.vox if blocked == 0 else -self.vox * blocked)
        score = score - 0.05 * blocked
        approach = tuple(self._frame_pose(rot, w) for w in waypoints[:-1])
        return PoseCandidate(self._frame_pose(rot, trans), float(score),
                             tuple(sorted(margins.items())), approach)

    def _blocked(self, rot, trans) -> bool:
        o_idx = self.grid.index((self.obj - self.pivot) @ rot.T + trans)
        return bool(self.grid.hits(o_idx).any())

    def _frame_pose(self, rot, trans) -> Pose:
        m = np.eye(4)
        m[:3, :3] = rot @ self.pose[:3, :3]
        m[:3, 3] = rot @ (self.pose[:3, 3] - self.pivot) + trans
        return matrix_pose(m)

    # ---------------------------------------------------------------- set_down
    def table_top(self):
        """Highest horizontal plane of the supporter cloud: (height, inlier points) or None."""
        pts = self.sup
        best = None
        for _ in range(3):
            if len(pts) < 30:
                break
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
            plane, inl = cloud.segment_plane(self.vox, 3, 200)
            inl = np.asarray(inl, dtype=np.int64)
            if abs(plane[2]) > 0.95 and len(inl) >= 30:
                h = float(np.median(pts[inl, 2]))
                if best is None or h > best[0]:
                    best = (h, pts[inl])
            pts = np.delete(pts, inl, axis=0)
        return best

    def holder(self):
        """The obstacle the part currently touches (the hook it hangs from)."""
        part = self.part if len(self.part) else self.obj
        best = None
        lo, hi = self.obj.min(0) - 0.05, self.obj.max(0) + 0.05
        for oid, pts in self.raw_obstacles.items():
            pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
            if len(pts) == 0:
                continue
            d = float(cKDTree(pts).query(part)[0].min())
            if d < 2 * self.cfg.contact_tolerance_m and (best is None or d < best[0]):
                best = (d, oid, pts)
        return best

    def resting_orientations(self, transforms, probs, min_margin: float = 0.012):
        """Stable resting rotations, best first: (score, rotation).

        trimesh's stable poses of the cloud's convex hull, kept only where the centre of mass
        lies at least ``min_margin`` inside the support polygon (the hull of the points within
        4 mm of the resting plane) - a mug on its side rests on a line and would roll.
        A body of revolution stands on an end: where its symmetry axis fits, the poses that
        turn it within ``STANDING_DEG`` of vertical come first, the one with its closed end
        (seen by points near the axis there: a base, not an opening) down first of those. A
        mug's side with the handle is a stable tripod too, and trimesh ranked it first: with
        ground-truth masks, 6 of 10 set-downs of the bench laid the mug on its side.
        """
        axis = self.body_axis()  # pointing to the closed end (the base) where that is seen
        out = []
        # every stable pose, not the six likeliest: a mug whose base no view showed stands on
        # two rings alike, and its base-down pose was trimesh's 7th and 8th (live, full175:
        # set down on its rim)
        for tf, prob in zip(transforms, probs):
            rot = tf[:3, :3]
            o = (self.obj - self.pivot) @ rot.T
            foot = o[o[:, 2] < o[:, 2].min() + 0.004, :2]
            com = (self.com - self.pivot) @ rot.T
            if len(foot) < 3:
                continue
            try:
                eq = ConvexHull(foot).equations
            except Exception:  # degenerate (a line of points): no area to rest on
                continue
            margin = float(-(eq[:, :2] @ com[:2] + eq[:, 2]).max())
            if margin >= min_margin:
                up = 0.0 if axis is None else float((rot @ axis)[2])
                standing = abs(up) >= np.cos(np.radians(STANDING_DEG))
                out.append(((standing, standing and up < 0, float(prob) + margin), rot))
        out.sort(key=lambda r: r[0], reverse=True)
        return [(key[2], rot) for key, rot in out]

    def body_axis(self) -> np.ndarray | None:
        """The object's symmetry axis (unit, world frame), of the body fitted to its seen
        points (``clouds_from_views``; else fitted here to its points off the part), towards
        its closed end if one is seen; else, where the axis is tilted (``LOW_END_Z``),
        towards its lower end; else with the fit's sign. None where no body of revolution
        fits within two voxels (``hanging.revolution.toward_base``).

        Over 161 live unhooks (runs full140-172; the truth from the simulation's release
        poses), the hanging mug's rim was the higher end 158 times, from 2.5 degrees of tilt
        up (at 10-13 degrees, the old 15-degree limit left the sign to the fit, and 5 of 25
        replayed set-downs stood the mug on its rim). Run full89 had one the other way, 10
        degrees off level.
        """
        fit = self.body
        if fit is None:
            body = self.obj
            if len(self.part):
                body = self.obj[cKDTree(self.part).query(self.obj)[0] >= self.vox]
            fit = fit_body(body, self.vox, among_others=True)
        if fit is None:
            return None
        return toward_base(fit.points, fit.origin, fit.axis, LOW_END_Z)

    def set_down(self, n_out: int, deadline: float, clock) -> SolveReply:
        cfg, vox = self.cfg, self.vox
        table = self.table_top()
        if table is None:
            return SolveReply("", False, failing_constraint="above",
                              reason="no horizontal top plane in the supporter cloud")
        height, top_pts = table
        edges = ConvexHull(top_pts[:, :2]).equations  # a x + b y + c <= 0 inside, (a, b) unit
        eye = np.eye(3)
        lift_path = [np.zeros(3)]
        holder = self.holder()
        # collision geometry around the object for the lift path (the table is far away)
        self.use_region(self.obj.min(0) - 0.18, self.obj.max(0) + 0.18)
        lift_margin = vox
        if holder is not None:
            _, holder_id, hpts = holder
            tree = cKDTree(hpts)
            d, j = tree.query(self.part if len(self.part) else self.obj)
            c = hpts[j[np.argmin(d)]]
            axis = _line_frame(hpts, c, 0.03)
            saved = self.sup
            self.sup = hpts  # tip_direction and _axial work on the holder here
            tip = self.tip_direction(c, axis) if axis is not None else UP
            s_end = self._axial(hpts, c, tip, 0.015).max() if axis is not None else 0.0
            self.sup = saved
            part = self.part if len(self.part) else self.obj
            slide = float(s_end - ((part - c) @ tip).min() + cfg.exit_margin_m)
            # lift just off the hook (not so far that the loop's far side hits it), then
            # slide out along the hook past its free end; keep the least blocked lift
            best = None
            for lift in (cfg.lift_m, cfg.lift_m * 0.6, cfg.lift_m * 0.3):
                up = UP * lift
                path = np.linspace(up, up + tip * slide, 12)
                blocked = sum(self._blocked(eye, w) for w in path)
                if best is None or blocked < best[0]:
                    best = (blocked, up)
                if blocked == 0:
                    break
            blocked, up = best
            lift_path = [up, up + tip * slide, up + tip * slide + UP * 0.05]
            if self.out_of_reach(eye, self.pivot + lift_path[-1]):
                lift_path = lift_path[:-1]  # clear of the hook already: no extra rise (live: 1.81 m)
            if self.out_of_reach(eye, self.pivot + np.array(lift_path)):
                return SolveReply("", False, failing_constraint="reach",
                                  reason="the path off the hook leaves the robot's reach")
            lift_margin = vox if blocked == 0 else -vox * blocked
        try:
            transforms, probs = stable_poses(self.obj, self.com)
        except Exception as exc:  # qhull / degenerate hull: say so instead of crashing the loop
            return SolveReply("", False, failing_constraint="above",
                              reason=f"no stable pose: {exc}")
        good, failures, checked = [], Counter(), Counter()
        shrink = cfg.table_edge_margin_m
        # collision geometry over the table top for the placement
        t_lo = np.r_[top_pts[:, :2].min(0) - self.extent, height - 0.02]
        t_hi = np.r_[top_pts[:, :2].max(0) + self.extent, height + self.extent + 0.1]
        self.use_region(t_lo, t_hi, [self.sup[np.all((self.sup >= t_lo) & (self.sup <= t_hi), 1)]])
        top_z = float(np.percentile(top_pts[:, 2], 95))  # plane inliers scatter by a voxel
        lo, hi = top_pts[:, :2].min(0), top_pts[:, :2].max(0)
        gx, gy = np.meshgrid(np.arange(lo[0], hi[0], 0.02), np.arange(lo[1], hi[1], 0.02))
        xy = np.column_stack([gx.ravel(), gy.ravel()])
        resting = self.resting_orientations(transforms, probs)
        if not resting:
            return SolveReply("", False, failing_constraint="support",
                              reason="no resting face holds the centre of mass with margin")
        # The deadline bounds the search beyond the first resting face and the first free
        # candidate, never those: under a live load (2 cores shared with rendering and
        # perception) the clouds alone took most of 2 s, and a solver out of time before it
        # looked at any place answered "no free stable pose" for a table with room on it.
        for n_face, (prob, r_stable) in enumerate(resting[:2]):
            for yaw in np.arange(0.0, 360.0, 45.0):
                if n_face > 0 and clock() > deadline:
                    break
                rot = _rot(UP, yaw) @ r_stable
                o_rel = (self.obj - self.pivot) @ rot.T
                z = top_z - o_rel[:, 2].min() + (1 + cfg.gap_voxels) * vox
                trans = np.column_stack([xy, np.full(len(xy), z)])
                self.evaluated += len(trans)
                # support: the footprint lies on the seen table top, edge_margin inside its edges
                foot = o_rel[o_rel[:, 2] < o_rel[:, 2].min() + 0.01, :2]
                foot = foot[_fps(np.c_[foot, np.zeros(len(foot))], 24)]
                pts = (foot[None] + xy[:, None]).reshape(-1, 2)
                inset = -(pts @ edges[:, :2].T + edges[:, 2]).max(axis=1)
                inset = inset.reshape(len(xy), -1).min(axis=1)
                supported = inset > shrink
                failures["support"] += int((~supported).sum())
                checked["support"] += len(supported)
                cand = np.nonzero(supported)[0]
                checked["no_overlap"] += len(cand)
                o_idx = np.rint(o_rel / vox).astype(np.int64)
                # A place whose object touches the grid's cells is tried again up to
                # DROP_VOXELS higher: a flat base meets the top's highest points (its plane
                # inliers scatter a voxel above top_z) and the grid's rounding. Replayed live
                # set-downs found no free place for 1 of 3 mugs standing on their base and
                # stood them on their rim instead.
                for extra in range(DROP_VOXELS + 1):
                    if len(cand) == 0:
                        break
                    lifted = trans[cand] + [0.0, 0.0, extra * vox]
                    hits = self.grid.hits_offsets(o_idx, self.grid.index(lifted))
                    for j, t in zip(cand[~hits], lifted[~hits]):
                        t = self.grid.position(self.grid.index(t[None])[0])
                        dist = float(np.linalg.norm(t[:2] - self.pivot[:2]))
                        good.append((float(prob) - 0.1 * dist + min(float(inset[j]), 0.1), rot, t,
                                     float(inset[j]), n_face))
                    cand = cand[hits]
                failures["no_overlap"] += len(cand)
        # the resting faces in their order of preference (a mug standing on its base first),
        # then the best placements of each
        good.sort(key=lambda g: (-g[4], g[0]), reverse=True)
        out = []
        for n_checked, (score, rot, trans, inset_m, _face) in enumerate(good):
            late = clock() > deadline and (out or n_checked >= MIN_CHECKS_PAST_DEADLINE)
            if len(out) >= n_out or late:
                break
            checked["reach"] += 1
            if self.out_of_reach(rot, [trans, trans + UP * 0.1]):
                failures["reach"] += 1
                continue
            clear = self.fcl.clearance_at(rot, trans)
            if clear <= 0:
                failures["no_overlap"] += 1
                continue
            low = float(((self.obj - self.pivot) @ rot.T + trans)[:, 2].min())
            margins = {"above": low - height, "no_overlap": clear, "lift_clear": lift_margin,
                       "support": inset_m}
            approach = [self._frame_pose(eye, self.pivot + w) for w in lift_path]
            approach.append(self._frame_pose(rot, trans + UP * 0.1))
            out.append(PoseCandidate(self._frame_pose(rot, trans), score,
                                     tuple(sorted(margins.items())), tuple(approach)))
        if out:
            return SolveReply("", True, tuple(out), evaluated=self.evaluated,
                              reason="" if lift_margin > 0 else "lift path touches obstacles")
        worst = _worst(failures, checked, "support")
        return SolveReply("", False, failing_constraint=worst, evaluated=self.evaluated,
                          reason="no free stable pose on the table; failures: "
                          + ", ".join(f"{k}={v}" for k, v in failures.most_common()))

"""`hang bench hanging`: solve, place and let physics judge, in randomised SAPIEN scenes.

Per trial: build a random hook scene (mug sizes and handle shapes, hook kinds and heights, mug
start on the table or the floor), render 3 views (two of the hook, one of the mug), build the
clouds from those views and the masks, solve, place the mug at the best candidate, wait 3 s of
simulated time and judge with the simulation's ground truth. On failure the next candidate is
tried (up to ``tries``), as the agent's verify-and-retry loop would. As the agent's goals do,
a fourth view, of the mug from the far side, is taken when the part is not seen or when no
pose fits the first three (a handle seen in part from one side may be seen whole from the
other); ``views`` and ``solves`` say so per trial.

Success (hang) = at rest, off the floor, touching the hook AND hooked (a hook segment passes
through the handle opening). "At rest" is bounded sway (< 1.5 cm from the mean over the last
0.5 s) with no net descent (< 5 mm): the simulation has almost no damping, and even the mugs
its own scene generator hangs keep swaying by 5-15 mm per 0.5 s after 6 s; ``still`` (sway
< 2 mm) is reported next to it. "supported" (off the floor and touching the hook, at rest, but
not hooked) is reported separately: a mug on a hook's tip is supported but not hanging.

Stand-ins, stated in the output: ``mask_source="gt"`` takes object and handle masks from the
simulation's GroundTruthFrame (until the perceived MugSuppByHook part is wired in), and the
mug's current pose estimate is the simulator's pose of the mug (``pose_source="sim"``: where
the agent's gripper last put it). Neither reaches the solver's constraints: it sees only the
depth clouds cut out by the masks. ``mask_source="gt_seed"`` degrades the handle to what the
learned part head gives on standing mugs (a patch of a fifth of it plus as many wall pixels:
``seed_patch``), and the solver trims and grows it as the service does.
``mask_source="perceived"`` takes every mask from the perception core (``Perception.see_all``)
with the newest model under ``model_root`` (it must know the part: run the demo or the part
learning first); only the choice of which perceived objects are the goal's mug and hook reads
the ground truth (``perceived_masks``), as the demo's experimenter picks the goal arguments.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import replace

import numpy as np

from hanging.pixels import mask_pixels
from hanging.schema import Action, MaskSet, ObjectMask, SolveRequest
from hanging.standing import standing
from services.pose_solver.config import PoseSolverConfig
from services.pose_solver.core import PoseSolver, solve
from services.pose_solver.geometry import GeometryError, clouds_from_views


SEED_SHARE = 0.2  # gt_seed: share of the handle's pixels kept (demo part IoU off hook 0.1-0.65)


def seed_patch(handle: np.ndarray, mug: np.ndarray, rng: np.random.Generator,
               share: float = SEED_SHARE) -> np.ndarray:
    """A part mask as perception gives it on standing mugs: a patch of ``share`` of the
    handle's pixels around a random one of them, and as many pixels of the mug's body next
    to it (precision 0.5, IoU about share / (1 + share))."""
    hv, hu = mask_pixels(handle)
    k = int(rng.integers(len(hv)))
    n = max(1, int(round(share * len(hv))))
    out = np.zeros_like(handle)
    for vs, us in ((hv, hu), mask_pixels(mug & ~handle)):
        if len(vs):
            near = np.argsort((vs - hv[k]) ** 2 + (us - hu[k]) ** 2)[:n]
            out[vs[near], us[near]] = True
    return out


def gt_masks(gt, part_class: str, rng: np.random.Generator | None = None) -> MaskSet:
    """Object masks (and the handle as the part) from the simulation's ground truth; with
    ``rng``, the part is degraded to a ``seed_patch``."""
    objs = []
    for i, (oid, cls) in enumerate(zip(gt.object_ids, gt.object_classes), start=1):
        m = gt.instance == i
        if not m.any():
            continue
        objs.append(ObjectMask(oid, cls, m))
        if cls == "Mug":
            part = m & (gt.part > 0)
            if part.any():
                objs.append(ObjectMask(oid, part_class, part if rng is None else
                                       seed_patch(part, m, rng)))
    return MaskSet(gt.frame_id, gt.stamp, tuple(objs))


def perceived_masks(perception, frame, gt, targets: tuple[str, ...], part_class: str) -> MaskSet:
    """What the perception service segments in ``frame`` (its network and part head), with
    the goal's arguments named: each target is the perceived object that covers most of the
    simulation object (the experimenter's choice of goal arguments, as the demo picks the
    mug and the hook it sees). The masks themselves are perception's; other objects keep
    their perceived ids (prefixed ``p_``) and become obstacles."""
    from hanging.ids import part_id, whole_of

    seen = perception.see_all(frame)
    wholes = [m for m in seen.objects if m.class_name != part_class]
    names = {}
    for sim_id in targets:
        truth = gt.instance == gt.object_ids.index(sim_id) + 1
        best = max(wholes, key=lambda m: np.count_nonzero(m.mask & truth), default=None)
        if best is not None and np.count_nonzero(best.mask & truth) and best.object_id not in names:
            names[best.object_id] = sim_id
    objs = []
    for m in seen.objects:
        whole = whole_of(m.object_id, part_class) if m.class_name == part_class else None
        if whole is not None:
            oid = part_id(names[whole], part_class) if whole in names else f"p_{m.object_id}"
        else:
            oid = names.get(m.object_id, f"p_{m.object_id}")
        objs.append(ObjectMask(oid, m.class_name, m.mask))
    return MaskSet(seen.frame_id, seen.stamp, tuple(objs))


def perceive(world, targets_and_eyes, part_class: str, rng: np.random.Generator | None = None,
             perception=None, names: tuple[str, ...] = ()):
    """Render each view; masks from ground truth (degraded by ``rng``) or, with
    ``perception``, from the perception core (``names``: the goal's simulation objects)."""
    from services.sim import poses

    frames, masks = [], []
    for eye, target in targets_and_eyes:
        world.apply(Action("cam", "move_camera", pose=poses.look_at(eye, target)))
        frame, gt = world.render("head_cam")
        frames.append(frame)
        masks.append(gt_masks(gt, part_class, rng) if perception is None else
                     perceived_masks(perception, frame, gt, names, part_class))
    return frames, masks


def _hook_views(hook_pos: np.ndarray, mug_pos: np.ndarray):
    # hooks stick out of the wall along -x (towards the robot); look from the front-left,
    # the front-right and at the mug
    return [
        (hook_pos + [-0.42, 0.22, 0.18], hook_pos + [-0.06, 0.0, 0.0]),
        (hook_pos + [-0.42, -0.22, 0.05], hook_pos + [-0.06, 0.0, 0.0]),
        (mug_pos + [-0.35, 0.0, 0.35], mug_pos),
    ]


def _motion(world, mug: str, seconds: float = 0.5, samples: int = 10) -> dict:
    """Sway and descent of the mug's frame origin over a short window."""
    pts = []
    for _ in range(samples):
        world.settle(seconds / samples)
        pts.append(world.object_pose(mug).position)
    pts = np.asarray(pts)
    sway = float(np.linalg.norm(pts - pts.mean(0), axis=1).max())
    descent = float(pts[0, 2] - pts[-1, 2])
    return {"sway_m": round(sway, 4), "descent_m": round(descent, 4),
            # the simulation has almost no damping: even its own hang_pose mugs sway by
            # several mm for many seconds, so "at rest" is bounded sway with no net descent
            "rest": sway < 0.015 and descent < 0.005, "still": sway < 0.002}


def hang_outcome(world, mug: str, hook: str) -> dict:
    world.settle(2.5)
    motion = _motion(world, mug)
    rest = motion["rest"]
    touching = frozenset((mug, hook)) in world.true_contacts()
    floor = world.is_on_floor(mug)
    hooked = world.is_hooked(mug, hook)
    return {**motion, "touching": touching, "on_floor": floor, "hooked": hooked,
            "success": rest and touching and not floor and hooked,
            "supported": rest and touching and not floor}


def _pick_scene(seed: int, goal: str):
    from services.sim.scene import random_scene

    rng = np.random.default_rng(seed + 7919)
    hooks = int(rng.integers(1, 4))
    if goal == "hang":
        scene = random_scene(seed, hooks=hooks, hanging=int(rng.integers(0, hooks)), on_table=1,
                             on_floor=1)
    else:
        scene = random_scene(seed, hooks=hooks, hanging=1, on_table=1, on_floor=0)
    return scene, rng


def hang_trial(seed: int, mode: str, cfg: PoseSolverConfig, tries: int = 3,
               mask_source: str = "gt", model=None) -> dict:
    from services.sim.core import SimWorld

    scene, rng = _pick_scene(seed, "hang")
    world = SimWorld(scene, render=True)
    world.settle(0.3)
    mugs = [o.id for o in scene.objects if o.cls == "Mug"]
    hooks = [o.id for o in scene.objects if o.cls == "Hook"]
    busy = {h for h in hooks for m in mugs if world.is_hooked(m, h)}
    free_hooks = [h for h in hooks if h not in busy]
    free_mugs = [m for m in mugs if not any(world.is_hooked(m, h) for h in hooks)]
    hook = free_hooks[int(rng.integers(len(free_hooks)))]
    mug = free_mugs[int(rng.integers(len(free_mugs)))]
    hook_kind = scene.object(hook).geometry.params.get("kind", "")
    start = world.object_pose(mug)
    views = _hook_views(np.asarray(world.object_pose(hook).position), np.asarray(start.position))
    degrade = np.random.default_rng(seed + 7) if mask_source == "gt_seed" else None
    # the service trims and grows a perceived part (core.py); exact parts are used as they are
    shape = dict(trim_part=cfg.trim_part_on_body, grow_part=cfg.grow_part_to_protrusion) \
        if mask_source != "gt" else {}
    look = dict(perception=_perception(model, world.robot_description()), names=(mug, hook)) if model is not None else {}
    frames, masks = perceive(world, views, cfg.part_class, degrade, **look)
    out = {"seed": seed, "mode": mode, "mug": mug, "hook": hook, "hook_kind": hook_kind,
           "mug_start": "floor" if start.position[2] < 0.1 else "table"}
    m = np.asarray(start.position)
    other_side = [(m + [0.35, 0.0, 0.35], m)]  # the mug from the far side (active perception)
    clouds = lambda: clouds_from_views(frames, masks, mug, hook, voxel_m=cfg.voxel_m,  # noqa: E731
                                       part_class=cfg.part_class, need_part=mode == "part", **shape)
    looked_again = False
    try:
        try:
            scene_clouds = clouds()
        except GeometryError as exc:
            if exc.problem not in ("part_not_found", "body_not_fitted"):
                raise
            # the handle faces away: look at the mug from the other side too
            more = perceive(world, other_side, cfg.part_class, degrade, **look)
            frames, masks, looked_again = frames + more[0], masks + more[1], True
            scene_clouds = clouds()
    except GeometryError as exc:
        return {**out, "views": len(frames), "ok": False, "error": str(exc), "success": False,
                "first_success": False, "solve_s": 0.0, "evaluated": 0, "tries": 0}
    reply = _solve(scene_clouds, start, mode, cfg)
    solves = [reply.solve_s]
    if not reply.ok and not looked_again:
        # no pose fits what was seen: the agent then looks from another side and solves again
        # (goals.py), as a part seen in part from one side may be seen whole from the other
        more = perceive(world, other_side, cfg.part_class, degrade, **look)
        frames, masks = frames + more[0], masks + more[1]
        try:
            reply = _solve(clouds(), start, mode, cfg)
            solves.append(reply.solve_s)
        except GeometryError:
            pass  # keep the first reply
    # solve_s: the last request's (each request is timed on its own)
    out.update(views=len(frames), ok=reply.ok, solve_s=solves[-1], solves=len(solves),
               evaluated=reply.evaluated,
               candidates=len(reply.candidates), failing=reply.failing_constraint,
               reason=reply.reason[:200])
    results = []
    for cand in reply.candidates[:tries]:
        r = world.apply(Action("place", "place", object_id=mug, pose=cand.pose))
        if not r.ok:
            results.append({"placed": False, "reason": r.reason, "success": False,
                            "supported": False})
            continue
        results.append({"placed": True, **hang_outcome(world, mug, hook)})
        if results[-1]["success"]:
            break
        world.apply(Action("back", "place", object_id=mug, pose=start, params=(("settle", 0.5),)))
    out.update(tries=len(results), outcomes=results,
               first_success=bool(results and results[0]["success"]),
               first_supported=bool(results and results[0]["supported"]),
               success=any(r["success"] for r in results))
    return out


def _solve(clouds, start, mode: str, cfg: PoseSolverConfig):
    return solve(object_points=clouds.object_points, part_points=clouds.part_points,
                 supporter_points=clouds.supporter_points, obstacles=clouds.obstacles,
                 object_pose=start, goal="hang", mode=mode, config=cfg)


def _perception(model, robot):
    """A fresh perception core (no tracks carried between trials) that knows ``robot``'s
    gripper; each view is one look, so a track is confirmed at its first sight."""
    from services.perception.config import PerceptionConfig
    from services.perception.core import Perception

    return Perception(model, PerceptionConfig(track_min_hits=1), robot)


def set_down_trial(seed: int, cfg: PoseSolverConfig, tries: int = 3, mask_source: str = "gt",
                   model=None) -> dict:
    """Take a hanging mug off its hook along the solved lift path and set it on the table,
    from the masks ``mask_source`` gives (with ``model``, perception's), with the clouds the
    service makes for a set-down (``PoseSolver.handle``)."""
    from services.sim.core import SimWorld

    scene, rng = _pick_scene(seed, "set_down")
    world = SimWorld(scene, render=True)
    world.settle(0.5)
    mugs = [o.id for o in scene.objects if o.cls == "Mug"]
    hooks = [o.id for o in scene.objects if o.cls == "Hook"]
    pairs = [(m, h) for m in mugs for h in hooks if world.is_hooked(m, h)]
    out = {"seed": seed, "mode": "part", "goal": "set_down"}
    if not pairs:
        return {**out, "ok": False, "error": "no mug hangs in this scene", "success": False,
                "first_success": False, "solve_s": 0.0, "evaluated": 0, "skipped": True}
    # the hanging mug nearest the robot (a bench of the solver, not of the scene's layout),
    # and the solver is told the robot's reach, as live
    robot = world.robot_description()
    mug, hook = min(pairs, key=lambda p: float(np.linalg.norm(
        np.subtract(world.object_pose(p[0]).position, robot.base))))
    table = next(o.id for o in scene.objects if o.cls == "Table")
    start = world.object_pose(mug)
    hook_pos = np.asarray(world.object_pose(hook).position)
    table_pos = np.asarray(world.object_pose(table).position) + [0, 0, 0.72]
    views = _hook_views(hook_pos, np.asarray(start.position))[:2] + [
        (table_pos + [-0.45, 0.0, 0.45], table_pos)]
    degrade = np.random.default_rng(seed + 7) if mask_source == "gt_seed" else None
    look = dict(perception=_perception(model, robot), names=(mug, table)) \
        if model is not None else {}
    frames, masks = perceive(world, views, cfg.part_class, degrade, **look)
    out.update(mug=mug, hook=hook, hook_kind=scene.object(hook).geometry.params.get("kind", ""))
    solver = PoseSolver(cfg)
    solver.robot = robot
    reply = solver.handle(SolveRequest(f"set_down_{seed}", "set_down", mug, table, "part",
                                       tuple(frames), tuple(masks), time_limit_s=cfg.time_limit_s,
                                       object_pose=start))
    if reply.failing_constraint == "input":  # the clouds could not be made (no part seen, ...)
        return {**out, "ok": False, "error": reply.reason, "success": False,
                "first_success": False, "solve_s": 0.0, "evaluated": 0}
    out.update(ok=reply.ok, solve_s=reply.solve_s, evaluated=reply.evaluated,
               candidates=len(reply.candidates), failing=reply.failing_constraint,
               reason=reply.reason[:200])
    results = []
    for cand in reply.candidates[:tries]:
        # follow the lift path with the gripper (the mug held kinematically), then place
        picked = world.apply(Action("pick", "pick", object_id=mug))
        path_ok, refused = picked.ok, picked.reason
        for wp in cand.approach if path_ok else ():
            moved = world.apply(Action("carry", "carry", pose=wp, params=(("speed", 0.3),)))
            if not moved.ok:
                path_ok, refused = False, moved.reason
                break
            for _ in range(3000):
                if not world.busy:
                    break
                world.step(10)
        # did the lift path alone take the handle off the hook? (if the gripper could not
        # follow it - out of reach - the mug is placed directly, a teleport as in `hang`, and
        # the trial is no success: the robot did not take it off)
        freed = not world.is_hooked(mug, hook) if path_ok else None
        r = world.apply(Action("place", "place", object_id=mug, pose=cand.pose))
        if not r.ok:
            results.append({"placed": False, "reason": r.reason, "success": False})
            continue
        world.settle(2.5)
        motion = _motion(world, mug)
        rest = motion["rest"]
        on_table = frozenset((mug, table)) in world.true_contacts()
        hooked = world.is_hooked(mug, hook)
        results.append({"placed": True, "path_followed": path_ok, "freed_by_path": freed,
                        "path_refused": "" if path_ok else refused[:120], **motion,
                        "on_table": on_table, "hooked": hooked,
                        **standing(world.object_pose(mug).orientation),
                        "on_floor": world.is_on_floor(mug),
                        "success": rest and on_table and not hooked and path_ok})
        if results[-1]["success"]:
            break
        world.apply(Action("back", "place", object_id=mug, pose=start, params=(("settle", 0.5),)))
    out.update(tries=len(results), outcomes=results,
               first_success=bool(results and results[0]["success"]),
               success=any(r["success"] for r in results))
    return out


def _model(root: str, part_class: str):
    import torch

    from services.perception.model_store import load_latest

    torch.set_num_threads(2)
    model, manifest, _ = load_latest(root)
    if part_class not in model.classes:
        raise ValueError(f"mask_source 'perceived': the newest model under {root} (v{manifest.version}) "
                         f"does not know {part_class!r}; run the part learning first (hang demo)")
    return model, {"model_root": str(root), "model_version": manifest.version}


def _summary(trials: list[dict]) -> dict:
    solve_s = [t["solve_s"] for t in trials if t.get("solve_s")]
    n = len(trials)
    return {
        "trials": n,
        "success_rate": sum(t["success"] for t in trials) / n if n else 0.0,
        "first_candidate_success_rate": sum(t["first_success"] for t in trials) / n if n else 0.0,
        "first_candidate_supported_not_hooked": sum(
            bool(t.get("first_supported")) and not t["first_success"] for t in trials),
        "no_solution": sum(not t.get("ok", False) for t in trials),
        "solve_s_median": float(np.median(solve_s)) if solve_s else None,
        "solve_s_p90": float(np.percentile(solve_s, 90)) if solve_s else None,
        "candidates_evaluated_median":
            float(np.median([t["evaluated"] for t in trials])) if n else 0,
        **_standing(trials),
    }


def _standing(trials: list[dict]) -> dict:
    """Set-down trials: of the mugs set down with success, how many stand (base or rim down)."""
    done = [next(o for o in t["outcomes"] if o["success"]) for t in trials
            if t.get("goal") == "set_down" and t["success"]]
    if not done:
        return {}
    return {"set_down_upright": sum(o["upright"] for o in done),
            "set_down_upside_down": sum(o["upside_down"] for o in done),
            "set_down_on_side": sum(not (o["upright"] or o["upside_down"]) for o in done),
            "set_down_tilt_deg": [o["tilt_deg"] for o in done]}


def run(out_path: str, trials: int = 50, mask_source: str = "gt", modes=("part", "whole"),
        set_down_trials: int | None = None, tries: int = 3, seed0: int = 1000,
        model_root: str = "var/models", **config) -> dict:
    """Run the hanging benchmark and write the JSON report to ``out_path`` (atomically)."""
    if mask_source not in ("gt", "gt_seed", "perceived"):
        raise ValueError(f"mask_source {mask_source!r}: 'gt' (ground-truth stand-in), 'gt_seed' "
                         "(its part degraded to a patch, as perception gives it) or 'perceived' "
                         "(the newest model under model_root, which must know the part)")
    from services.sim.core import SimWorld
    from services.sim.scene import random_scene

    if isinstance(modes, str):  # from the command line: "part" or "part,whole"
        modes = tuple(m.strip() for m in modes.split(",") if m.strip())
    cfg = replace(PoseSolverConfig(), **config)
    model, model_info = _model(model_root, cfg.part_class) if mask_source == "perceived" else (None, {})
    started = time.time()
    # Keep one rendering world alive for the whole run: with none alive, SAPIEN rebuilds its
    # render context for each new world and the first picture costs 8-12 s instead of 0.03 s.
    keeper = SimWorld(random_scene(0, hooks=1, hanging=0, on_table=0, on_floor=0), render=True)
    keeper.render()
    per_mode, all_trials = {}, []
    for mode in modes:
        rows = [hang_trial(seed0 + i, mode, cfg, tries, mask_source, model) for i in range(trials)]
        per_mode[mode] = _summary(rows)
        all_trials += rows
    n_down = trials // 5 if set_down_trials is None else set_down_trials
    down = [set_down_trial(seed0 + 500 + i, cfg, tries, mask_source, model) for i in range(n_down)]
    down_ran = [t for t in down if not t.get("skipped")]
    first = [t["outcomes"][0] for t in down_ran if t.get("outcomes")]
    report = {
        "bench": "hanging",
        "mask_source": mask_source,
        "pose_source": "sim",
        **model_info,
        "success": "at rest, off the floor, touching the hook and hooked (sim ground truth)",
        "tries_per_trial": tries,
        "config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
        "modes": per_mode,
        "set_down": {**(_summary(down_ran) if down_ran else {"trials": 0}),
                     "lift_path_followed": sum(bool(o.get("path_followed")) for o in first),
                     "freed_by_lift_path": sum(bool(o.get("freed_by_path")) for o in first)},
        "wall_s": time.time() - started,
        "trials": all_trials + down,
    }
    del keeper
    folder = os.path.dirname(os.path.abspath(out_path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, suffix=".json.tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(report, f, indent=1, default=str)
    os.replace(tmp, out_path)
    return report

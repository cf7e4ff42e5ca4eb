"""`hang bench soak --minutes N --out soak.json`: run the whole loop for N minutes and watch it.

Every service runs under the real supervisor on a loopback router, in a var/ of its own (the
whole-object model of ``model_root`` copied in, as the demo does). The soak drives the loop the
way a user would: a ``learn_support`` goal for the whole run (curiosity: contact and movement
queries every iteration; the concept is created, exemplars collected, the part network
retrained, the new model hot-swapped into perception), a ``look`` goal every few seconds at a
hook the agent believes holds a mug (the reasoner grounds it and sends ``look_at`` to the
simulation), and its own ``look_at`` actions to the simulation in between. It reports, after
a warm-up:

- memory: each service's resident set (from /proc, by the pid in its status) over the first
  and the last ``window_s`` after warm-up (medians), and the growth in %;
- triples: batches seen vs sequence gaps per publisher (lost), plus samples refused by any
  service's full FIFO queue (``dropped``, also lost);
- actions and goals: sent vs answered (an action reply with the same id, ok or refused), goals
  accepted vs given a final status;
- frames skipped by latest-only readers (by design: a slow reader gets the newest frame);
- latency drift: per-iteration milliseconds (reasoner, perception stages) and the loop rate,
  medians over the first and last thirds of the measured time;
- state sizes, first vs last third: the reasoner's objects, the exemplar store.

Memory right after a retraining is the allocator's high-water mark of that training, which
grows with the exemplars trained on (capped per concept); ``train=False`` soaks without it.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

from hanging import keys
from hanging.bus import BusConfig, RequestError, Runtime, open_session
from hanging.files import write_json_atomic
from hanging.schema import (Action, ActionResult, BeliefState, Goal, GoalStatus, MaskSet,
                            ServiceStatus, TripleBatch)
from hanging.testing import free_port

ROOT = Path(__file__).resolve().parents[1]
LATENCY_COUNTERS = ("ms_iteration", "ms_total", "ms_network")
SIZE_COUNTERS = ("objects", "exemplars")  # state a service keeps: must level off, not grow
FINAL_GOAL_STATES = ("succeeded", "failed")


def _rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _base_model(model_root: Path) -> Path:
    """The newest whole-object model (no learned part classes) under ``model_root``."""
    from services.perception.model_store import ModelStoreError, load_latest
    try:
        _m, manifest, _ = load_latest(model_root)
    except ModelStoreError as exc:
        raise RuntimeError(f"soak needs a trained model: {exc} (run `hang train perception`)") from None
    if any("SuppBy" in c for c in manifest.classes):
        raise RuntimeError(f"{model_root}: newest model v{manifest.version} already has learned "
                           "parts; point model_root at a whole-object model")
    return model_root / f"seg-v{manifest.version:04d}"


def _scene_targets(scene: Path) -> list[str]:
    """Objects the soak's own look_at actions aim at (the load generator may use sim ids)."""
    objects = json.loads(scene.read_text())["objects"]
    return [o["id"] for o in objects if o.get("class") in ("Mug", "Hook")]


class Watch:
    """What the soak sees on the bus (callbacks run on the runtime's worker threads)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.statuses: dict[str, ServiceStatus] = {}
        self.batches = 0
        self.batch_times: list[float] = []
        self.lost_triples = 0
        self.last_seq: dict[str, int] = {}
        self.goal_final: dict[str, str] = {}
        self.perceived: dict[str, str] = {}  # perceived object id -> class
        self.holding_hooks: dict[str, float] = {}  # hook believed to support a mug -> when

    def on_status(self, st: ServiceStatus, _env) -> None:
        with self.lock:
            self.statuses[f"{st.service}/{st.instance}"] = st

    def on_batch(self, _b: TripleBatch, env) -> None:
        with self.lock:
            prev = self.last_seq.get(env.source)
            if prev is not None and env.seq > prev + 1:
                self.lost_triples += env.seq - prev - 1
            self.last_seq[env.source] = env.seq
            self.batches += 1
            self.batch_times.append(time.monotonic())

    def on_goal_status(self, st: GoalStatus, _env) -> None:
        if st.state in FINAL_GOAL_STATES:
            with self.lock:
                self.goal_final[st.goal_id] = st.state

    def on_beliefs(self, b: BeliefState, _env) -> None:
        now = time.monotonic()
        with self.lock:
            for sit in b.situations:
                roles = dict(sit.roles)
                e, r = roles.get("Supportee", ""), roles.get("Supporter", "")
                if sit.schema == "Support" and self.perceived.get(e) == "Mug" \
                        and self.perceived.get(r) == "Hook":
                    self.holding_hooks[r] = now

    def look_targets(self, recent_s: float = 60.0) -> list[str]:
        """Hooks the agent believed lately to hold a mug (there exemplars are), else any hook."""
        now = time.monotonic()
        with self.lock:
            held = sorted(h for h, t in self.holding_hooks.items() if now - t <= recent_s)
            return held or sorted(o for o, c in self.perceived.items() if c == "Hook")

    def on_masks(self, ms: MaskSet, _env) -> None:
        with self.lock:
            for m in ms.objects:
                self.perceived[m.object_id] = m.class_name


def _window_median(series: list[tuple[float, float]], lo: float, hi: float) -> float | None:
    vals = [v for t, v in series if lo <= t <= hi]
    return statistics.median(vals) if vals else None


def run(out_path: str, minutes: float = 8.0, warmup_s: float = 120.0, window_s: float = 60.0,
        model_root: str = "var/models", scene: str = "services/sim/scenes/hook_wall.json",
        action_every_s: float = 5.0, train: bool = True, keep_logs: bool = False,
        keep_var: bool = False) -> dict:
    from services.supervisor.core import load_graph
    from services.supervisor.runner import run as run_supervisor

    if minutes <= 0 or warmup_s < 0 or window_s <= 0 or 2 * window_s > minutes * 60:
        raise ValueError("need minutes > 0, warmup_s >= 0 and 0 < 2 * window_s <= minutes * 60")
    scene_path = (ROOT / scene).resolve() if not Path(scene).is_absolute() else Path(scene)
    targets = _scene_targets(scene_path)
    base = _base_model((ROOT / model_root).resolve() if not Path(model_root).is_absolute()
                       else Path(model_root))
    tmp = Path(tempfile.mkdtemp(prefix="hang-soak-"))
    models = tmp / "var" / "models"
    models.mkdir(parents=True)
    shutil.copytree(base, models / base.name)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    graph = replace(load_graph(ROOT / "deploy" / "graph.yml"), router_listen=endpoint)
    env = {"HANGING_SIM_SCENE": str(scene_path),
           "HANGING_PERCEPTION_MODEL_ROOT": str(models),
           "HANGING_PART_LEARNING_MODEL_ROOT": str(models),
           "HANGING_PART_LEARNING_STORE_DIR": str(tmp / "var" / "exemplars"),
           "HANGING_PART_LEARNING_MIN_EXEMPLARS": "10",
           "HANGING_PART_LEARNING_FINETUNE_STEPS": "200",
           # training is part of the loop; with train=False a concept no one learns is named
           "HANGING_PART_LEARNING_TRAIN_CONCEPTS": "MugSuppByHook" if train else "NoneSoak",
           "HANGING_REASONING_GROWN_ONTOLOGY_DIR": str(tmp / "var" / "ontology"),
           "HANGING_REASONING_GOAL_JOURNAL": str(tmp / "var" / "goals" / "active.json")}
    stop, ready = threading.Event(), threading.Event()
    sup = threading.Thread(target=run_supervisor, args=(graph, stop), daemon=True,
                           kwargs=dict(extra_env=env, log_dir=tmp / "logs",
                                       on_ready=lambda _s: ready.set()))
    sup.start()
    watch = Watch()
    rss: dict[str, list[tuple[float, float]]] = {}
    pids: dict[str, set[int]] = {}
    latency: dict[str, list[tuple[float, float]]] = {}
    sizes: dict[str, list[tuple[float, float]]] = {}
    actions = {"sent": 0, "answered": 0, "ok": 0, "no_reply": 0}
    goals = {"sent": 0, "accepted": 0, "refused": 0}
    look_ids: list[str] = []
    try:
        if not ready.wait(240):
            raise RuntimeError(f"services did not come alive; logs in {tmp / 'logs'}")
        with open_session(BusConfig(connect=(endpoint,), robot=graph.robot)) as s:
            rt = Runtime(s, graph.robot, "soak")
            rt.subscribe(keys.status_pattern(graph.robot), ServiceStatus, watch.on_status)
            rt.subscribe(keys.triples(graph.robot), TripleBatch, watch.on_batch)
            rt.subscribe(keys.goal_status(graph.robot), GoalStatus, watch.on_goal_status)
            rt.subscribe(keys.masks(graph.robot), MaskSet, watch.on_masks)
            rt.subscribe(keys.beliefs(graph.robot), BeliefState, watch.on_beliefs)
            rt.request(keys.goals(graph.robot), Goal("soak_learn", "learn_support"), GoalStatus)
            t0 = time.monotonic()
            end = t0 + warmup_s + minutes * 60
            next_action, i = t0, 0
            while time.monotonic() < end:
                now = time.monotonic() - t0
                with watch.lock:
                    statuses = list(watch.statuses.items())
                hooks = watch.look_targets()
                for name, st in statuses:
                    if name.startswith("soak/"):
                        continue
                    pids.setdefault(name, set()).add(st.pid)
                    mb = _rss_mb(st.pid)
                    if mb is not None:
                        rss.setdefault(name, []).append((now, mb))
                    c = dict(st.counters)
                    for k in LATENCY_COUNTERS:
                        if k in c:
                            latency.setdefault(f"{name}.{k}", []).append((now, c[k]))
                    for k in SIZE_COUNTERS:
                        if k in c:
                            sizes.setdefault(f"{name}.{k}", []).append((now, c[k]))
                if time.monotonic() >= next_action:
                    next_action += action_every_s
                    i += 1
                    if i % 2 and hooks:  # a goal: the reasoner grounds it, sends look_at
                        goals["sent"] += 1
                        gid = f"soak_look{i}"
                        # close to a hook from a few sides, as the demo collects exemplars
                        bearing = (-30.0, 0.0, 30.0)[(i // 2) % 3]
                        try:
                            rt.request(keys.goals(graph.robot),
                                       Goal(gid, "look", (hooks[(i // 6) % len(hooks)], "0.55", "",
                                                          str(bearing))),
                                       GoalStatus, timeout_s=10)
                            goals["accepted"] += 1
                            look_ids.append(gid)
                        except RequestError:
                            goals["refused"] += 1
                    else:  # the soak's own action to the simulation
                        aid = f"soak_act{i}"
                        actions["sent"] += 1
                        try:
                            r = rt.request(keys.sim_action(graph.robot),
                                           Action(aid, "look_at", targets[i % len(targets)],
                                                  params=(("distance", 1.0),)),
                                           ActionResult, timeout_s=30)
                            actions["answered"] += int(r.action_id == aid)
                            actions["ok"] += int(r.ok)
                        except RequestError:
                            actions["no_reply"] += 1
                time.sleep(1.0)
            time.sleep(3.0)  # let the last goal statuses arrive
            with watch.lock:
                final = dict(watch.statuses)
                goal_final = dict(watch.goal_final)
                batch_times = list(watch.batch_times)
                triples = {"batches_received": watch.batches, "lost_seq_gaps": watch.lost_triples}
                perceived_ids = len(watch.perceived)
            rt.close()
    finally:
        stop.set()
        sup.join(timeout=60)
        logs = tmp / "logs"
        here = Path(out_path).resolve().parent
        if keep_logs and logs.exists():
            shutil.copytree(logs, here / "soak-logs", dirs_exist_ok=True)
        if keep_var:  # the run's models, exemplars and grown ontology, to look into
            shutil.copytree(tmp / "var", here / "soak-var", dirs_exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)

    measured_s = minutes * 60
    a_lo, a_hi = warmup_s, warmup_s + window_s
    b_lo, b_hi = warmup_s + measured_s - window_s, warmup_s + measured_s

    def growth(series):
        a, b = _window_median(series, a_lo, a_hi), _window_median(series, b_lo, b_hi)
        if a is None or b is None:
            return None
        return {"warm_mb": round(a, 1), "end_mb": round(b, 1),
                "growth_pct": round(100 * (b - a) / a, 2),
                "peak_mb": round(max(v for t, v in series if t >= warmup_s), 1)}

    third = measured_s / 3

    def drift(series, unit="_ms"):
        first = [v for t, v in series if warmup_s <= t < warmup_s + third]
        last = [v for t, v in series if t >= warmup_s + 2 * third]
        if len(first) < 3 or len(last) < 3:
            return None
        a, b = statistics.median(first), statistics.median(last)
        return {f"first_third{unit}": round(a, 2), f"last_third{unit}": round(b, 2),
                "ratio": round(b / a, 3) if a else None}

    def rate(lo, hi):
        n = sum(1 for t in batch_times if lo <= t - t0 < hi)
        return round(n / (hi - lo), 2)

    counters = {n: dict(st.counters) for n, st in final.items() if not n.startswith("soak/")}
    dropped = {n: int(c.get("dropped", 0)) for n, c in counters.items()}
    result = {
        "benchmark": "soak",
        "minutes": minutes,
        "warmup_s": warmup_s,
        "window_s": window_s,
        "train": train,
        "memory": {n: growth(v) for n, v in sorted(rss.items())},
        "restarts": {n: len(p) - 1 for n, p in sorted(pids.items())},
        "triples": {**triples, "dropped_by_fifo_queues": dropped,
                    "lost": triples["lost_seq_gaps"] + sum(dropped.values())},
        "actions": {**actions, "lost": actions["sent"] - actions["answered"]},
        "goals": {**goals, "finished": sum(1 for g in look_ids if g in goal_final),
                  "lost": sum(1 for g in look_ids if g not in goal_final),
                  "learn_support": goal_final.get("soak_learn", "active")},
        "frames_skipped_by_latest_only_readers": {n: int(c.get("skipped", 0))
                                                  for n, c in counters.items()},
        "handler_errors": {n: int(c.get("handler_errors", 0)) for n, c in counters.items()},
        "model_version_at_end": counters.get("perception/main", {}).get("model_version"),
        "exemplars_at_end": counters.get("part_learning/main", {}).get("exemplars"),
        "perceived_object_ids": perceived_ids,  # distinct track ids perception reported
        "latency_drift": {n: drift(v) for n, v in sorted(latency.items())},
        "state_sizes": {n: drift(v, "") for n, v in sorted(sizes.items())},
        "loop_rate_hz": {"first_third": rate(warmup_s, warmup_s + third),
                         "last_third": rate(warmup_s + 2 * third, warmup_s + measured_s)},
        "aims": {"memory_growth_pct_max": 5.0, "lost_triples": 0, "lost_actions": 0},
        "cpu_count": os.cpu_count(),
    }
    write_json_atomic(out_path, result)
    return result

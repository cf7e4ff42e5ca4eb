"""`hang bench soak --minutes N --out soak.json`: run the whole loop for N minutes and watch it.

Reports, per service: resident memory at warm-up and at the end (growth in %), and from the
bus: triple batches received vs sent (sequence gaps = lost), frames skipped by latest-only
readers (by design, counted), actions sent vs answered, and latency drift (the reasoner's and
perception's per-iteration milliseconds over the first and last thirds of the run).
"""

from __future__ import annotations

import os
import statistics
import threading
import time
from dataclasses import replace
from pathlib import Path

from hanging import keys
from hanging.bus import BusConfig, RequestError, Runtime, open_session
from hanging.files import write_json_atomic
from hanging.schema import Action, ActionResult, Goal, GoalStatus, ServiceStatus, TripleBatch
from hanging.testing import free_port

ROOT = Path(__file__).resolve().parents[1]


def _rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def run(out_path: str, minutes: float = 5.0, warmup_s: float = 60.0, model_root: str = "var/models",
        scene: str = "services/sim/scenes/hook_wall.json") -> dict:
    from services.supervisor.core import load_graph
    from services.supervisor.runner import run as run_supervisor

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    graph = replace(load_graph(ROOT / "deploy" / "graph.yml"), router_listen=endpoint)
    tmp = Path(out_path).resolve().parent / "soak-var"
    env = {"HANGING_SIM_SCENE": str((ROOT / scene).resolve()),
           "HANGING_PERCEPTION_MODEL_ROOT": str(Path(model_root).resolve()),
           "HANGING_PART_LEARNING_MODEL_ROOT": str(tmp / "models"),
           "HANGING_PART_LEARNING_STORE_DIR": str(tmp / "exemplars"),
           "HANGING_REASONING_GROWN_ONTOLOGY_DIR": str(tmp / "ontology")}
    stop, ready = threading.Event(), threading.Event()
    sup = threading.Thread(target=run_supervisor, args=(graph, stop), daemon=True,
                           kwargs=dict(extra_env=env, log_dir=tmp / "logs", on_ready=lambda s: ready.set()))
    sup.start()
    samples: dict[str, list[tuple[float, float]]] = {}
    latencies: dict[str, list[tuple[float, float]]] = {}
    seqs = {"received": 0, "lost": 0, "last": None}
    actions = {"sent": 0, "answered": 0}
    try:
        if not ready.wait(240):
            raise RuntimeError("services did not come alive")
        with open_session(BusConfig(connect=(endpoint,))) as s:
            rt = Runtime(s, graph.robot, "soak")
            statuses: dict[str, ServiceStatus] = {}
            rt.subscribe(keys.status_pattern(graph.robot), ServiceStatus,
                         lambda st, _e: statuses.__setitem__(st.service, st))

            def on_batch(_b: TripleBatch, env):
                last = seqs["last"]
                if last is not None and env.seq > last + 1:
                    seqs["lost"] += env.seq - last - 1
                seqs["last"] = env.seq
                seqs["received"] += 1

            rt.subscribe(keys.triples(graph.robot), TripleBatch, on_batch)
            rt.request(keys.goals(graph.robot), Goal("soak", "learn_support"), GoalStatus)
            t0 = time.monotonic()
            end = t0 + warmup_s + minutes * 60
            i = 0
            while time.monotonic() < end:
                now = time.monotonic() - t0
                for name, st in list(statuses.items()):
                    rss = _rss_mb(st.pid)
                    if rss is not None:
                        samples.setdefault(name, []).append((now, rss))
                    c = dict(st.counters)
                    for stage in ("ms_iteration", "ms_total"):
                        if stage in c:
                            latencies.setdefault(f"{name}.{stage}", []).append((now, c[stage]))
                i += 1
                try:  # an action every few seconds: none may be lost
                    actions["sent"] += 1
                    r = rt.request(keys.sim_action(graph.robot),
                                   Action(f"soak{i}", "look_at", "hook_1"), ActionResult, timeout_s=10)
                    actions["answered"] += int(r.action_id == f"soak{i}")
                except RequestError:
                    pass
                time.sleep(5.0)
            skipped = {n: dict(st.counters).get("skipped", 0) for n, st in statuses.items()}
            rt.close()
    finally:
        stop.set()
        sup.join(timeout=60)

    def growth(series):
        warm = [m for t, m in series if t >= warmup_s]
        if len(warm) < 2:
            return None
        return {"warm_mb": round(warm[0], 1), "end_mb": round(warm[-1], 1),
                "growth_pct": round(100 * (warm[-1] - warm[0]) / warm[0], 2)}

    def drift(series):
        vals = [v for t, v in series if t >= warmup_s]
        if len(vals) < 6:
            return None
        k = len(vals) // 3
        a, b = statistics.median(vals[:k]), statistics.median(vals[-k:])
        return {"first_third_ms": a, "last_third_ms": b, "ratio": round(b / a, 3) if a else None}

    result = {
        "benchmark": "soak",
        "minutes": minutes,
        "warmup_s": warmup_s,
        "memory": {n: growth(v) for n, v in samples.items()},
        "triples": {"received": seqs["received"], "lost": seqs["lost"]},
        "actions": actions,
        "frames_skipped_by_latest_only_readers": skipped,
        "latency_drift": {n: drift(v) for n, v in latencies.items()},
        "aims": {"memory_growth_pct_max": 5.0, "lost_triples": 0, "lost_actions": 0},
        "cpu_count": os.cpu_count(),
    }
    write_json_atomic(out_path, result)
    return result

"""`hang demo`: the whole story with real services over Zenoh, then a report.

    hang demo [--scene FILE] [--seed N] [--trials N] [--out DIR] [--quick] [--base-model-only]
"""

from __future__ import annotations

import argparse
import os
import shutil
import threading
import time
from dataclasses import replace
from pathlib import Path

from rich.console import Console

from hanging.bus import BusConfig, Runtime, open_session
from hanging.testing import free_port

from .observer import Observer
from .recorder import RunRecorder
from .scenario import Scenario, ScenarioConfig

ROOT = Path(__file__).resolve().parents[2]
BASE_MODELS = ROOT / "var" / "models"


def parse(argv):
    p = argparse.ArgumentParser(prog="hang demo", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default=str(ROOT / "services/sim/scenes/hook_wall.json"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trials", type=int, default=None)
    p.add_argument("--out", default="")
    p.add_argument("--quick", action="store_true", help="small and fast (CI): every phase still runs")
    p.add_argument("--base-model-only", action="store_true",
                   help="train the whole-object model the demo starts from (if there is none) and stop")
    p.add_argument("--port", type=int, default=0, help="router port (default: a free one)")
    p.add_argument("--graph", default=str(ROOT / "deploy" / "graph.yml"), help="service graph")
    p.add_argument("--host", default="", help="run only this host's services of the graph "
                   "(its 'hosts:' entry); the others run elsewhere (`hang up --host ...`)")
    return p.parse_args(argv)


def ensure_base_model(console: Console, quick: bool) -> Path:
    """The agent starts knowing whole objects only: train that model once if there is none."""
    from services.perception.model_store import ModelStoreError, load_latest
    try:
        _m, manifest, _ = load_latest(BASE_MODELS)
        if not any("SuppBy" in c for c in manifest.classes):
            return BASE_MODELS / f"seg-v{manifest.version:04d}"
    except ModelStoreError:
        pass
    from services.perception.train import TrainConfig, run_training
    console.rule("phase 0: training the whole-object segmentation network (once)")
    # Half the lift scenes; 1600 steps (the default) since steps run in bfloat16 and a new
    # world's first picture no longer costs 4-6 s: rendering 70 s + training ~400 s measured
    # (600 steps had taken 417 s in all; bench Mug / Hook IoU 0.77 / 0.64 -> 0.87 / 0.73)
    cfg = replace(TrainConfig(model_root=str(BASE_MODELS)), lift_scenes=6)
    if quick:
        # 800 steps: on a CPU without bfloat16 (session 14) the 400-step model, trained in
        # float32, took the hanging mugs to be held by the wall (MugSuppByHook 1-2 exemplars
        # against 96-109 by the wall in two quick demos; with 800 steps: 44 by hooks, 1 by it)
        cfg = replace(cfg, train_scenes=12, lift_scenes=3, val_scenes=3, views_per_scene=6, steps=800)
    manifest = run_training(cfg, console)
    return BASE_MODELS / f"seg-v{manifest.version:04d}"


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    from hanging.cli_args import setup_logging
    setup_logging("WARNING")  # the supervisor's restarts and recoveries show up
    console = Console()
    say = lambda text: console.print(f"[dim]{time.strftime('%H:%M:%S')}[/] {text}")  # noqa: E731
    if args.base_model_only:
        console.print(f"base model: {ensure_base_model(console, args.quick)}")
        return 0
    out = Path(args.out or ROOT / "runs" / time.strftime("%Y%m%d-%H%M%S"))
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    timings = {}
    base = ensure_base_model(console, args.quick)
    timings["base_model"] = round(time.monotonic() - t_start, 1)
    # Each run works in its own var/: its models (the base copied in), exemplars, ontology.
    var = out / "var"
    models = var / "models"
    models.mkdir(parents=True, exist_ok=True)
    if not (models / base.name).exists():
        shutil.copytree(base, models / base.name)
    # The scenario collects up to min_ex exemplars; part learning trains from a few and again
    # each time the count doubles. Only load-bearing contacts make exemplars (part_learning/
    # labels.py): with the quick base model a fresh clone collected 4 in six minutes.
    # The full demo trains on what the survey collected (trained from 8, the head learnt 8-10
    # exemplars of the 24-67 the run went on to collect), and once more when the mugs the agent
    # hangs itself have doubled the situations (part_learning config
    # ``retrain_situation_growth``).
    min_ex = 6 if args.quick else 24
    train_from = 3 if args.quick else min_ex
    env = {
        "HANGING_SIM_SCENE": str(Path(args.scene).resolve()),
        "HANGING_PERCEPTION_MODEL_ROOT": str(models),
        "HANGING_PART_LEARNING_MODEL_ROOT": str(models),
        "HANGING_PART_LEARNING_STORE_DIR": str(var / "exemplars"),
        "HANGING_PART_LEARNING_MIN_EXEMPLARS": str(train_from),
        # views of three mugs on hooks at least (part_learning config says why); the quick
        # demo trains on whatever few it gets
        "HANGING_PART_LEARNING_MIN_SITUATIONS": "1" if args.quick else "3",
        # ... and from four camera views: 24 exemplars can come from one look (part_learning
        # config ``min_views``)
        "HANGING_PART_LEARNING_MIN_VIEWS": "1" if args.quick else "4",
        # a run whose collection stalled one short of 24 (23 exemplars) never trained: train
        # on what there is once nothing new has come for 60 s (at least 12). With 20 s, two
        # runs trained on the first 12, 26 s after the start, while the camera was on its
        # way to the next view (before: 24-30 in the first 10 s)
        "HANGING_PART_LEARNING_QUIET_S": "60",
        "HANGING_PART_LEARNING_TRAIN_CONCEPTS": "MugSuppByHook",  # the paper's concept
        # 0.2 s a step on an idle machine, 0.22-0.29 s beside the running services on the
        # training's one thread (part_learning README)
        "HANGING_PART_LEARNING_FINETUNE_STEPS": "300" if args.quick else "400",
        # Not again by count: retraining each time the count doubled took the loop from ~9
        # to 3.8 Hz in the trials (session 9, training on two threads then) and learnt from
        # views of carried mugs, since left out. Again by situations (full demo only): the
        # training's one thread beside the trials, full191-193: trials 12.95-13.57 Hz
        # against 13.15 in full190 the same hour, which did not retrain.
        "HANGING_PART_LEARNING_RETRAIN_GROWTH": "1000",
        "HANGING_PART_LEARNING_RETRAIN_SITUATION_GROWTH": "0" if args.quick else "2",
        "HANGING_REASONING_GROWN_ONTOLOGY_DIR": str(var / "ontology"),
        "HANGING_REASONING_GOAL_JOURNAL": str(var / "goals" / "active.json"),
    }
    from services.supervisor.core import load_graph
    from services.supervisor.runner import run as run_supervisor
    from services.supervisor.runner import wait_alive
    full_graph = load_graph(args.graph)
    if args.host:  # this host's part of the graph, on the router address the graph gives it
        graph = full_graph.for_host(args.host)
        endpoint = graph.router_listen
    else:
        endpoint = f"tcp/127.0.0.1:{args.port or free_port()}"
        graph = replace(full_graph, router_listen=endpoint)
    stop, ready = threading.Event(), threading.Event()
    sup = threading.Thread(target=run_supervisor, args=(graph, stop),
                           kwargs=dict(extra_env=env, log_dir=out / "logs",
                                       on_ready=lambda _s: ready.set()), daemon=True)
    console.rule("starting the services (logs in %s)" % (out / "logs"))
    sup.start()
    result = {}
    recorder = None
    try:
        if not ready.wait(180):
            console.print("[red]services did not all come alive; see the logs[/]")
            return 1
        bus = BusConfig(connect=(endpoint,), robot=graph.robot)
        if args.host:
            bus = replace(bus, mode="client", listen=())
        with open_session(bus) as session:
            missing = wait_alive(session, graph.robot, full_graph.children(), 180)
            if missing:  # on other hosts: only this host's services are ours to wait for
                console.print(f"[red]services not alive: {', '.join(missing)}[/]")
                return 1
            timings["services_up"] = round(time.monotonic() - t_start, 1)
            rt = Runtime(session, graph.robot, "demo")
            recorder = RunRecorder(out / "recording.rrd")
            obs = Observer(rt, recorder=recorder)
            obs.on_change = lambda c: console.print(
                f"  [cyan]belief[/] {c.change}{c.schema} {c.situation} (iteration {c.iteration})")
            obs.start()
            # The full demo's 400 training steps have run up to 1.1 s each beside the services
            # (two threads; one now: ~0.25 s): 10 minutes. The quick demo's 300 keep the limit
            # that fault tests rely on.
            cfg = ScenarioConfig(min_exemplars=min_ex, trials=args.trials or (3 if args.quick else 5),
                                 seed=args.seed, train_timeout_s=420.0 if args.quick else 600.0,
                                 survey_s=10.0 if args.quick else 20.0)
            sc = Scenario(rt, obs, cfg, say)
            result = run_story(sc, console)
            result["timings"] = {**timings, **sc.timings,
                                 "total": round(time.monotonic() - t_start, 1)}
            rt.close()  # stop observing before the report reads what was seen
            from .report import write_report
            with obs.cond:
                write_report(out, sc, obs, result, console)
    finally:
        if recorder is not None:  # a run cut short keeps its recording, readable
            recorder.close()
        stop.set()
        sup.join(timeout=30)
    console.print(f"report: {out / 'report.html'}")
    return 0 if result.get("completed") else 1


def run_story(sc: Scenario, console: Console) -> dict:
    phases, spans = {}, {}  # spans: phase -> (start, end), monotonic (the loop rate per phase)
    for name, fn in (("observe", sc.observe), ("concept", sc.concept), ("collect", sc.collect),
                     ("retrain", sc.retrain), ("recognise", sc.recognise)):
        console.rule(name)
        t0 = time.monotonic()
        phases[name] = bool(fn())
        spans[name] = (t0, time.monotonic())
        if not phases[name] and name in ("observe", "concept", "retrain"):
            console.print(f"[red]phase {name} did not complete[/]")
            break
    if phases.get("retrain"):
        t0 = time.monotonic()
        for i in range(sc.cfg.trials):
            console.rule(f"trial {i + 1}/{sc.cfg.trials}")
            if i > 0:
                sc.reset(sc.cfg.seed + i)
            sc.hang_trial()
            sc.unhook_trial()
        spans["trials"] = (t0, time.monotonic())
    return {"phases": phases, "spans": spans, "completed": all(phases.get(p) for p in ("observe", "concept", "retrain"))}


if __name__ == "__main__":
    raise SystemExit(main())

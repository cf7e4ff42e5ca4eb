"""Training a part head in a process of its own (spawned), reporting back over a pipe.

Why a process and not a thread of the service: the service keeps collecting while it trains
(frames at 15 Hz, every MaskSet perception sends) and need not share an interpreter lock with
it, and a crash in training (out of memory, a torch error) cannot take the service with it.
What made live training slow, though, was its thread count (config ``train_threads``, README).

The child opens the exemplar store without recovery: the service may be between writing an
exemplar's file and indexing it, and recovery would delete that file as half-written. If the
service dies (SIGKILL), the child's next step report finds the pipe closed and the child
ends; a restarted service trains anew from the store.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class TrainJob:
    store_dir: str
    model_root: str
    concept: str
    whole_class: str
    min_exemplars: int
    steps: int
    threads: int = 2
    budget_s: float = 0.0  # seconds the steps may take (0: no limit)
    nice: int = 0  # added to the training process's niceness (os.nice) before it trains


@dataclass(frozen=True, slots=True)
class TrainResult:
    ok: bool
    version: int = 0
    path: str = ""
    classes: tuple[str, ...] = ()
    metrics: dict | None = None
    error: str = ""  # why not ok
    too_few: bool = False  # not ok because the store holds too few exemplars
    killed: bool = False  # not ok because the process ended without a result (a signal, a crash)


def run_job(job: TrainJob, on_step=None) -> TrainResult:
    """Train, save the new model version atomically; what happened. Runs in the child."""
    from services.perception.model_store import load_latest, save_model, version_dir

    from .store import ExemplarStore
    from .trainer import FinetuneConfig, TooFewExemplars, finetune, exemplar_hash

    t0 = time.time()
    store = ExemplarStore(job.store_dir, recover=False)
    try:
        base, manifest, _ = load_latest(job.model_root)
        cfg = FinetuneConfig(min_exemplars=job.min_exemplars, steps=job.steps, threads=job.threads,
                             budget_s=job.budget_s)
        try:
            model, metrics = finetune(store, job.concept, job.whole_class, base, cfg, on_step)
        except TooFewExemplars as exc:
            return TrainResult(False, error=str(exc), too_few=True)
        metrics["seconds_from_trigger"] = round(time.time() - t0, 1)
        metrics["niceness"] = os.nice(0)  # how it ran: with the loop first, or as its equal
        saved = save_model(job.model_root, model, train_data_hash=exemplar_hash(store, job.concept),
                           metrics=metrics, parent_version=manifest.version, created_unix=time.time())
        path = str(version_dir(job.model_root, saved.version).resolve())
        return TrainResult(True, saved.version, path, tuple(saved.classes), metrics)
    finally:
        store.close()


def _child(job: TrainJob, conn) -> None:
    try:
        if job.nice:
            os.nice(job.nice)
        result = run_job(job, lambda step, loss: conn.send(("step", step, float(loss))))
    except Exception as exc:  # noqa: BLE001 - reported to the service, which logs it
        result = TrainResult(False, error=f"{type(exc).__name__}: {exc}")
    conn.send(("done", result))
    conn.close()


def train_in_process(job: TrainJob, on_step=None, poll_s: float = 0.5) -> TrainResult:
    """Run ``job`` in a spawned process; ``on_step(step, loss)`` here as the child reports
    them. Returns the child's result, or a failed one if it died without one."""
    ctx = multiprocessing.get_context("spawn")  # no fork of a process with zenoh threads
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(job, child), name=f"train:{job.concept}", daemon=True)
    proc.start()
    child.close()
    try:
        while True:
            if parent.poll(poll_s):
                try:
                    msg = parent.recv()
                except EOFError:
                    break
                if msg[0] == "step" and on_step is not None:
                    on_step(msg[1], msg[2])
                elif msg[0] == "done":
                    return msg[1]
            elif not proc.is_alive() and not parent.poll():
                break
    finally:
        proc.join(timeout=10)
    return TrainResult(False, error=f"the training process ended without a result (exit code {proc.exitcode})",
                       killed=True)

"""The training schedule (perception.train.optimise): one-cycle over the steps, or over a time
budget where the steps would take longer."""

import time

import pytest
import torch

from services.perception.train import TrainConfig, optimise


def _run(steps, lr, budget_s=0.0, sleep_s=0.0):
    """Train one weight on a constant gradient, so that each of AdamW's steps moves it by
    roughly the learning rate (the schedule also cycles Adam's momentum): the moves show the
    schedule. Returns (moves, on_step calls)."""
    w = torch.nn.Parameter(torch.zeros(1))
    seen, calls = [], []

    def step_loss():
        seen.append(float(w.detach()))
        time.sleep(sleep_s)
        return w.sum()

    optimise([w], steps, lr, step_loss, lambda done, loss: calls.append(done),
             precision="float32", budget_s=budget_s)
    seen.append(float(w.detach()))
    moves = [abs(b - a) for a, b in zip(seen, seen[1:])]
    return moves, calls


def test_without_a_budget_each_step_takes_one_step_of_torchs_one_cycle_schedule():
    moves, calls = _run(40, 0.1)
    assert calls == list(range(1, 41))
    w = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.AdamW([w], lr=0.1, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=0.1, total_steps=40, pct_start=0.15)
    expected = []
    for _ in range(40):
        before = float(w.detach())
        opt.zero_grad()
        w.sum().backward()
        opt.step()
        sched.step()
        expected.append(abs(float(w.detach()) - before))
    assert moves == pytest.approx(expected, rel=1e-6, abs=1e-9)


def test_a_budget_shorter_than_the_steps_ends_the_whole_schedule_early():
    steps, lr = 400, 0.1
    moves, calls = _run(steps, lr, budget_s=0.3, sleep_s=0.01)
    assert 3 <= len(moves) < steps // 4  # about 30 steps of 10 ms fit in 0.3 s
    assert calls[-1] == steps and calls == sorted(calls)  # the progress reaches the end
    assert max(moves) > 0.5 * lr  # it warmed up to the peak on the way ...
    assert moves[-1] < 0.05 * lr  # ... and the last step was taken annealed, not at the peak


def test_a_budget_longer_than_the_steps_need_changes_nothing():
    assert _run(30, 0.1, budget_s=600.0) == _run(30, 0.1)


def test_a_negative_budget_is_refused():
    with pytest.raises(ValueError, match="budget_s"):
        TrainConfig(budget_s=-1.0)

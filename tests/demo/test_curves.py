"""Training curves: kept in each model's manifest, read back and drawn by the demo's report."""

import re

from services.demo.curves import curve_svg, training_curves
from services.perception.model_store import save_model
from services.perception.segmentation import SegModel, UNet
from services.perception.train import loss_curve, loss_metrics

CLASSES = ("background", "Floor", "Mug", "Hook")


def test_loss_curve_averages_equal_windows_and_ends_on_the_last_step():
    losses = [float(i) for i in range(1, 11)]  # steps 1..10
    assert loss_curve(losses, points=5) == [[2, 1.5], [4, 3.5], [6, 5.5], [8, 7.5], [10, 9.5]]
    assert loss_curve(losses[:3], points=80) == [[1, 1.0], [2, 2.0], [3, 3.0]]  # fewer steps than points
    assert loss_curve([]) == []
    assert loss_metrics([]) == {"steps_run": 0, "final_loss": None, "loss_curve": []}
    assert loss_metrics(losses)["final_loss"] == 5.5  # the last 20 steps' mean (all 10 here)


def test_the_report_reads_each_models_curve_and_draws_one_panel_per_training(tmp_path):
    net = UNet(len(CLASSES), base=4)
    root = tmp_path / "models"
    save_model(root, SegModel(net, CLASSES, (160, 120)), train_data_hash="a",
               metrics={"loss_curve": [[10, 1.2], [20, 0.7], [30, 0.5]], "train_seconds": 3.0,
                        "steps_run": 30, "config": {"steps": 30}})
    save_model(root, SegModel(net, CLASSES, (160, 120)), train_data_hash="b", metrics={})  # none kept
    save_model(root, SegModel(net, CLASSES, (160, 120)), train_data_hash="c", parent_version=1,
               metrics={"concept": "MugSuppByHook", "loss_curve": [[100, 0.9], [200, 0.3]]})
    (root / "seg-v0004").mkdir()  # a half-written version is left out, not fatal

    curves = training_curves(root)
    assert [(c["model"], c["trained"]) for c in curves] == [
        ("seg-v0001", "whole objects"), ("seg-v0003", "MugSuppByHook")]
    assert curves[0]["curve"][-1] == [30, 0.5]
    assert curves[0]["steps_run"] == 30 and curves[1]["steps_run"] is None  # older manifests
    assert curves[0]["steps"] == 30 and curves[1]["steps"] is None  # the base's from its config

    svg = curve_svg(curves[0])
    points = re.search(r"points='([^']*)'", svg).group(1).split()
    assert len(points) == 3
    xs = [float(p.split(",")[0]) for p in points]
    ys = [float(p.split(",")[1]) for p in points]
    assert xs == sorted(xs) and ys == sorted(ys)  # later steps right; lower loss lower down
    assert "seg-v0001: whole objects (3.0 s)" in svg


def test_a_training_its_time_budget_ended_says_so_in_its_panel():
    entry = {"model": "seg-v0002", "trained": "MugSuppByHook", "curve": [[1, 0.5], [273, 0.1]],
             "train_seconds": 260.0, "steps_run": 273, "steps": 400}
    assert "273 of 400 steps (time budget)" in curve_svg(entry)
    assert "of 400 steps" not in curve_svg({**entry, "steps_run": 400})
    assert "steps (time budget)" not in curve_svg({**entry, "steps": None})  # older manifests


def test_a_flat_curve_draws_without_dividing_by_zero():
    svg = curve_svg({"model": "seg-v0002", "trained": "MugSuppByHook", "curve": [[1, 0.4], [2, 0.4]]})
    assert "polyline" in svg and "nan" not in svg
    assert curve_svg({"model": "x", "trained": "y", "curve": []}) == ""

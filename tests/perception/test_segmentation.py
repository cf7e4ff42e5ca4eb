"""The segmentation networks: shapes at any frame size, architecture names in the manifest,
old (unet3) models still loading, unknown architectures refused clearly."""

import json

import numpy as np
import pytest
import torch

from services.perception.model_store import ModelStoreError, load_model, save_model, version_dir
from services.perception.segmentation import (
    DEFAULT_ARCH,
    HalfResUNet,
    SegModel,
    UNet,
    build_net,
)
from services.perception.train import TrainConfig

CLASSES = ("background", "Floor", "Mug", "Hook")


def frame(w, h, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.integers(0, 255, (h, w, 3), dtype=np.uint8),
            rng.uniform(0.5, 2, (h, w)).astype(np.float32))


@pytest.mark.parametrize("w,h", [(320, 240), (160, 120), (40, 24)])
def test_half_res_net_gives_one_logit_per_class_and_pixel_at_any_size(w, h):
    net = HalfResUNet(len(CLASSES), base=4).eval()
    with torch.no_grad():
        out = net(torch.rand(2, 4, h, w))
    assert out.shape == (2, len(CLASSES), h, w)
    assert isinstance(net.head, torch.nn.Conv2d) and net.head.kernel_size == (1, 1)
    labels = SegModel(net, CLASSES, (w, h)).predict(*frame(w, h))
    assert labels.shape == (h, w) and labels.dtype == np.int64 and labels.max() < len(CLASSES)


def test_half_res_net_needs_fewer_multiply_adds_than_unet3():
    """The point of the architecture: measured as convolution MACs at 320x240, not time."""
    def macs(net):
        total = 0

        def hook(m, _inp, out):
            nonlocal total
            total += out.numel() * m.in_channels // m.groups * int(np.prod(m.kernel_size))

        hs = [m.register_forward_hook(hook) for m in net.modules()
              if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d))]
        with torch.no_grad():
            net.eval()(torch.rand(1, 4, 240, 320))
        for h in hs:
            h.remove()
        return total

    assert macs(HalfResUNet(8)) < 0.45 * macs(UNet(8))


def test_architecture_is_in_the_manifest_and_round_trips(tmp_path):
    torch.manual_seed(0)
    model = SegModel(build_net(DEFAULT_ARCH, len(CLASSES), 4), CLASSES, (48, 32))
    save_model(tmp_path, model, train_data_hash="h", metrics={})
    manifest = json.loads((version_dir(tmp_path, 1) / "manifest.json").read_text())
    assert manifest["arch"]["name"] == "unet3-half" == DEFAULT_ARCH
    loaded, man = load_model(version_dir(tmp_path, 1))
    assert isinstance(loaded.net, HalfResUNet) and man.arch == "unet3-half"
    rgb, depth = frame(48, 32)
    np.testing.assert_array_equal(model.predict(rgb, depth), loaded.predict(rgb, depth))


def test_old_unet3_models_still_load_and_unknown_architectures_are_refused(tmp_path):
    torch.manual_seed(1)
    save_model(tmp_path, SegModel(UNet(len(CLASSES), 4), CLASSES, (32, 24)),
               train_data_hash="h", metrics={})
    mpath = version_dir(tmp_path, 1) / "manifest.json"
    manifest = json.loads(mpath.read_text())
    assert manifest["arch"]["name"] == "unet3"
    loaded, _ = load_model(version_dir(tmp_path, 1))
    assert isinstance(loaded.net, UNet)
    manifest["arch"]["name"] = "unet9"  # written by some future version
    mpath.write_text(json.dumps(manifest))
    with pytest.raises(ModelStoreError, match="architecture 'unet9' is not known"):
        load_model(version_dir(tmp_path, 1))


def test_bad_training_configs_are_refused():
    with pytest.raises(ValueError, match="unknown"):
        TrainConfig(arch="resnet")
    with pytest.raises(ValueError, match="larger than"):
        TrainConfig(resolution=(160, 120), crop=128)


def test_openmp_waits_passively_unless_told_otherwise():
    """Set before torch loads (see services/perception/__init__.py); an explicit value wins."""
    import os
    import subprocess
    import sys

    code = ("import services.perception.segmentation, os, sys; "
            "sys.stdout.write(os.environ['OMP_WAIT_POLICY'])")
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, cwd=os.getcwd())
    assert out.stdout == "PASSIVE"
    out = subprocess.run([sys.executable, "-c", code], env={**env, "OMP_WAIT_POLICY": "ACTIVE"},
                         capture_output=True, text=True, check=True, cwd=os.getcwd())
    assert out.stdout == "ACTIVE"


def test_folded_inference_matches_the_network_and_follows_training():
    import numpy as np
    import torch
    from services.perception.segmentation import SegModel, build_net, DEFAULT_ARCH, to_input
    torch.manual_seed(0)
    model = SegModel(build_net(DEFAULT_ARCH, 3, 4), ("background", "Mug", "Hook"), (32, 32),
                     precision="float32")  # folding is exact; bfloat16 rounding is another test's
    for m in model.net.modules():  # non-trivial batch-norm statistics
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
    rgb = np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    depth = np.ones((32, 32), np.float32)
    model.net.eval()
    with torch.inference_mode():
        plain = model.net(to_input(rgb, depth))
    assert torch.allclose(model.logits(rgb, depth), plain, atol=1e-4)
    with torch.no_grad():
        model.net.head.bias += 5.0  # trained in place ...
    model.forget_inference_net()  # ... as fit() does
    assert torch.allclose(model.logits(rgb, depth), plain + 5.0, atol=1e-4)


def test_unsure_pieces_of_a_listed_class_become_background():
    from services.perception.segmentation import drop_unsure
    labels = np.zeros((10, 20), np.int64)
    labels[1:4, 1:4] = 4  # a sure Mug piece
    labels[6:9, 1:4] = 4  # an unsure one
    labels[1:4, 10:13] = 5  # an unsure piece of a class without a floor
    conf = np.full((10, 20), 0.9, np.float32)
    conf[6:9, 1:4] = 0.5
    conf[1:4, 10:13] = 0.3
    classes = ("background", "Floor", "Wall", "Table", "Mug", "Hook")
    drop_unsure(labels, conf, classes, {"Mug": 0.6, "Rack": 0.6})
    assert (labels[1:4, 1:4] == 4).all()
    assert (labels[6:9, 1:4] == 0).all()
    assert (labels[1:4, 10:13] == 5).all()


def test_predict_with_floors_only_removes_pieces():
    net = build_net(DEFAULT_ARCH, len(CLASSES), base=4)
    model = SegModel(net.eval(), CLASSES, (64, 48))
    rgb, depth = frame(64, 48)
    plain = model.predict(rgb, depth)
    floored = model.predict(rgb, depth, {c: 0.99 for c in CLASSES[1:]})
    assert ((floored == plain) | (floored == 0)).all()
    assert (floored == 0).sum() > (plain == 0).sum()  # an untrained net is sure of nothing


def test_a_handle_called_hook_but_likely_mug_is_the_mugs():
    """A hanging mug's handle, the hook through it, comes out Hook with a second-choice Mug
    probability of 0.05-0.32; the hook itself near the mug under 0.04. Hook pixels at least
    0.2 likely Mug, in pieces that touch the mug, become the mug's."""
    from services.perception.segmentation import reclaim_second_choice
    classes = ("background", "Mug", "Hook")
    labels = np.zeros((20, 30), np.int64)
    probs = np.zeros((3, 20, 30), np.float32)
    labels[5:15, 2:10] = 1  # the mug
    labels[8:12, 10:14] = 2  # its handle, called hook
    probs[1, 8:12, 10:14] = 0.3
    labels[9:11, 14:28] = 2  # the hook's rod on from there: hook, and sure of it
    probs[1, 9:11, 14:28] = 0.02
    labels[0:3, 20:24] = 2  # a hook piece likely mug but touching no mug
    probs[1, 0:3, 20:24] = 0.4
    out = labels.copy()
    reclaim_second_choice(out, probs, classes, (("Hook", "Mug", 0.2),))
    assert (out[8:12, 10:14] == 1).all()
    assert (out[9:11, 14:28] == 2).all() and (out[0:3, 20:24] == 2).all()
    assert (out[5:15, 2:10] == 1).all() and (out == 1).sum() == 80 + 16
    # a rule naming a class the model does not have changes nothing
    same = labels.copy()
    reclaim_second_choice(same, probs, classes, (("Rack", "Mug", 0.2),))
    assert (same == labels).all()


def test_a_near_view_is_shrunk_by_its_scale_only_when_its_median_depth_is_near():
    from services.perception.segmentation import view_scale
    near, far = np.full((24, 32), 0.5, np.float32), np.full((24, 32), 1.2, np.float32)
    assert view_scale(near, 0.75, 0.7) == 0.7
    assert view_scale(far, 0.75, 0.7) == 1.0
    assert view_scale(near, 0.0, 0.7) == 1.0  # off
    assert view_scale(np.zeros_like(near), 0.75, 0.7) == 1.0  # no depth: nothing to go by
    holes = near.copy()
    holes[:, :20] = 0.0  # pixels without depth do not count
    assert view_scale(holes, 0.75, 0.7) == 0.7


class _RedAndFar(torch.nn.Module):
    """Class 1 where the input is red, else class 2 where it is farther than 0.6 m, else 0."""

    def forward(self, x):
        from services.perception.segmentation import DEPTH_SCALE_M
        red = (x[:, 0] - 0.5) * 50
        far = (x[:, 3] - 0.6 / DEPTH_SCALE_M) * 500
        return torch.stack([torch.zeros_like(red), red, far], 1)


def test_a_shrunk_near_view_is_seen_as_from_farther_and_labelled_in_place():
    """The network sees the near frame small, with its depths as from 1 / scale as far, and its
    labels come back at the frame's size where the things are."""
    model = SegModel(_RedAndFar(), ("background", "Mug", "Wall"), (320, 240), precision="float32")
    rgb = np.zeros((240, 320, 3), np.uint8)
    rgb[40:100, 100:180, 0] = 255  # a red box
    depth = np.full((240, 320), 0.5, np.float32)
    plain = model.predict(rgb, depth)
    shrunk = model.predict(rgb, depth, near_view=(0.75, 0.7, ()))
    assert shrunk.shape == (240, 320)
    assert set(np.unique(plain)) == {0, 1}  # 0.5 m is near
    assert set(np.unique(shrunk)) == {1, 2}  # 0.5 / 0.7 = 0.71 m is far
    box = shrunk == 1
    assert (box == (plain == 1)).mean() > 0.995  # in place, to about a pixel along its edges
    assert box[45:95, 105:175].all() and not box[:35].any() and not box[:, 185:].any()


def test_a_thin_thing_the_shrunk_view_loses_stays_where_a_kept_class_says_it_is():
    """A mug's handle is a few pixels wide: shrunk, it fades into its background, and a kept
    class (the frame at its own size) has the last word there."""
    model = SegModel(_RedAndFar(), ("background", "Mug", "Wall"), (320, 240), precision="float32")
    rgb = np.zeros((240, 320, 3), np.uint8)
    rgb[60:180, 150, 0] = 160  # a faint red line one pixel wide
    depth = np.full((240, 320), 0.5, np.float32)
    assert (model.predict(rgb, depth)[60:180, 150] == 1).all()
    lost = model.predict(rgb, depth, near_view=(0.75, 0.7, ()))
    kept = model.predict(rgb, depth, near_view=(0.75, 0.7, ("Mug",)))
    assert (lost[60:180, 150] == 1).mean() < 0.2
    assert (kept[60:180, 150] == 1).all()
    assert (kept[:, :140] == 2).all()  # the rest is still the shrunk view's


class _RedOrFarGreen(torch.nn.Module):
    """Class 1 (Mug) where the input is red, or green and farther than 0.6 m; else 0."""

    def forward(self, x):
        from services.perception.segmentation import DEPTH_SCALE_M
        red = (x[:, 0] - 0.5) * 50
        far_green = torch.minimum((x[:, 1] - 0.5) * 50, (x[:, 3] - 0.6 / DEPTH_SCALE_M) * 500)
        return torch.stack([torch.zeros_like(red), torch.maximum(red, far_green)], 1)


def test_part_heads_look_only_inside_the_wholes_of_the_frame_at_its_own_size():
    """In a near view, what only the shrunk view calls the whole is not searched for parts
    (where a mug meets its hook, the heads marked hook there: perception README)."""
    from services.perception.part_head import PartHead

    class WholeIsPart(PartHead):
        def find(self, depth, masks, candidates=None):
            return list(masks)

    model = SegModel(_RedOrFarGreen(), ("background", "Mug"), (320, 240), precision="float32")
    model = model.with_part(WholeIsPart("MugPart", "Mug", net=None))
    rgb = np.zeros((240, 320, 3), np.uint8)
    rgb[40:100, 40:120, 0] = 255  # a Mug at any distance
    rgb[40:100, 200:280, 1] = 255  # a Mug only as if from farther
    depth = np.full((240, 320), 0.5, np.float32)
    part = model.classes.index("MugPart")
    own = model.predict(rgb, depth)
    assert (own[45:95, 45:115] == part).all() and (own[:, 190:] == 0).all()
    near = model.predict(rgb, depth, near_view=(0.75, 0.7, ("Mug",)))
    assert (near[45:95, 45:115] == part).all()
    assert (near[45:95, 205:275] == 1).all()  # the whole, found by the shrunk view, no part


def test_perception_lowers_a_part_heads_threshold_to_its_configured_most():
    """A head's threshold is calibrated on hanging mugs; perception may mark a part from a
    lower probability (config ``part_threshold_max``) and keeps the weights."""
    from services.perception.config import PerceptionConfig
    from services.perception.core import Perception
    from services.perception.part_head import PartHead, PartNet

    head = PartHead("MugSuppByHook", "Mug", PartNet(4), threshold=0.5)
    model = SegModel(build_net(DEFAULT_ARCH, len(CLASSES), base=4), CLASSES, (64, 48)).with_part(head)
    low = model.with_part_thresholds_at_most(0.05)
    assert low.parts[0].threshold == 0.05 and model.parts[0].threshold == 0.5
    assert low.parts[0].calibrated == 0.5  # what it is sure at, where the shape cannot check
    assert low.with_part_thresholds_at_most(0.01).parts[0].calibrated == 0.5
    assert low.net is model.net and low.parts[0].net is head.net and low.classes == model.classes
    assert model.with_part_thresholds_at_most(0.6) is model
    assert Perception(model, PerceptionConfig(part_threshold_max=0.2)).model.parts[0].threshold == 0.2
    assert Perception(model, PerceptionConfig(part_threshold_max=1.0)).model.parts[0].threshold == 0.5
    p = Perception(SegModel(build_net(DEFAULT_ARCH, len(CLASSES), base=4), CLASSES, (64, 48)))
    p.swap_model(model)
    assert p.model.parts[0].threshold == PerceptionConfig().part_threshold_max
    with pytest.raises(ValueError):
        PerceptionConfig(part_threshold_max=0.0)


def _moved_red_box(model, near_view=(0.0, 1.0, ())):
    """Labels of a frame whose red box moved, run on the changed box alone after the frame
    before (``LogitsMemo``), and run whole; and the memo."""
    from services.perception.segmentation import LogitsMemo
    rgb = np.zeros((240, 320, 3), np.uint8)
    rgb[40:100, 100:180, 0] = 255
    depth = np.full((240, 320), 0.5, np.float32)
    memo = LogitsMemo()
    model.predict(rgb, depth, near_view=near_view, memo=memo)
    moved = np.zeros_like(rgb)
    moved[46:106, 110:190, 0] = 255
    memo.region = (40, 106, 100, 190)  # where the two pictures differ
    in_region = model.predict(moved, depth, near_view=near_view, memo=memo)
    return in_region, model.predict(moved, depth, near_view=near_view), memo


def test_a_region_run_labels_a_moved_thing_as_the_whole_frame_does():
    model = SegModel(_RedAndFar(), ("background", "Mug", "Wall"), (320, 240), precision="float32")
    in_region, whole, memo = _moved_red_box(model)
    assert memo.regions_run == 1 and memo.region is None  # used up: the next frame sets its own
    assert (in_region == whole).all() and (whole == 1).sum() == 60 * 80
    # near view: the shrunk crop samples another grid than the shrunk frame, so edges may move
    in_region, whole, memo = _moved_red_box(model, near_view=(0.75, 0.7, ()))
    assert memo.regions_run == 1 and (in_region == whole).mean() > 0.998
    assert (in_region[50:100, 115:185] == 1).all() and not (in_region[:30] == 1).any()


def test_a_region_run_keeps_the_logits_outside_the_box_and_runs_whole_where_it_cannot():
    from services.perception.segmentation import REGION_CONTEXT_PX, REGION_PASTE_PX, LogitsMemo
    torch.manual_seed(0)
    model = SegModel(HalfResUNet(3, base=4, full=4), ("background", "Mug", "Wall"), (320, 240),
                     precision="float32")
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    depth = rng.uniform(0.8, 1.5, (240, 320)).astype(np.float32)
    memo = LogitsMemo()
    model.predict(rgb, depth, memo=memo)
    before = memo.logits
    changed = rgb.copy()
    changed[100:120, 150:170] = 0
    memo.region = (100, 120, 150, 170)
    model.predict(changed, depth, memo=memo)
    p = REGION_PASTE_PX
    outside = torch.ones(240, 320, dtype=torch.bool)
    outside[100 - p:120 + p, 150 - p:170 + p] = False
    assert torch.equal(memo.logits[0][:, outside], before[0][:, outside])
    # inside, deep in the crop, what the whole frame's run gives (to the context's reach)
    whole = model.logits(changed, depth)
    assert REGION_CONTEXT_PX >= 2 * p
    assert (memo.logits.argmax(1) == whole.argmax(1))[0, 100:120, 150:170].float().mean() > 0.95
    # the box of the whole frame: the whole frame's run itself
    memo.region = (0, 240, 0, 320)
    model.predict(changed, depth, memo=memo)
    assert memo.regions_run == 2 and torch.equal(memo.logits, whole)
    # another model's logits, or another frame size: the whole frame runs
    other = SegModel(HalfResUNet(3, base=4, full=4), model.classes, (320, 240), precision="float32")
    memo.region = (100, 120, 150, 170)
    other.predict(changed, depth, memo=memo)
    assert memo.regions_run == 2 and memo.model is other
    memo.region = (0, 10, 0, 10)
    other.predict(changed[:160, :240], depth[:160, :240], memo=memo)
    assert memo.regions_run == 2


def test_part_heads_look_at_each_object_part_wholes_makes_of_a_piece():
    """``part_wholes`` turns the whole class's connected pieces into the objects the heads
    look at: one crop each (perception splits a piece at depth jumps)."""
    from dataclasses import replace

    from services.perception.part_head import PartHead

    seen = []

    class Recording(PartHead):
        def find(self, depth, masks, candidates=None):
            seen.append([int(m.sum()) for m in masks])
            return [np.zeros_like(m) for m in masks]

    def halves(pieces):  # each piece cut at column 80
        out = []
        for p in pieces:
            left = p.mask.copy()
            left[:, 80:] = False
            out += [replace(p, mask=left), replace(p, mask=p.mask & ~left)]
        return out

    model = SegModel(_RedAndFar(), ("background", "Mug", "Wall"), (320, 240), precision="float32")
    model = model.with_part(Recording("MugPart", "Mug", net=None))
    rgb = np.zeros((240, 320, 3), np.uint8)
    rgb[40:100, 40:120, 0] = 255  # one red box
    depth = np.full((240, 320), 0.5, np.float32)
    model.predict(rgb, depth)
    model.predict(rgb, depth, part_wholes=halves)
    assert seen == [[60 * 80], [60 * 40, 60 * 40]]

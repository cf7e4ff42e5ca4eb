"""Part heads: found only inside their whole, saved and loaded with the model (checksummed),
old classes untouched, a second concept adds a second head."""

import json

import numpy as np
import pytest
import torch

from services.perception.model_store import ModelStoreError, load_model, save_model, version_dir
from services.perception.part_head import CROP, PartHead, PartNet, crop_transform, warp_crop
from services.perception.segmentation import SegModel, UNet

CLASSES = ("background", "Floor", "Mug", "Hook")


class ConstantNet(torch.nn.Module):
    """Whole-object net stub for a pure test: Mug in a box, Floor elsewhere."""

    base, in_channels, arch = 4, 4, "unet3"

    def forward(self, x):
        n, _, h, w = x.shape
        out = torch.zeros(n, len(CLASSES), h, w)
        out[:, 1] = 1.0
        out[:, 2, 10:30, 20:44] = 5.0
        return out


def frame(w=64, h=48):
    rng = np.random.default_rng(0)
    return rng.integers(0, 255, (h, w, 3), dtype=np.uint8), rng.uniform(0.5, 2, (h, w)).astype(np.float32)


def test_crop_maps_the_object_box_into_the_crop():
    mask = np.zeros((48, 64), bool)
    mask[10:30, 20:44] = True
    m = crop_transform(mask)
    _, (crop,) = warp_crop(m, np.ones((48, 64), np.float32), [mask])
    ys, xs = np.nonzero(crop)
    assert abs((xs.min() + xs.max()) / 2 - CROP / 2) <= 1.5 and abs((ys.min() + ys.max()) / 2 - CROP / 2) <= 1.5
    assert CROP * 0.6 < xs.max() - xs.min() + 1 < CROP * 0.85  # the long side fills 1/PAD of it


def test_part_pixels_only_inside_the_whole_and_other_classes_untouched():
    torch.manual_seed(0)
    head = PartHead("MugSuppByHook", "Mug", PartNet(4), threshold=0.0)  # every pixel "is" the part
    base = SegModel(ConstantNet(), CLASSES, (64, 48))
    model = base.with_part(head)
    rgb, depth = frame()
    before, after = base.predict(rgb, depth), model.predict(rgb, depth)
    part = model.classes.index("MugSuppByHook")
    assert model.classes == CLASSES + ("MugSuppByHook",) and model.part_of == (("MugSuppByHook", "Mug"),)
    assert ((after == part) == (before == CLASSES.index("Mug"))).all()  # exactly the mug's pixels
    assert (after[after != part] == before[after != part]).all()
    assert base.parts == ()  # the running model is not touched


def test_heads_save_load_and_a_second_concept_adds_a_head(tmp_path):
    torch.manual_seed(1)
    base = SegModel(UNet(len(CLASSES), base=4), CLASSES, (32, 24))
    model = base.with_part(PartHead("MugSuppByHook", "Mug", PartNet(4), 0.6))
    model = model.with_part(PartHead("HookSuppByFloor", "Hook", PartNet(4), 0.7))
    model = model.with_part(PartHead("MugSuppByHook", "Mug", PartNet(4), 0.4, 0.12))  # retrained: replaced
    assert model.classes == CLASSES + ("HookSuppByFloor", "MugSuppByHook")
    save_model(tmp_path, model, train_data_hash="x", metrics={"part_of": {"MugSuppByHook": "Mug"}})
    loaded, manifest = load_model(version_dir(tmp_path, 1))
    assert loaded.classes == model.classes and [h.threshold for h in loaded.parts] == [0.7, 0.4]
    assert [h.max_share for h in loaded.parts] == [1.0, 0.12]
    rgb, depth = frame(32, 24)
    np.testing.assert_array_equal(loaded.predict(rgb, depth), model.predict(rgb, depth))
    with pytest.raises(ValueError, match="not a class"):
        base.with_part(PartHead("PanSuppByHook", "Pan", PartNet(4)))
    # a corrupt head file is refused like corrupt weights
    head_file = version_dir(tmp_path, 1) / manifest.part_heads[0]["file"]
    head_file.write_bytes(head_file.read_bytes()[:-10])
    with pytest.raises(ModelStoreError, match="truncated"):
        load_model(version_dir(tmp_path, 1))


def test_a_part_in_the_network_head_from_an_older_learner_is_refused(tmp_path):
    torch.manual_seed(1)
    old = SegModel(UNet(len(CLASSES) + 1, base=4), CLASSES + ("MugSuppByHook",), (32, 24))
    save_model(tmp_path, old, train_data_hash="x", metrics={"part_of": {"MugSuppByHook": "Mug"}})
    with pytest.raises(ModelStoreError, match="learn it again"):
        load_model(version_dir(tmp_path, 1))
    mpath = version_dir(tmp_path, 1) / "manifest.json"
    assert json.loads(mpath.read_text())["part_heads"] == []


def test_a_part_marked_larger_than_it_was_ever_seen_keeps_its_most_probable_pixels():
    head = PartHead("MugSuppByHook", "Mug", PartNet(4), threshold=0.5, max_share=0.25)
    mask = np.zeros((10, 10), bool)
    mask[2:8, 2:8] = True  # 36 pixels: at most 9 may be the part
    prob = np.zeros((10, 10), np.float32)
    prob[2:8, 2:8] = np.linspace(0.51, 0.99, 36).reshape(6, 6)  # all above the threshold
    kept = head.limit((prob > 0.5) & mask, prob, mask)
    assert kept.sum() == 9 and prob[kept].min() > np.sort(prob[mask])[-10]  # the 9 most probable
    small = np.zeros_like(mask)
    small[2, 2:6] = True
    assert (head.limit(small, prob, mask) == small).all()  # within the share: untouched


def test_an_object_that_did_not_move_is_not_run_through_the_head_again():
    """A still view of a still mug gives the same crop each frame: its last map is reused;
    a mug that moved, and one that appeared, are computed."""
    torch.manual_seed(0)
    head = PartHead("MugSuppByHook", "Mug", PartNet(4))
    runs = []
    net = head._inference_net()
    head._cache["fused"] = lambda x: runs.append(len(x)) or net(x)
    _, depth = frame(320, 240)
    a = np.zeros((240, 320), bool)
    a[10:30, 20:44] = True
    b = np.zeros((240, 320), bool)
    b[5:20, 2:14] = True
    first = head.probabilities(depth, [a])
    again = head.probabilities(depth, [a, b])
    assert runs == [1, 1]  # only the new mug
    assert np.array_equal(first[0], again[0])
    moved = np.roll(a, 2, axis=1)
    head.probabilities(depth, [moved, b])
    assert runs == [1, 1, 1]  # b was reused, the moved mug computed
    fresh = PartHead("MugSuppByHook", "Mug", head.net).probabilities(depth, [moved, b])
    assert np.allclose(head.probabilities(depth, [moved, b])[0], fresh[0], atol=1e-5)


class HangingMugNet(torch.nn.Module):
    """Whole-object net stub: a mug, its handle called Hook but 0.24 likely Mug, and the hook's
    rod on from it, sure it is Hook (Mug 0.02)."""

    base, in_channels, arch = 4, 4, "unet3"

    def forward(self, x):
        n, _, h, w = x.shape
        out = torch.zeros(n, len(CLASSES), h, w)
        out[:, 1] = 1.0
        out[:, 2, 10:30, 16:36] = 5.0  # the mug
        out[:, 3, 16:24, 36:42], out[:, 2, 16:24, 36:42] = 2.0, 1.2  # its handle
        out[:, 3, 18:22, 42:62] = 5.0  # the rod
        return out


def test_handle_pixels_called_hook_are_offered_to_the_part_head_only():
    """``part_reclaim``: Hook pixels likely Mug, touching the mug, are searched by the mug's
    part head; what it marks becomes the part, the rod stays Hook, and a model without heads
    labels as before."""
    torch.manual_seed(0)
    base = SegModel(HangingMugNet(), CLASSES, (64, 48))
    model = base.with_part(PartHead("MugSuppByHook", "Mug", PartNet(4), threshold=0.0))
    rgb, depth = frame()
    rules = (("Hook", "Mug", 0.2),)
    hook, part = CLASSES.index("Hook"), model.classes.index("MugSuppByHook")
    plain = model.predict(rgb, depth)
    offered = model.predict(rgb, depth, part_reclaim=rules)
    assert (plain[16:24, 36:42] == hook).all()  # the head never saw the handle
    assert (offered[16:24, 36:42] == part).all()  # now it is the mug's part
    assert (offered[18:22, 42:62] == hook).all() and (plain[18:22, 42:62] == hook).all()
    assert (base.predict(rgb, depth, part_reclaim=rules) == base.predict(rgb, depth)).all()


def test_part_offers_come_from_each_listed_class_and_turn_off_at_zero():
    """The config's offer rules: one per listed class, all to the mug's heads; 0 is off, and
    a probability outside [0, 1] is refused with the field's name."""
    from services.perception.config import PerceptionConfig
    rules = PerceptionConfig(part_from_classes=("Hook", "Table"), part_from_min_prob=0.1).part_reclaim_rules()
    assert rules == (("Hook", "Mug", 0.1), ("Table", "Mug", 0.1))
    assert PerceptionConfig(part_from_min_prob=0.0).part_reclaim_rules() == ()
    with pytest.raises(ValueError, match="part_from_min_prob"):
        PerceptionConfig(part_from_min_prob=1.5)
    with pytest.raises(ValueError, match="part_best_protrusion_min_prob"):
        PerceptionConfig(part_best_protrusion_min_prob=-0.1)

"""Training crops and the part loss of part learning (pure numpy / torch, no bus)."""

import numpy as np
import pytest
import torch

from services.part_learning.augment import IGNORE, Sample, paste_object, rotated_crop
from services.part_learning.trainer import part_loss

MUG, HOOK, PART = 2, 3, 4  # classes: background, Wall, Mug, Hook, MugSuppByHook


def _exemplar(h=40, w=40):
    """A mug (rows 20-30) with its part on top (rows 14-19, cols 18-22), all on a wall."""
    rgb = np.full((h, w, 3), 200, np.uint8)
    depth = np.full((h, w), 1.0, np.float32)
    obj = np.zeros((h, w), bool)
    obj[20:31, 12:29] = True
    part_px = np.zeros((h, w), bool)
    part_px[14:20, 18:23] = True
    obj |= part_px
    rgb[obj] = (150, 60, 160)
    depth[obj] = 0.6
    whole = np.ones((h, w), np.uint8)
    whole[obj] = MUG
    part = np.full((h, w), IGNORE, np.uint8)
    part[obj] = 0
    part[part_px] = 1
    return Sample(rgb, depth, whole, part), obj


def test_paste_puts_the_object_and_its_labels_only():
    src, obj = _exemplar()
    target = Sample(np.zeros((50, 60, 3), np.uint8), np.full((50, 60), 2.0, np.float32),
                    np.ones((50, 60), np.uint8), np.full((50, 60), IGNORE, np.uint8))
    rng = np.random.default_rng(3)
    out = paste_object(target, src, obj, MUG, rng, angle_deg=0.0, scale=1.0)
    pasted = out.whole == MUG
    assert pasted.sum() == obj.sum() or 0 < pasted.sum() < obj.sum()  # wholly or partly inside
    assert (out.part[pasted] != IGNORE).all() and (out.part[~pasted] == IGNORE).all()
    assert (out.part == 1).sum() > 0 or pasted.sum() < obj.sum()
    assert np.allclose(out.depth[pasted], 0.6) and np.allclose(out.depth[~pasted], 2.0)
    assert (target.whole == 1).all()  # the target is not changed in place
    bigger = paste_object(target, src, obj, MUG, np.random.default_rng(3), 0.0, 2.0)
    assert np.allclose(bigger.depth[bigger.whole == MUG], 0.3)  # twice the size: half the distance


def test_rotation_turns_the_part_with_the_object():
    src, _ = _exemplar()
    rng = np.random.default_rng(0)
    up = rotated_crop(src, rng, 32, 0.0)
    side = rotated_crop(src, np.random.default_rng(0), 32, 90.0)
    def part_offset(s):  # where the part sits relative to the object's centre
        ys, xs = np.nonzero(s.part == 1)
        oy, ox = np.nonzero(s.part != IGNORE)
        return ys.mean() - oy.mean(), xs.mean() - ox.mean()
    dy_up, dx_up = part_offset(up)
    dy_side, dx_side = part_offset(side)
    assert dy_up < -2 and abs(dx_up) < 1.5  # on top
    assert abs(dy_side) < 1.5 and abs(dx_side) > 2  # at the side after a quarter turn


def _logits(labels_pred: np.ndarray, k: int = 5, margin: float = 8.0) -> torch.Tensor:
    """Logits that decode to ``labels_pred``: a part pixel has its whole high and the part higher."""
    x = torch.zeros(1, k, *labels_pred.shape)
    as_whole = np.where(labels_pred == PART, MUG, labels_pred)
    x.scatter_(1, torch.from_numpy(as_whole.astype(np.int64))[None, None], margin)
    x[0, PART][torch.from_numpy(labels_pred == PART)] = 2 * margin
    return x


def test_decoding_agrees_with_the_loss():
    from services.perception.segmentation import decode_labels
    classes = ("background", "Wall", "Mug", "Hook", "MugSuppByHook")
    pred = np.array([[PART, MUG, HOOK, 1]])
    assert (decode_labels(_logits(pred), classes, (("MugSuppByHook", "Mug"),))[0].numpy() == pred).all()
    loud = _logits(np.array([[HOOK]]))
    loud[0, PART] = 99.0  # a part logit high on a hook: still a hook
    assert decode_labels(loud, classes, (("MugSuppByHook", "Mug"),))[0, 0, 0] == HOOK
    near = _logits(np.array([[PART]]))  # part 16, whole 8: beats it by 8
    pair = (("MugSuppByHook", "Mug"),)
    assert decode_labels(near, classes, pair, (("MugSuppByHook", 7.5),))[0, 0, 0] == PART
    assert decode_labels(near, classes, pair, (("MugSuppByHook", 8.5),))[0, 0, 0] == MUG  # margin


def test_part_loss_decides_the_part_inside_its_whole():
    whole = np.array([[MUG, MUG, HOOK, MUG]], np.uint8)
    part = np.array([[1, 0, IGNORE, IGNORE]], np.uint8)  # last pixel: another mug, unknown
    w, p = torch.from_numpy(whole.astype(np.int64))[None], torch.from_numpy(part.astype(np.int64))[None]
    right = part_loss(_logits(np.array([[PART, MUG, HOOK, MUG]])), w, p, PART, MUG, 1.0)
    other_mug_part = part_loss(_logits(np.array([[PART, MUG, HOOK, PART]])), w, p, PART, MUG, 1.0)
    hook_as_part = part_loss(_logits(np.array([[PART, MUG, MUG, MUG]])), w, p, PART, MUG, 1.0)
    missed_part = part_loss(_logits(np.array([[MUG, MUG, HOOK, MUG]])), w, p, PART, MUG, 1.0)
    assert right.item() < 0.01
    assert other_mug_part.item() == pytest.approx(right.item(), abs=1e-3)  # not an error: unknown
    assert hook_as_part.item() > 1.0  # a hook is never the mug (nor its part)
    assert missed_part.item() > 1.0


def test_finetune_extends_the_model_and_keeps_the_frozen_layers(tmp_path):
    from services.part_learning.store import Exemplar, ExemplarStore
    from services.part_learning.trainer import FinetuneConfig, TooFewExemplars, finetune
    from services.perception.segmentation import SegModel, build_net, DEFAULT_ARCH

    torch.manual_seed(0)
    classes = ("background", "Wall", "Mug", "Hook")
    base = SegModel(build_net(DEFAULT_ARCH, len(classes), 4), classes, (64, 64), version=1)
    store = ExemplarStore(tmp_path / "store")
    for i in range(4):
        s, obj = _exemplar(64, 64)
        rgb = np.random.default_rng(i).integers(0, 255, (64, 64, 3), dtype=np.uint8)
        store.add(Exemplar("MugSuppByHook", f"mug_{i}", "hook_1", f"support(mug_{i},hook_1)", i, float(i),
                           rgb, s.depth, obj, s.part == 1, s.part == 1))
    cfg = FinetuneConfig(min_exemplars=3, steps=4, batch=2, crop=32, replay_dir=str(tmp_path / "none"))
    with pytest.raises(TooFewExemplars):
        finetune(store, "MugSuppByHook", "Mug", base, FinetuneConfig(min_exemplars=10))
    frozen_before = base.net.enc1[0].weight.detach().clone()
    model, metrics = finetune(store, "MugSuppByHook", "Mug", base, cfg)
    assert model.classes == classes + ("MugSuppByHook",)
    assert model.net.head.out_channels == 5
    assert torch.equal(model.net.enc1[0].weight, frozen_before)  # the encoder is not trained
    assert torch.equal(base.net.enc1[0].weight, frozen_before)  # the running model is untouched
    assert metrics["part_of"] == {"MugSuppByHook": "Mug"} and metrics["exemplars"] == 4
    assert set(metrics["val_part"]) == {"iou", "precision", "recall"}
    assert all(p.requires_grad for p in model.net.parameters())  # handed back trainable

"""bfloat16 arithmetic: the same answers as float32 (within what bfloat16 rounds), weights kept
float32, unknown precisions refused. ``bfloat16`` is forced here, so these run on any CPU
(where it is not native it is only slower)."""

import numpy as np
import pytest
import torch

from services.perception.config import PerceptionConfig
from services.perception.precision import check_precision, compute, uses_bf16
from services.perception.segmentation import DEFAULT_ARCH, SegModel, build_net
from services.perception.train import TrainConfig, optimise

CLASSES = ("background", "Floor", "Mug", "Hook")


def test_unknown_precisions_are_refused_by_name():
    with pytest.raises(ValueError, match="half.*auto, float32, bfloat16"):
        check_precision("half")
    with pytest.raises(ValueError, match="fp16"):
        PerceptionConfig(precision="fp16")
    with pytest.raises(ValueError, match="fp16"):
        TrainConfig(precision="fp16")
    assert uses_bf16("bfloat16") and not uses_bf16("float32")


def test_bfloat16_predictions_match_float32_on_almost_every_pixel():
    torch.manual_seed(0)
    net = build_net(DEFAULT_ARCH, len(CLASSES), 8)
    # trained a little so that the logits are not all near-ties (random weights)
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    x = torch.rand(2, 4, 48, 64)
    y = (x[:, 0] * 3.99).long()
    for _ in range(30):
        opt.zero_grad()
        torch.nn.functional.cross_entropy(net(x), y).backward()
        opt.step()
    model = SegModel(net.eval(), CLASSES, (64, 48), precision="float32")
    fast = model.at_precision("bfloat16")
    assert fast.net is model.net and fast.precision == "bfloat16"
    rgb = (x[0, :3].permute(1, 2, 0).numpy() * 255).astype(np.uint8)
    depth = (x[0, 3].numpy() * 3.0).astype(np.float32)
    a, b = model.predict(rgb, depth), fast.predict(rgb, depth)
    assert (a == b).mean() > 0.97
    assert fast.logits(rgb, depth).dtype == torch.float32


def test_optimising_in_bfloat16_lowers_the_loss_and_keeps_float32_weights():
    torch.manual_seed(0)
    net = build_net(DEFAULT_ARCH, 2, 4)
    x = torch.rand(4, 4, 32, 32)
    y = (x[:, 1] > 0.5).long()

    def step_loss():
        out = net(x)
        assert out.dtype == torch.bfloat16  # the forward pass did run in bfloat16
        return torch.nn.functional.cross_entropy(out.float(), y)

    losses = optimise(net.parameters(), 60, 1e-2, step_loss, precision="bfloat16")
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5])
    assert all(p.dtype == torch.float32 for p in net.parameters())
    with compute("float32"):
        assert net(x).dtype == torch.float32

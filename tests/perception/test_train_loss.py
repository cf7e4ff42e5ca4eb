"""The edge-weighted, bootstrapped cross-entropy of ``hang train perception`` (pure torch, no data)."""

import torch
from torch.nn import functional as F

from services.perception.train import IGNORE, pixel_cross_entropy


def _case():
    torch.manual_seed(0)
    logits = torch.randn(2, 4, 12, 12)
    y = torch.zeros(2, 12, 12, dtype=torch.int64)
    y[:, 4:8, 4:8] = 2  # a small square of one class on another: its rim is edge
    y[0, :2] = IGNORE
    return logits, y, torch.tensor([0.5, 1.0, 2.0, 1.5])


def test_without_edge_weight_it_is_the_class_weighted_cross_entropy():
    logits, y, w = _case()
    expected = F.cross_entropy(logits, y, weight=w, ignore_index=IGNORE)
    assert torch.allclose(pixel_cross_entropy(logits, y, w, 0.0), expected, atol=1e-6)


def test_a_mistake_on_an_edge_costs_more_than_the_same_mistake_inside():
    logits, y, w = _case()
    sure = torch.full_like(logits, -10.0).scatter_(1, torch.where(y == IGNORE, 0, y)[:, None], 10.0)
    on_edge, inside = sure.clone(), sure.clone()
    on_edge[1, :, 4, 4] = torch.tensor([10.0, -10, -10, -10])  # a pixel of the square's rim wrong
    inside[1, :, 10, 10] = torch.tensor([-10.0, -10, -10, 10])  # a background pixel far from the square wrong
    rim = pixel_cross_entropy(on_edge, y, w, 3.0) / pixel_cross_entropy(on_edge, y, w, 0.0)
    far = pixel_cross_entropy(inside, y, w, 3.0) / pixel_cross_entropy(inside, y, w, 0.0)
    assert rim > far  # weighting the edges raises the loss of the edge mistake, relative to plain


def test_over_all_pixels_the_hard_share_changes_nothing():
    logits, y, w = _case()
    expected = F.cross_entropy(logits, y, weight=w, ignore_index=IGNORE)
    assert torch.allclose(pixel_cross_entropy(logits, y, w, 0.0, 1.0), expected, atol=1e-6)


def test_the_hard_share_is_the_loss_of_the_worst_pixels_alone():
    logits, y, w = _case()
    sure = torch.full_like(logits, -10.0).scatter_(1, torch.where(y == IGNORE, 0, y)[:, None], 10.0)
    sure[1, :, 5, 5] = torch.tensor([10.0, -10, -10, -10])  # one pixel of the square wrong
    n_valid = int((y != IGNORE).sum())
    plain = pixel_cross_entropy(sure, y, w)
    hardest = pixel_cross_entropy(sure, y, w, 0.0, 1.0 / n_valid)  # that pixel only
    one = F.cross_entropy(sure[1:2, :, 5:6, 5:6], y[1:2, 5:6, 5:6])
    assert torch.allclose(hardest, one, atol=1e-4)
    assert hardest > 50 * plain  # the easy pixels no longer dilute it


def test_meeting_pixels_are_where_two_focus_classes_meet():
    import numpy as np

    from services.perception.train import meeting_pixels

    lab = np.zeros((20, 30), np.uint8)
    lab[5:15, 2:10] = 4  # a mug
    lab[8:10, 10:20] = 5  # a hook touching it
    lab[5:15, 25:28] = 4  # a mug alone
    meet = meeting_pixels(lab, [4, 5, 6], reach=2)
    assert meet[8, 9] and meet[8, 10] and meet[9, 11]  # both sides of the join
    assert not meet[5:15, 25:28].any()  # a mug touching no other focus class
    assert not meet[8, 15] and not meet[12, 3]  # far from the join
    assert not meet[lab == 0].any()  # only focus-class pixels

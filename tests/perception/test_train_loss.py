"""The edge-weighted cross-entropy of ``hang train perception`` (pure torch, no data)."""

import torch
from torch.nn import functional as F

from services.perception.train import IGNORE, edge_weighted_cross_entropy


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
    assert torch.allclose(edge_weighted_cross_entropy(logits, y, w, 0.0), expected, atol=1e-6)


def test_a_mistake_on_an_edge_costs_more_than_the_same_mistake_inside():
    logits, y, w = _case()
    sure = torch.full_like(logits, -10.0).scatter_(1, torch.where(y == IGNORE, 0, y)[:, None], 10.0)
    on_edge, inside = sure.clone(), sure.clone()
    on_edge[1, :, 4, 4] = torch.tensor([10.0, -10, -10, -10])  # a pixel of the square's rim wrong
    inside[1, :, 10, 10] = torch.tensor([-10.0, -10, -10, 10])  # a background pixel far from the square wrong
    rim = edge_weighted_cross_entropy(on_edge, y, w, 3.0) / edge_weighted_cross_entropy(on_edge, y, w, 0.0)
    far = edge_weighted_cross_entropy(inside, y, w, 3.0) / edge_weighted_cross_entropy(inside, y, w, 0.0)
    assert rim > far  # weighting the edges raises the loss of the edge mistake, relative to plain

"""Vertical order at a contact from the local surface of each object (pure)."""

import numpy as np

from services.perception.vertical import surface_kind


def grid(axis_a, axis_b, n=10, size=0.04):
    s = np.linspace(-size / 2, size / 2, n)
    a, b = np.meshgrid(s, s)
    return a.reshape(-1, 1) * np.array(axis_a) + b.reshape(-1, 1) * np.array(axis_b)


def test_a_table_top_is_flat_a_wall_is_a_side_a_bar_says_nothing():
    rng = np.random.default_rng(0)
    noise = lambda p: p + rng.normal(0, 0.0005, p.shape)  # noqa: E731  (half a millimetre)
    assert surface_kind(noise(grid((1, 0, 0), (0, 1, 0)))) == "flat"
    assert surface_kind(noise(grid((0, 1, 0), (0, 0, 1)))) == "side"
    bar = np.stack([np.linspace(0, 0.06, 40), np.zeros(40), np.zeros(40)], axis=1)
    assert surface_kind(noise(bar)) == ""  # one axis dominates: no plane to speak of
    tilted = grid((1, 0, 1), (0, 1, 0))  # 45 degrees: neither
    assert surface_kind(noise(tilted)) == ""
    assert surface_kind(grid((1, 0, 0), (0, 1, 0))[:5]) == ""  # too few points

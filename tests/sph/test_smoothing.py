"""The smoothing-length check counts neighbours exactly (up to its cap) on Warp's hash grid."""

from __future__ import annotations

import numpy as np
import pytest

from fieldscope.sph.smoothing import MIN_MEDIAN_NEIGHBOURS, median_neighbours, usable_support


def _brute_median(pos, h, sample=2000):
    idx = np.linspace(0, len(pos) - 1, min(sample, len(pos))).astype(np.int64)
    d2 = ((pos[idx, None, :] - pos[None, :, :]) ** 2).sum(axis=2)
    return float(np.median((d2 <= h[idx, None] ** 2).sum(axis=1)))


@pytest.mark.parametrize("scale", [0.02, 0.08, 0.3])
def test_neighbour_counts_match_brute_force(scale):
    rng = np.random.default_rng(5)
    pos = np.concatenate([rng.normal(0.5, 0.05, (1500, 3)), rng.uniform(0, 1, (1500, 3))])
    h = scale * rng.uniform(0.5, 1.5, len(pos))
    assert median_neighbours(pos, h, cap=10**6) == _brute_median(pos, h)
    assert median_neighbours(pos, h) == min(_brute_median(pos, h), MIN_MEDIAN_NEIGHBOURS)


def test_placeholder_supports_are_replaced_and_real_ones_kept():
    rng = np.random.default_rng(6)
    pos = rng.uniform(0, 1, (4000, 3))
    kept, note = usable_support(pos, np.full(len(pos), 0.15))
    assert note is None and np.all(kept == 0.15)
    replaced, note = usable_support(pos, np.full(len(pos), 1e-4))
    assert "median of 1" in note and np.median(replaced) > 0.05

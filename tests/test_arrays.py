"""Column-wise reductions give exactly NumPy's axis-0 reductions, NaN and infinities included."""

from __future__ import annotations

import numpy as np
import pytest

from fieldscope.arrays import column_ptp, column_range


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_column_range_is_numpys_axis_0_reduction(dtype):
    a = np.random.default_rng(1).normal(size=(5000, 3)).astype(dtype)
    lo, hi = column_range(a)
    np.testing.assert_array_equal(lo, a.min(axis=0))
    np.testing.assert_array_equal(hi, a.max(axis=0))
    np.testing.assert_array_equal(column_ptp(a), np.ptp(a, axis=0))
    assert lo.dtype == dtype
    a[7, 1], a[9, 2] = np.nan, -np.inf
    lo, hi = column_range(a)
    assert np.isnan(lo[1]) and np.isnan(hi[1]) and lo[2] == -np.inf and np.isfinite(lo[0])
    assert column_range(np.zeros((0, 3)))[0].shape == (3,)

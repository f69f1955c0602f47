"""Host passes over particle arrays, fast: NumPy reduces an ``(N, 3)`` array along its first axis an order of
magnitude slower than it reduces each column (0.39 s against 0.024 s for the minima of 10⁷ positions), so
the extent of a set of points is taken a column at a time."""

from __future__ import annotations

import numpy as np


def column_range(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each column's minimum and maximum of an ``(N, k)`` array, ``(k,)`` arrays of its dtype, the values
    ``a.min(axis=0)`` and ``a.max(axis=0)`` give (NaN where a column holds a NaN, ±inf where it holds one: so
    both are finite exactly when every value is); zeros for an empty array."""
    if len(a) == 0:
        return np.zeros(a.shape[1], a.dtype), np.zeros(a.shape[1], a.dtype)
    lo = np.array([a[:, k].min() for k in range(a.shape[1])], dtype=a.dtype)
    hi = np.array([a[:, k].max() for k in range(a.shape[1])], dtype=a.dtype)
    return lo, hi


def column_ptp(a: np.ndarray) -> np.ndarray:
    """Each column's extent, max − min, in the array's dtype (``np.ptp(a, axis=0)``)."""
    lo, hi = column_range(a)
    return hi - lo

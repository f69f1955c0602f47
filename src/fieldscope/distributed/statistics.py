"""Exact order statistics of values spread over the ranks: the percentiles and medians a one-rank render
takes from all its elements (camera framing, colour ranges, default steps), found without gathering them.

:func:`kth` finds the k-th smallest of the union by narrowing a value window: each round every rank counts
its values at or below a pivot (the count-weighted median of the ranks' window medians), so the window
loses at least a quarter of its values a round, and once it holds a few thousand they are gathered and
sorted; a pivot no count can split (values equal to it straddle k) is the answer. :func:`percentile` and
:func:`median` then apply NumPy's own formulas to those order statistics, so
they return NumPy's floats bit for bit.
"""

from __future__ import annotations

import numpy as np

from . import mpi_max

#: Values in the window from which they are gathered and sorted on every rank.
GATHER = 4096


def kth(comm, values: np.ndarray, k: int) -> float:
    """The ``k``-th smallest (from 0) of the union of every rank's ``values`` (each rank's sorted copy)."""
    x = values
    lo, hi = -np.inf, np.inf  # the answer lies in (lo, hi]
    below = 0  # values at or below lo
    while True:
        a, b = (int(np.searchsorted(x, v, side="right")) for v in (lo, hi))
        window = comm.allreduce(b - a)
        if window <= GATHER:
            pooled = np.sort(np.concatenate(comm.allgather(x[a:b])))
            return float(pooled[k - below])
        proposals = comm.allgather((float(x[(a + b) // 2]) if b > a else None, b - a))
        medians = sorted((m, w) for m, w in proposals if m is not None)
        weights = np.cumsum([w for _, w in medians])
        pivot = medians[int(np.searchsorted(weights, 0.5 * weights[-1]))][0]
        at_or_below = comm.allreduce(int(np.searchsorted(x, pivot, side="right")))
        first = int(np.searchsorted(x, pivot, side="left"))
        strictly_below = comm.allreduce(first)
        if strictly_below <= k < at_or_below:
            return pivot
        if at_or_below <= k:
            lo, below = pivot, at_or_below
        else:  # the answer lies below the pivot: the window ends at the largest value under it
            hi = comm.allreduce(float(x[first - 1]) if first > 0 else -np.inf, op=mpi_max())


def percentile(comm, values: np.ndarray, qs) -> tuple[float, ...]:
    """``np.percentile(union, qs)`` (linear interpolation) of the ranks' ``values`` (float64)."""
    from numpy.lib import _function_base_impl as impl

    x = np.sort(np.asarray(values, dtype=np.float64))
    n = comm.allreduce(len(x))
    method = impl._QuantileMethods["linear"]
    virtual = np.asanyarray(method["get_virtual_index"](n, np.true_divide(np.asarray(qs, dtype=np.float64), 100)))
    prev = np.floor(virtual).astype(np.intp)
    nxt = prev + 1
    prev = np.where(virtual >= n - 1, n - 1, np.where(virtual < 0, 0, prev))
    nxt = np.where(virtual >= n - 1, n - 1, np.where(virtual < 0, 0, nxt))
    wanted = sorted(set(prev.tolist()) | set(nxt.tolist()))
    found = {k: kth(comm, x, k) for k in wanted}
    a = np.array([found[k] for k in prev.tolist()])
    b = np.array([found[k] for k in nxt.tolist()])
    gamma = impl._get_gamma(virtual, np.floor(virtual), method)
    return tuple(float(v) for v in np.atleast_1d(impl._lerp(a, b, gamma)))


def median(comm, values: np.ndarray) -> float:
    """``np.median(union)`` of the ranks' ``values`` (float64): the middle value, or the mean of the two."""
    x = np.sort(np.asarray(values, dtype=np.float64))
    n = comm.allreduce(len(x))
    middle = [kth(comm, x, n // 2)] if n % 2 else [kth(comm, x, n // 2 - 1), kth(comm, x, n // 2)]
    return float(np.mean(np.array(middle)))

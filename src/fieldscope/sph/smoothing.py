"""Smoothing lengths from the particle distribution, for particles that have none or unusable ones.

The support radius of a particle is the distance to its ``N_NGB``-th nearest neighbour (itself
included), the usual SPH choice of a fixed neighbour number (Springel 2005 for Gadget's 32–64; yt and
swiftsimio do the same for dark matter). Snapshots of initial conditions often carry placeholder
smoothing lengths that enclose no neighbour at all, and subsampled snapshots keep the full run's smoothing
lengths, far too small for the particles left: :func:`usable_support` detects both, so the field can still
be drawn.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import numpy as np
import warp as wp

from .. import progress
from ..arrays import column_range
from ..device import KERNEL_OPTIONS, kernel_factory

#: neighbours within the support radius
N_NGB = 48
#: below this median neighbour count, a file's smoothing lengths are placeholders
MIN_MEDIAN_NEIGHBOURS = 4


@progress.staged("smoothing lengths")
def knn_support(positions: np.ndarray, n_ngb: int = N_NGB) -> np.ndarray:
    """Support radius H_i = distance to the ``n_ngb``-th nearest particle (float64, all cores)."""
    from scipy.spatial import cKDTree

    pos = np.asarray(positions, dtype=np.float64)
    k = min(n_ngb, len(pos))
    if k < 2:
        return np.ones(len(pos))
    dist, _ = cKDTree(pos).query(pos, k=k, workers=-1)
    h = dist[:, -1]
    positive = h[h > 0]
    return np.maximum(h, positive.min() if positive.size else 1.0)


def median_neighbours(positions: np.ndarray, support: np.ndarray, sample: int = 2000, cap: int | None = None) -> float:
    """Median number of particles within each particle's support, over a deterministic subsample of
    ``sample`` particles, each count stopped at ``cap`` (default :data:`MIN_MEDIAN_NEIGHBOURS`), so the result
    is min(median, cap), exactly.

    The check only tells placeholders (a median of about 1: each particle alone in its support) from real
    supports (tens of neighbours), so 2000 particles decide it as well as 20000 did, and a count need go no
    further than the threshold. The counts run on Warp's hash grid over all particles (cells of the samples'
    90th-percentile support, at most 64 per axis): 0.2 s for 10⁶ clustered particles, where a k-d tree took
    0.46 s and SciPy's import 0.4 s more.
    """
    cap = MIN_MEDIAN_NEIGHBOURS if cap is None else cap
    idx = sample_rows(len(positions), sample)
    h = np.asarray(support, dtype=np.float64)[idx]
    lo, _ = column_range(positions)
    return float(np.median(neighbour_counts(positions, positions[idx], h, cap, lo)))


def sample_rows(n: int, sample: int = 2000) -> np.ndarray:
    """The rows :func:`median_neighbours` asks about: ``sample`` evenly spaced over ``n``."""
    return np.linspace(0, n - 1, min(sample, n)).astype(np.int64)


def neighbour_counts(positions: np.ndarray, queries: np.ndarray, radii: np.ndarray, cap: int, lo) -> np.ndarray:
    """How many of ``positions`` lie within ``radii[i]`` of ``queries[i]``, each count stopped at ``cap``.

    Float32 positions are taken as they are; float64 ones relative to the corner ``lo`` (the lower corner
    of all the positions asked about, so the ranks that each count a part of them round alike), in float32.
    """
    from .. import device as devices

    devices.init()
    if positions.dtype == np.float32:  # as they are (no copy): relative to a corner they would round the same
        corner = np.zeros(3, np.float32)
        points = wp.array(np.ascontiguousarray(positions), dtype=wp.vec3, device="cpu", copy=False)
    else:  # relative to the lower corner in float32; a rounding of 10⁻⁶ H cannot move a count's median
        corner = np.asarray(lo, np.float64)
        points = wp.array(np.subtract(positions, corner, dtype=np.float32), dtype=wp.vec3, device="cpu")
    h = np.asarray(radii, dtype=np.float64)
    counts = wp.zeros(len(h), dtype=wp.int32, device="cpu")
    if len(positions) == 0 or len(h) == 0:
        return counts.numpy()
    cell = float(np.percentile(h, 90.0)) or 1.0
    p_lo, p_hi = column_range(positions)
    dims = np.clip(np.ceil((p_hi - p_lo) / cell), 1, 64).astype(int)
    grid = wp.HashGrid(int(dims[0]), int(dims[1]), int(dims[2]), device="cpu")
    grid.build(points, cell)
    asked = wp.array(np.asarray(np.asarray(queries) - corner, dtype=np.float32), dtype=wp.vec3, device="cpu")
    radii = wp.array(h.astype(np.float32), dtype=wp.float32, device="cpu")
    devices.launch(neighbour_count_kernel(), len(h), [grid.id, points, asked, radii, int(cap), counts], "cpu")
    return counts.numpy()


@kernel_factory(variants=lambda: [()])
def neighbour_count_kernel() -> wp.Kernel:
    """Kernel ``(offset, grid, points, queries, radii, cap, counts)``: how many ``points`` lie within
    ``radii[i]`` of ``queries[i]`` (stopping at ``cap``)."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def neighbour_count(
        offset: int,
        grid: wp.uint64,
        points: wp.array(dtype=wp.vec3),
        queries: wp.array(dtype=wp.vec3),
        radii: wp.array(dtype=wp.float32),
        cap: int,
        counts: wp.array(dtype=wp.int32),
    ):
        i = wp.tid() + offset
        p = queries[i]
        r = radii[i]
        found = int(0)
        j = int(0)
        query = wp.hash_grid_query(grid, p, r)
        while wp.hash_grid_query_next(query, j):
            if wp.length_sq(points[j] - p) <= r * r:
                found += 1
                if found >= cap:
                    break
        counts[i] = found

    return neighbour_count


def usable_support(positions: np.ndarray, support: np.ndarray | None) -> tuple[np.ndarray, str | None]:
    """The support radii to use, and a note when they had to be computed from the neighbours."""
    if support is None:
        return knn_support(positions), f"support radii from the {N_NGB} nearest neighbours (none in the file)"
    if len(positions) <= 2 * N_NGB:  # too few particles to judge: the given supports stand
        return np.asarray(support, dtype=np.float64), None
    median = median_neighbours(positions, support)
    if median < MIN_MEDIAN_NEIGHBOURS:
        note = (
            f"support radii from the {N_NGB} nearest neighbours: the file's enclose a median of "
            f"{median:g} particles (placeholders, as in initial conditions, or a subsampled snapshot)"
        )
        return knn_support(positions), note
    return np.asarray(support, dtype=np.float64), None

"""Smoothing lengths from the particle distribution, for particles that have none or unusable ones.

The support radius of a particle is the distance to its ``N_NGB``-th nearest neighbour (itself
included), the usual SPH choice of a fixed neighbour number (Springel 2005 for Gadget's 32–64; yt and
swiftsimio do the same for dark matter). Snapshots of initial conditions often carry placeholder
smoothing lengths that enclose no neighbour at all, and subsampled snapshots keep the full run's smoothing
lengths, far too small for the particles left: :func:`usable_support` detects both, so the field can still
be drawn.
"""

from __future__ import annotations

import numpy as np

#: neighbours within the support radius
N_NGB = 48
#: below this median neighbour count, a file's smoothing lengths are placeholders
MIN_MEDIAN_NEIGHBOURS = 4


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


def median_neighbours(positions: np.ndarray, support: np.ndarray, sample: int = 2000) -> float:
    """Median number of particles within each particle's support, over a deterministic subsample of
    ``sample`` particles (exact counts among all particles).

    The check only tells placeholders (a median of about 1: each particle alone in its support) from real
    supports (tens of neighbours), so 2000 particles decide it as well as 20000 did, at a tenth of the
    queries; an unbalanced tree builds in half the time and finds the same neighbours (0.26 s against 1.1 s
    for 10⁶ clustered particles).
    """
    from scipy.spatial import cKDTree

    pos = np.asarray(positions, dtype=np.float64)
    idx = np.linspace(0, len(pos) - 1, min(sample, len(pos))).astype(np.int64)
    tree = cKDTree(pos, balanced_tree=False, compact_nodes=False)
    counts = tree.query_ball_point(pos[idx], np.asarray(support)[idx], return_length=True, workers=-1)
    return float(np.median(counts))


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

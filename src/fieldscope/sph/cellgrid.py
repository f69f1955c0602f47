"""Neighbour search for SPH: a small hierarchy of hashed uniform cell grids, one per range of support radii.

Real SPH data has support radii H spanning decades. A single grid whose cell is the largest H makes every
query in the dense regions visit thousands of far particles; one whose cell is the smallest H makes the
large particles span thousands of cells. So particles are binned by H into levels a factor
``LEVEL_RATIO`` = 2 apart (at most ``MAX_LEVELS``, enough for three decades): a query then visits at
most ~50× the particles that overlap it in a level (27 cells of (2H)³ against a sphere of radius H), where
a ratio of 4 visits up to ~400×; each level is a Warp ``HashGrid`` (a counting sort of the
level's particles by hashed cell) with its cell edge equal to the level's largest H, so a query of radius
H_max(level) visits the 27 cells around a point and finds every particle whose support contains it.
Particles are stored sorted by level; ``offsets[L]`` is the first particle of level L.

Each level also has an occupancy map on a coarse lattice over the particles' bounds (:data:`OCCUPANCY`
cells along the longest side): a cell is marked when a particle of the level lies within 1.5 H_L of it,
so a ray piece of length ≤ H_L centred in an unmarked cell has no neighbour of that level and its query
can be skipped (empty-space skipping).
"""

from __future__ import annotations

import numpy as np
import warp as wp

LEVEL_RATIO = 2.0
MAX_LEVELS = 10
OCCUPANCY = 64


def level_of(support: np.ndarray) -> np.ndarray:
    """Level index of each particle: ⌊log_ratio(H / H_min)⌋, the top levels merged into the last."""
    ratio = np.log(support / support.min()) / np.log(LEVEL_RATIO)
    return np.minimum(np.floor(ratio).astype(np.int64), MAX_LEVELS - 1)


class ParticleGrid:
    """The level hierarchy of one particle set on one device.

    Attributes
    ----------
    order
        Permutation putting the particles in level order (host, int64).
    offsets, radii
        Per level: first particle index and query radius (the level's largest H).
    grids
        The Warp hash grids (kept alive here); ``ids`` their handles on the device.
    """

    def __init__(self, positions: np.ndarray, support: np.ndarray, device: str):
        levels = level_of(support)
        self.order = np.argsort(levels, kind="stable")
        counts = np.bincount(levels, minlength=MAX_LEVELS)
        used = [L for L in range(MAX_LEVELS) if counts[L] > 0]
        starts = np.concatenate([[0], np.cumsum(counts)])
        sorted_pos = np.ascontiguousarray(positions[self.order], dtype=np.float32)
        sorted_h = support[self.order]
        self.points = wp.array(sorted_pos, dtype=wp.vec3, device=device)
        self.grids, offsets, radii = [], [], []
        extent = np.ptp(sorted_pos, axis=0) if len(sorted_pos) > 1 else np.ones(3)
        for L in used:
            a, b = int(starts[L]), int(starts[L + 1])
            radius = float(sorted_h[a:b].max())
            # A hash table of about one bucket per particle, at most 128 per axis.
            dims = np.clip(np.ceil(extent / radius), 1, 128).astype(int)
            while np.prod(dims) > max(8 * (b - a), 64) and dims.max() > 1:
                dims = np.maximum(dims // 2, 1)
            grid = wp.HashGrid(int(dims[0]), int(dims[1]), int(dims[2]), device=device)
            grid.build(self.points[a:b], radius)
            self.grids.append(grid)
            offsets.append(a)
            radii.append(radius * (1.0 + 1e-6))  # float32 rounding must never drop a neighbour
        self.ids = wp.array(np.array([g.id for g in self.grids], dtype=np.uint64), dtype=wp.uint64, device=device)
        self.offsets = wp.array(np.array(offsets, dtype=np.int32), dtype=wp.int32, device=device)
        self.radii = wp.array(np.array(radii, dtype=np.float32), dtype=wp.float32, device=device)
        self.levels = len(used)
        self.counts = [int(counts[L]) for L in used]
        self._occupancy(sorted_pos, starts, used, radii, device)

    def _occupancy(self, pos: np.ndarray, starts: np.ndarray, used: list[int], radii: list[float], device: str):
        from scipy.ndimage import maximum_filter

        # The lattice covers everything within 1.5 H_max of a particle: outside it, no level has neighbours.
        pad = 1.5 * max(radii)
        lo = (pos.min(axis=0) if len(pos) else np.zeros(3)) - pad
        extent = (np.ptp(pos, axis=0) if len(pos) else np.zeros(3)) + 2 * pad
        cell = float(extent.max()) / OCCUPANCY
        dims = np.maximum(np.ceil(extent / cell).astype(int), 1)
        maps = []
        for L, radius in zip(used, radii, strict=True):
            a, b = int(starts[L]), int(starts[L + 1])
            idx = np.minimum(((pos[a:b] - lo) / cell).astype(np.int64), dims - 1)
            occ = np.zeros(dims[::-1], dtype=np.uint8)  # [z, y, x]
            occ[idx[:, 2], idx[:, 1], idx[:, 0]] = 1
            reach = int(np.ceil(1.5 * radius / cell)) + 1
            maps.append(maximum_filter(occ, size=2 * reach + 1, mode="constant").ravel())
        self.occupancy = wp.array(np.concatenate(maps), dtype=wp.uint8, device=device)
        self.occupancy_lo = lo
        self.occupancy_cell = cell
        self.occupancy_dims = dims

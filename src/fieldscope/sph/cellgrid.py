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

from .. import device as devices
from ..arrays import column_ptp, column_range

LEVEL_RATIO = 2.0
#: Particles written at a time into a cell table's records.
CHUNK = 1 << 20
MAX_LEVELS = 10
OCCUPANCY = 64


def level_of(support: np.ndarray) -> np.ndarray:
    """Level index of each particle: ⌊log_ratio(H / H_min)⌋, the top levels merged into the last."""
    ratio = np.log(support / support.min()) / np.log(LEVEL_RATIO)
    return np.minimum(np.floor(ratio), MAX_LEVELS - 1).astype(np.int8)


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
        self.points = devices.allocate(
            len(sorted_pos),
            "the particles' neighbour grid",
            device,
            lambda: wp.array(sorted_pos, dtype=wp.vec3, device=device),
        )
        self.grids, offsets, radii = [], [], []
        extent = column_ptp(sorted_pos) if len(sorted_pos) > 1 else np.ones(3)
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
        lo = column_range(pos)[0] - pad
        extent = column_ptp(pos) + 2 * pad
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


# --------------------------------------------------------------------------- dense cell tables
#: Largest number of cells of one level's dense table; a level that would need more gets larger cells.
MAX_TABLE_CELLS = 1 << 24
#: A level's table holds at most this many cells per particle of the level (above :data:`MIN_TABLE_CELLS`):
#: a few small particles spread over a big box would otherwise get millions of empty cells (a clustered
#: 10⁷ set had 9 cells, 37 bytes of table and 110 of importance, per particle), where larger cells only
#: add candidates to a sample of the level.
CELLS_PER_PARTICLE = 16
MIN_TABLE_CELLS = 1 << 20
#: Empty cells around each level's particles, so the cells next to a free surface exist (and see it).
PAD = 2


Particle = wp.types.vector(length=8, dtype=wp.float32)


@wp.struct
class CellData:
    """Particles counting-sorted into a dense row-major cell table per level, shuffled within each cell.

    Table coordinates are world coordinates permuted by ``perm`` (rows run along the world axis
    ``perm[0]``). Level L's cells have edge ``cell[L]`` ≥ its largest support ``reach[L]``, origin
    ``origin[L]`` and ``dims[L]`` cells (table coordinates); cell (i, j, k) of level L holds the particles
    ``starts[base[L] + c]`` up to ``starts[base[L] + c + 1]`` with c = (k·ny + j)·nx + i, so the cells
    i0..i1 of one row are the contiguous run ``starts[base + row + i0] .. starts[base + row + i1 + 1]``.
    """

    # Per particle, one 32-byte record (a random draw touches one cache line, not six arrays):
    # (x, y, z, 1/H, m_j A_j / ρ_j, m_j / ρ_j, phase index, A_j); A_j is what the importance bins.
    p: wp.array(dtype=Particle)
    starts: wp.array(dtype=wp.int32)
    # Which cells have a particle in their 27-neighbourhood (a few per cent of them), one bit each, and the
    # number of such cells before each 32-bit word: a cell's place in the per-cell arrays that only those
    # cells have (importance, typical value) is a rank (:func:`near_slot`), 1/4 byte a cell.
    near_bits: wp.array(dtype=wp.uint32)
    near_rank: wp.array(dtype=wp.int32)
    base: wp.array(dtype=wp.int32)
    dims: wp.array(dtype=wp.vec3i)
    origin: wp.array(dtype=wp.vec3)
    cell: wp.array(dtype=wp.float32)
    reach: wp.array(dtype=wp.float32)
    perm: wp.vec3i  # world axes of table axes 0 (rows), 1, 2
    levels: int
    phases: int  # phases drawn with their own transfer function (1: one field for all particles)
    shepard: int
    lo: wp.vec3
    hi: wp.vec3


def table_axes(axis: int) -> tuple[int, int, int]:
    """The world axes of a cell table's axes: world axis ``axis`` varies fastest, so rows run along it."""
    return (axis, (axis + 1) % 3, (axis + 2) % 3)


def table_plan(positions: np.ndarray, support: np.ndarray, axis: int = 0) -> list:
    """Each support level's table of :class:`CellTable` (rows along world axis ``axis``) before any particle
    is placed: ``(level, particles, (cell edge, cell counts, float32 origin))``. A pass over the particles, a
    level at a time; what the tables will hold, so their memory is known before they are built
    (:func:`fieldscope.render.memory.cell_table_bytes`)."""
    levels = level_of(support)
    perm = table_axes(axis)
    plan = []
    for L in np.unique(levels):
        mask = levels == L
        plan.append(
            (int(L), int(np.count_nonzero(mask)), _level_shape(_table_coords(positions, mask, perm), support[mask]))
        )
    return plan


def _table_coords(positions: np.ndarray, which, perm) -> np.ndarray:
    """The positions of the particles ``which`` (index or mask) in table axis order ``perm``, float32."""
    first = positions[which, perm[0]]
    p = np.empty((len(first), 3), np.float32)
    p[:, 0] = first
    for k in (1, 2):  # a column at a time: no (n, 3) temporaries
        p[:, k] = positions[which, perm[k]]
    return p


def _level_shape(p: np.ndarray, support: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Cell edge, cell counts and float32 origin of the table of one level's particles ``p`` (table
    coordinates) with supports ``support``."""
    p_lo, p_hi = column_range(p)
    extent = np.maximum(p_hi - p_lo, 0.0).astype(np.float64)
    cell = float(support.max())
    n = np.maximum(np.ceil(extent / cell), 1).astype(np.int64) + 2 * PAD
    while np.prod(n) > max(MIN_TABLE_CELLS, min(MAX_TABLE_CELLS, CELLS_PER_PARTICLE * len(p))):
        cell *= 1.25
        n = np.maximum(np.ceil(extent / cell), 1).astype(np.int64) + 2 * PAD
    return cell, n, (p_lo - PAD * cell).astype(np.float32)


class CellTable:
    """Dense per-level cell tables over the levels of :func:`level_of` (host side, built once per field).

    A uniform grid whose cell edge is the support radius is what the stochastic renderer needs (Piochowiak
    et al. 2020, §4): the cells around a sample hold every particle that reaches it, each cell's particles
    are contiguous, and shuffling them once makes any run of them a uniform random subset. Unlike
    :class:`ParticleGrid` (hashed), the table is explicit, so a kernel can count a cell's particles and jump
    to the k-th one.

    Attributes
    ----------
    order
        Particle index of each table slot (host, int32): level, then cell, then a fixed random shuffle.
    starts, base, dims, origin, cell, reach
        The :class:`CellData` tables (host numpy arrays).
    """

    def __init__(self, positions: np.ndarray, support: np.ndarray, axis: int = 0, seed: int = 0, plan=None):
        rng = np.random.default_rng(seed)
        levels = level_of(support)
        self.perm = table_axes(axis)
        self.order = np.empty(len(positions), np.int32)  # particle counts stay below 2³¹ (MAX_ELEMENTS)
        # Each level's table first (so the starts of all levels fill one array), then its particles: one
        # level's temporaries at a time.
        plan = table_plan(positions, support, axis) if plan is None else plan
        used = [level for level, _, _ in plan]
        plans = [shape for _, _, shape in plan]
        self.starts = np.empty(sum(int(np.prod(n)) + 1 for _, n, _ in plans), np.int32)
        self.base = np.zeros(len(plans), np.int32)
        near, first = [], 0
        for level, (L, (cell, n, lo)) in enumerate(zip(used, plans, strict=True)):
            base = int(self.base[level])
            if level + 1 < len(plans):
                self.base[level + 1] = base + int(np.prod(n)) + 1
            idx = np.flatnonzero(levels == L)
            p = _table_coords(positions, idx, self.perm)
            # The same float32 arithmetic as the kernels, so host and device agree on every particle's cell.
            inv = np.float32(1.0) / np.float32(cell)
            cid = np.zeros(len(idx), np.int64)
            for k in (2, 1, 0):
                cid *= int(n[k])
                cid += np.minimum(np.floor((p[:, k] - lo[k]) * inv).astype(np.int64), int(n[k]) - 1)
            del p
            shuffle = np.lexsort((rng.random(len(idx)), cid))
            self.order[first : first + len(idx)] = idx[shuffle]
            cid = cid[shuffle]
            del shuffle
            occupied = cid[np.concatenate([[True], cid[1:] != cid[:-1]])]
            near.append(base + _near_cells(occupied, n))
            counts = np.bincount(cid, minlength=int(np.prod(n)))
            del cid
            starts = self.starts[base : base + len(counts) + 1]
            starts[0] = 0
            np.cumsum(counts, out=starts[1:])
            starts += first
            first += len(idx)
        self.dims = np.array([n for _, n, _ in plans], dtype=np.int32)
        self.origin = np.array([lo for _, _, lo in plans], dtype=np.float32)
        self.cell = np.array([cell for cell, _, _ in plans], dtype=np.float32)
        # float32 rounding must never drop a neighbour
        self.reach = np.array([float(support[levels == L].max()) * (1.0 + 1e-5) for L in used], dtype=np.float32)
        self.levels = len(plans)
        # The cells with a particle in their 27-neighbourhood, per level (the others need no importance pass),
        # as a bit set with a rank per word (:attr:`CellData.near_bits`).
        self.near = [x.astype(np.int32) for x in near]
        self.near_first = np.concatenate([[0], np.cumsum([len(x) for x in near])]).astype(np.int64)
        words = -(-len(self.starts) // 32)
        flags = np.zeros(32 * words, dtype=bool)
        for cells_near in self.near:
            flags[cells_near] = True
        self.near_bits = np.packbits(flags, bitorder="little").view(np.uint32)
        del flags
        self.near_rank = np.zeros(words, np.int32)
        np.cumsum(np.bitwise_count(self.near_bits[:-1]), out=self.near_rank[1:])

    def near_on(self, device: str) -> list:
        """:attr:`near` per level on ``device`` (uploaded once)."""
        cache = self.__dict__.setdefault("_near_arrays", {})
        if device not in cache:
            cache[device] = [wp.array(x, dtype=wp.int32, device=device) for x in self.near]
        return cache[device]

    @property
    def near_count(self) -> int:
        """Number of cells with a particle in their neighbourhood: the length of the per-cell arrays."""
        return int(self.near_first[-1])

    def data(self, positions, support, weights, value, phase, phases: int, shepard: bool, bounds, device: str):
        """The device :class:`CellData` of per-particle arrays given in the original particle order;
        ``weights(index)`` gives the interpolation weights (a_j, w_j) of the particles ``index``."""
        rec = np.empty((len(self.order), 8), dtype=np.float32)
        for start in range(0, len(rec), CHUNK):  # a piece at a time: no float64 copy of every column
            o = self.order[start : start + CHUNK]
            piece = rec[start : start + CHUNK]
            piece[:, :3] = positions[o]
            piece[:, 3] = 1.0 / support[o]
            piece[:, 4], piece[:, 5] = weights(o)
            piece[:, 6] = np.asarray(phase)[o]
            piece[:, 7] = np.asarray(value)[o]
        c = CellData()
        c.p = devices.allocate(
            len(rec), "the particles' cell table", device, lambda: devices.upload(rec, Particle, device)
        )
        c.perm = wp.vec3i(*self.perm)
        c.starts = devices.upload(self.starts, wp.int32, device)
        c.near_bits = devices.upload(self.near_bits, wp.uint32, device)
        c.near_rank = devices.upload(self.near_rank, wp.int32, device)
        c.base = wp.array(self.base, dtype=wp.int32, device=device)
        c.dims = wp.array(self.dims, dtype=wp.vec3i, device=device)
        c.origin = wp.array(self.origin, dtype=wp.vec3, device=device)
        c.cell = wp.array(self.cell, dtype=wp.float32, device=device)
        c.reach = wp.array(self.reach, dtype=wp.float32, device=device)
        c.levels = self.levels
        c.phases = int(phases)
        c.shepard = 1 if shepard else 0
        c.lo = wp.vec3(*map(float, bounds[0]))
        c.hi = wp.vec3(*map(float, bounds[1]))
        return c


#: Device uploads of one field's cell data kept at once (one per view axis and variant): a viewer renders
#: many frames of one field, turning it now and then.
CELL_DATA_KEPT = 4


def cell_table(field, axis: int = 0) -> tuple[CellTable, float]:
    """The :class:`CellTable` of an :class:`~fieldscope.fields.sph.SphField` with rows along world axis
    ``axis``, built once per field and axis (kept on the field); returns the table and the seconds its build
    took (the stochastic renderer reports them as preprocessing)."""
    import time

    def build():
        t0 = time.perf_counter()
        table = CellTable(field.positions, field.support, axis=axis, plan=cell_table_plan(field, axis))
        return table, time.perf_counter() - t0

    return field.prepared("cell table", ("cell table", axis), build)


def cell_table_plan(field, axis: int = 0) -> list:
    """:func:`table_plan` of an SPH field (kept on it: the memory check reads it before the table is built)."""
    return field.prepared(
        "cell table", ("cell table plan", axis), lambda: table_plan(field.positions, field.support, axis)
    )


def cell_data(field, device: str, multiphase: bool = False, shepard: bool = False, axis: int = 0) -> CellData:
    """The :class:`CellData` of an SPH field's selected field on ``device`` (rows along world axis ``axis``;
    one phase per transfer function if ``multiphase``); the last :data:`CELL_DATA_KEPT` are kept on the field."""
    phases = len(field.phase_ids()) if multiphase else 1
    key = ("cell data", field.name, device, phases, bool(shepard), axis)
    kept = [k for k in field.__dict__.get("_prepared", {}) if k[0] == "cell data" and k != key]
    if len(kept) >= CELL_DATA_KEPT and key not in field.__dict__.get("_prepared", {}):
        field.forget(lambda k: k == kept[0])

    def build():
        table, _ = cell_table(field, axis)
        values, index = field.particle_field(device), field.phase_index()

        def weights(o):
            return field.interpolation_weights(device, o)

        return table.data(field.positions, field.support, weights, values, index, phases, shepard, field.bounds, device)

    return field.prepared("cell data", key, build)


def _near_cells(cells: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """Indices of the cells within one cell (27-neighbourhood) of the given ones, in a table of ``dims``,
    sorted: the occupied cells' mask grown by one cell along each axis in turn (a box neighbourhood is
    separable), a byte a cell (a list of every neighbour of every occupied cell took 27 × 8 × 3 bytes each)."""
    near = np.zeros(int(np.prod(dims)), dtype=bool)
    near[cells] = True
    near = near.reshape(int(dims[2]), int(dims[1]), int(dims[0]))  # cell (k·ny + j)·nx + i at [k, j, i]
    for axis in range(3):
        grown = near.copy()
        lower = [slice(None)] * 3
        upper = [slice(None)] * 3
        lower[axis], upper[axis] = slice(None, -1), slice(1, None)
        grown[tuple(upper)] |= near[tuple(lower)]
        grown[tuple(lower)] |= near[tuple(upper)]
        near = grown
    return np.flatnonzero(near)


@wp.func
def table_coords(c: CellData, x: wp.vec3) -> wp.vec3:
    """World coordinates ``x`` in the table's axis order."""
    return wp.vec3(x[c.perm[0]], x[c.perm[1]], x[c.perm[2]])


@wp.func
def cell_box(c: CellData, level: int, lo: wp.vec3, hi: wp.vec3) -> wp.spatial_vector:
    """Cell index ranges (i0, j0, k0, i1, j1, k1) of level ``level`` covering the world box [lo, hi], clamped to
    the table; i1 < i0 when the box misses it. (Returned as one vector: tuple-returning functions are slow
    in hot loops.)"""
    n = c.dims[level]
    org = c.origin[level]
    inv = 1.0 / c.cell[level]
    a = (table_coords(c, lo) - org) * inv
    b = (table_coords(c, hi) - org) * inv
    out = wp.spatial_vector(0.0, 0.0, 0.0, -1.0, -1.0, -1.0)
    if b[0] >= 0.0 and b[1] >= 0.0 and b[2] >= 0.0:
        if a[0] < float(n[0]) and a[1] < float(n[1]) and a[2] < float(n[2]):
            out = wp.spatial_vector(
                wp.max(wp.floor(a[0]), 0.0),
                wp.max(wp.floor(a[1]), 0.0),
                wp.max(wp.floor(a[2]), 0.0),
                wp.min(wp.floor(b[0]), float(n[0] - 1)),
                wp.min(wp.floor(b[1]), float(n[1] - 1)),
                wp.min(wp.floor(b[2]), float(n[2] - 1)),
            )
    return out


@wp.func
def cell_index(c: CellData, level: int, p: wp.vec3) -> int:
    """Index (into per-cell arrays) of level ``level``'s cell holding ``p``, or −1 outside the table."""
    n = c.dims[level]
    q = (table_coords(c, p) - c.origin[level]) * (1.0 / c.cell[level])
    i = int(wp.floor(q[0]))
    j = int(wp.floor(q[1]))
    k = int(wp.floor(q[2]))
    out = int(-1)
    if i >= 0 and j >= 0 and k >= 0 and i < n[0] and j < n[1] and k < n[2]:
        out = c.base[level] + (k * n[1] + j) * n[0] + i
    return out


@wp.func
def near_slot(bits: wp.array(dtype=wp.uint32), rank: wp.array(dtype=wp.int32), ci: int) -> int:
    """Place of cell ``ci`` among the cells with a particle in their neighbourhood (the index into their
    per-cell arrays), or −1 for any other cell. Takes the bit set and ranks, not the ``CellData``: a struct
    argument is copied at every call on the CPU."""
    word = bits[ci >> 5]
    bit = wp.uint32(1) << wp.uint32(ci & 31)
    out = int(-1)
    if (word & bit) != wp.uint32(0):
        out = rank[ci >> 5] + wp.bit_count(word & (bit - wp.uint32(1)))
    return out

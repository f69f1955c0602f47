"""A phase-space sheet read over the ranks by its Lagrangian blocks (Kaehler 2018's 8³-cube blocks).

Each rank reads about 1/N of the dark-matter particles by hyperslabs. Every particle goes, by its ID's place
on the Lagrangian lattice, to the rank that assembles each block it is a corner of (block b to rank b mod N;
a block's BLOCK_SIDE³ particles, :data:`~fieldscope.fields.tetra.BLOCK_SIDE`, include the next block's first layer),
which computes the block's bounding box; every rank then has every block's box. Each block then goes to
every rank whose box its box meets (periodic images included), so a rank holds every tetrahedron whose
bounds touch its box, a block at a time, and draws its box as one process draws it: its
:class:`~fieldscope.fields.sheet.SheetField` holds those blocks (:class:`~fieldscope.fields.sheet.HeldBlocks`)
with the whole sheet's bounds, block boxes and density sample (the sampled cubes' corners gathered from the
ranks assembling them).

Read this way: SWIFT, Gadget and Arepo HDF5 dark matter with IDs on an n³ lattice and one mass, drawn by
``psea`` or ``psea-exact`` as density; anything else a sheet needs is checked as one process checks it, and
a file that fails is read whole by every rank (whose read says why).
"""

from __future__ import annotations

import functools
import time

import numpy as np

from ..fields.tetra import BLOCK, BLOCK_SIDE
from ..render.integrators.psea_plan import CLIP_MARGIN
from .decompose import SAMPLE, decompose
from .exchange import exchange

#: The renderers a rank's blocks suffice for.
SHEET_RENDERERS = {"psea", "psea-exact"}


def sheet_shares(comm, mine, n: int, meta: dict, stages):
    """The rank's sheet (its blocks) and the tree from ``mine``, this rank's share of the ``n`` dark-matter
    particles (an :class:`~fieldscope.fields.sph.SphField` with IDs), or ``None`` where the file is not a
    sheet read so (every rank then reads it whole). ``meta`` is the share's (the bytes read); ``stages(t_ghosts,
    t_send)`` this rank's stage seconds."""
    from mpi4py import MPI

    from ..fields.sheet import HeldBlocks, SheetField

    side = round(n ** (1.0 / 3.0))
    lattice = _lattice_index(comm, mine, n, side)
    masses = np.asarray(mine.masses, np.float64)
    lowest, highest = (
        comm.allreduce(float(masses.min(initial=np.inf)), MPI.MIN),
        comm.allreduce(float(masses.max(initial=-np.inf)), MPI.MAX),
    )
    first = comm.bcast(float(masses[0]) if comm.rank == 0 and len(masses) else None, root=0)
    equal = first is not None and max(abs(lowest - first), abs(highest - first)) <= 1e-8 + 1e-6 * abs(first)
    if not comm.allreduce(lattice is not None and equal, MPI.LAND):
        return None
    box = None if mine.box is None else float(mine.box[0])
    positions = np.asarray(mine.positions, np.float64)
    if box is None and "sheet_box" in mine.meta:
        lo, box = mine.meta["sheet_box"]["lo"], mine.meta["sheet_box"]["size"]
        positions = np.mod(positions - lo, box)
    cubes = side if box is not None else side - 1
    per_side = -(-cubes // BLOCK)
    # Every block assembled whole on the rank b mod N.
    entry, block, at = _corners(lattice, side, per_side, box is not None)
    order = np.argsort(block % comm.size, kind="stable")
    entry, block, at = entry[order], block[order], at[order]
    sent = {"positions": positions[entry], "block": block, "at": at.astype(np.int32)}
    got = exchange(comm, sent, np.arange(len(entry)), (block % comm.size).astype(np.int32))
    del sent, entry, block, at
    owned = np.unique(got["block"])
    slot = np.searchsorted(owned, got["block"]) * BLOCK_SIDE**3 + got["at"]
    complete = len(slot) == len(owned) * BLOCK_SIDE**3 and np.all(np.bincount(slot, minlength=len(slot)) == 1)
    if not comm.allreduce(bool(complete), MPI.LAND):
        return None  # IDs repeated or missing: one process's read names it
    particles = np.empty((len(owned) * BLOCK_SIDE**3, 3))
    particles[slot] = got.pop("positions")
    del got, slot
    bounds = _bounds(comm, positions, box)
    units = {"length": mine.length_units, "density": mine.field_units.get("density", "")}
    meta = {"part": mine.part, **{k: meta[k] for k in ("bytes_read", "rank_bytes_read")}}  # a sheet's, as one process's
    empty = np.zeros((per_side**3, 3))
    blocks = HeldBlocks(side, owned, per_side, bounds, empty, empty, np.zeros(0))
    assembled = SheetField(particles, first, box, units, mine.source, meta, blocks)
    lo, hi = _block_bounds(comm, assembled)
    sample = assembled.density_sample(functools.partial(_gathered_corners, comm, assembled, per_side=per_side))
    t_ghosts = time.perf_counter()
    domain = np.stack([np.zeros(3), np.full(3, box)]) if box is not None else bounds
    stride = max(1, n // SAMPLE)
    tree = decompose(np.concatenate(comm.allgather(positions[::stride])), domain, comm.size)
    del positions
    index, rank = _block_ranks(tree, lo[owned], hi[owned], box, _margin(bounds))
    t_send = time.perf_counter()
    held = exchange(comm, {"block": owned, "particles": particles.reshape(len(owned), -1, 3)}, index, rank)
    del assembled, particles
    meta["rank_stages"] = stages(t_ghosts, t_send)
    blocks = HeldBlocks(side, held["block"], per_side, bounds, lo, hi, sample)
    field = SheetField(held["particles"].reshape(-1, 3), first, box, units, mine.source, meta, blocks)
    return field, tree


def blocks_meeting(sheet, tree, rank: int) -> np.ndarray:
    """The Lagrangian blocks of a whole ``sheet`` that ``rank``'s leaf of ``tree`` needs (as
    :func:`sheet_shares` sends them)."""
    from ..render.integrators.psea_plan import block_bounds

    lo, hi, _ = block_bounds(sheet, "cpu")
    index, ranks = _block_ranks(tree, lo, hi, sheet.box, _margin(sheet.bounds))
    return index[ranks == rank]


def _margin(bounds: np.ndarray) -> float:
    """How far past a leaf's box a block still counts as meeting it: twice the renderer's clip margin."""
    return 2.0 * CLIP_MARGIN * float(np.ptp(bounds, axis=0).max())


def _block_ranks(tree, lo: np.ndarray, hi: np.ndarray, box: float | None, margin: float):
    """``(index, rank)`` pairs, sorted by rank: each block (boxes ``lo``–``hi``) to every rank whose leaf box
    it meets, as the renderer's plan culls a block against a clip box (:mod:`fieldscope.render.integrators.
    psea_plan`: in a periodic box each of its images, clipped to the box), with ``margin`` to spare."""
    shifts = [np.zeros(3)] if box is None else np.array(np.meshgrid(*[[-box, 0.0, box]] * 3)).T.reshape(-1, 3)
    meets = np.zeros((len(tree.leaves()), len(lo)), bool)
    for shift in shifts:
        a, b = lo + shift, hi + shift
        if box is not None:
            inside = np.all((a < box) & (b > 0.0), axis=1)
            a, b = np.clip(a, 0.0, box), np.clip(b, 0.0, box)
        else:
            inside = np.ones(len(lo), bool)
        for leaf in tree.leaves():
            near = np.all((a < np.asarray(leaf.hi) + margin) & (b > np.asarray(leaf.lo) - margin), axis=1)
            meets[leaf.rank] |= inside & near
    rank, index = np.nonzero(meets)  # rank-major, blocks in order
    return index.astype(np.int64), rank.astype(np.int32)


def _lattice_index(comm, mine, n: int, side: int) -> np.ndarray | None:
    """Each particle's flat place on the Lagrangian lattice, x slowest (``id − base = (i n + j) n + k``, or x
    fastest with the ``lagrangian="kji"`` option), base the smallest ID of all; ``None`` where the IDs
    cannot be one (no IDs, not n³ particles, IDs out of range)."""
    from mpi4py import MPI

    ids = mine.ids
    has = ids is not None and side**3 == n and side >= 2
    if not comm.allreduce(bool(has), MPI.LAND):
        return None
    ids = np.asarray(ids, np.int64)
    base = comm.allreduce(int(ids.min(initial=np.iinfo(np.int64).max)), MPI.MIN)
    place = ids - base
    if not comm.allreduce(bool(np.all((place >= 0) & (place < n))), MPI.LAND):
        return None
    if mine.meta.get("lagrangian", "ijk") == "kji":
        k, j, i = np.unravel_index(place, (side,) * 3)
        place = (i * side + j) * side + k
    return place


def _corners(place: np.ndarray, side: int, per_side: int, periodic: bool):
    """Every (particle, block, place in the block) where a particle is one of a block's BLOCK_SIDE³
    particles (as :meth:`~fieldscope.fields.sheet.SheetField.keeping` lays them out: block b's a-th layer is
    lattice layer b·BLOCK + a, wrapped on a periodic lattice, clamped at an open one's last): ``(entry
    particle, flat block, flat place)``, each from the product of the three axes' (block, layer) pairs."""
    t = np.arange(per_side * BLOCK_SIDE)  # (b, a) flattened as b · BLOCK_SIDE + a
    layer = (t // BLOCK_SIDE) * BLOCK + t % BLOCK_SIDE
    layer = np.mod(layer, side) if periodic else np.minimum(layer, side - 1)
    order = np.argsort(layer, kind="stable")
    starts = np.searchsorted(layer[order], np.arange(side + 1))
    ijk = np.unravel_index(place, (side,) * 3)
    count = [starts[x + 1] - starts[x] for x in ijk]
    total = count[0] * count[1] * count[2]
    entry = np.repeat(np.arange(len(place)), total)
    r = np.arange(int(total.sum())) - np.repeat(np.cumsum(total) - total, total)
    c1, c2 = np.repeat(count[1], total), np.repeat(count[2], total)
    pick = [r // (c1 * c2), (r // c2) % c1, r % c2]
    q = [order[starts[ijk[axis]][entry] + pick[axis]] for axis in range(3)]
    block = ((q[0] // BLOCK_SIDE) * per_side + q[1] // BLOCK_SIDE) * per_side + q[2] // BLOCK_SIDE
    at = ((q[0] % BLOCK_SIDE) * BLOCK_SIDE + q[1] % BLOCK_SIDE) * BLOCK_SIDE + q[2] % BLOCK_SIDE
    return entry, block, at


def _bounds(comm, positions: np.ndarray, box: float | None) -> np.ndarray:
    """The whole sheet's bounds: the box, or the particles' extent over all ranks."""
    from mpi4py import MPI

    if box is not None:
        return np.array([[0.0] * 3, [box] * 3])
    lo, hi = np.empty(3), np.empty(3)
    comm.Allreduce(np.ascontiguousarray(positions.min(axis=0, initial=np.inf)), lo, op=MPI.MIN)
    comm.Allreduce(np.ascontiguousarray(positions.max(axis=0, initial=-np.inf)), hi, op=MPI.MAX)
    return np.stack([lo, hi])


def _block_bounds(comm, assembled) -> tuple[np.ndarray, np.ndarray]:
    """Every block's bounding box, each computed (on the CPU, as one process computes them) by the rank that
    assembled it."""
    from mpi4py import MPI

    from ..render.integrators.psea_plan import block_bounds

    lo, hi, _ = block_bounds(assembled, "cpu", held=True)
    out_lo, out_hi = np.empty_like(lo), np.empty_like(hi)
    comm.Allreduce(np.ascontiguousarray(lo), out_lo, op=MPI.MIN)
    comm.Allreduce(np.ascontiguousarray(hi), out_hi, op=MPI.MAX)
    return out_lo, out_hi


def _gathered_corners(comm, assembled, pick: np.ndarray, per_side: int) -> np.ndarray:
    """:meth:`~fieldscope.fields.sheet.SheetField.cube_vertices` of the cubes ``pick`` of the whole sheet,
    each answered by the rank that assembled its block, on every rank."""
    m = assembled.n if assembled.box is not None else assembled.n - 1
    ijk = np.stack(np.unravel_index(pick, (m,) * 3), axis=1) // BLOCK
    block = (ijk[:, 0] * per_side + ijk[:, 1]) * per_side + ijk[:, 2]
    mine = np.flatnonzero(block % comm.size == comm.rank)
    parts = comm.allgather((mine, assembled.cube_vertices(pick[mine])))
    out = np.empty((len(pick), 6, 4, 3))
    for where, corners in parts:
        out[where] = corners
    return out

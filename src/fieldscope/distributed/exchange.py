"""Sending particles to the ranks that need them: each to the owner of the box holding its centre, and as a
ghost to every other rank whose box its support reaches (so each rank's field is complete inside its box).

A rank starts from its share of the file (:func:`share`: about 1/N of the rows of every dataset, read by
hyperslabs) and ends with the particles of its domain plus its ghosts; one ``Alltoallv`` per array moves
them, so no rank ever holds the whole file.
"""

from __future__ import annotations

import numpy as np

from .decompose import Node

#: How much further than its support (relative to it, and to the whole box's extent) a particle counts as
#: reaching a box: renderers place their samples and particles in float32 (relative rounding ~6e-8), so a
#: sample that the clip gives to a box may lie a rounding outside it, where a support that just misses the
#: box in float64 still reaches it (without the margin: errors of 1e-5 in an exact DVR at a domain face).
GHOST_MARGIN = 1e-5


def owners(tree: Node, positions: np.ndarray) -> np.ndarray:
    """The rank whose leaf holds each centre (a point on a split plane belongs to its upper side)."""
    out = np.empty(len(positions), dtype=np.int32)

    def walk(node: Node, index: np.ndarray) -> None:
        if node.axis is None:
            out[index] = node.rank
            return
        upper = positions[index, node.axis] >= node.at
        walk(node.lower, index[~upper])
        walk(node.upper, index[upper])

    walk(tree, np.arange(len(positions)))
    return out


def destinations(
    tree: Node, positions: np.ndarray, support: np.ndarray, box=None, reach: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """``(index, rank)`` pairs: every particle once to its owner, and to each other rank whose box its
    support sphere, grown by ``reach`` (field units) and :data:`GHOST_MARGIN`, meets (a ghost there); in a
    periodic ``box`` (its edge lengths), a sphere's periodic images count too (the ghost keeps its place in
    the box: the rank's field makes the images). Sorted by rank, then index.

    ``reach`` is how far outside its box a rank samples the field: a ray segment the box's face cuts keeps
    the sample of the whole segment (:func:`fieldscope.render.integrators.common.segment`), up to one ray
    step outside. Each sphere goes down the tree into the children it meets (:mod:`.reach`, a kernel on all
    cores): ~2 log₂ N box tests a particle, not N."""
    from .reach import reached

    extent = float(np.max(np.asarray(tree.hi, np.float64) - np.asarray(tree.lo, np.float64)))
    counts, ranks = reached(tree, positions, support, 1.0 + GHOST_MARGIN, GHOST_MARGIN * extent + reach, box)
    # 32-bit rows (a share holds fewer than 2³¹ particles): the pairs cost 8 bytes each, not 12.
    index = np.repeat(np.arange(len(positions), dtype=np.int32), counts)
    del counts
    order = np.argsort(ranks, kind="stable")  # rank-major; within a rank the particles stay in order
    return index[order], ranks[order]


def exchange(comm, arrays: dict, index: np.ndarray, rank: np.ndarray) -> dict:
    """Send row ``index[i]`` of every array to rank ``rank[i]`` (pairs sorted by rank) and return the rows
    this rank receives, by name, in the senders' rank order. The arrays are taken out of ``arrays`` as they
    go, so a caller holding them nowhere else frees each one once it is sent."""
    counts = np.bincount(rank, minlength=comm.size).astype(np.int64)
    received = np.asarray(comm.alltoall(counts.tolist()), dtype=np.int64)
    row_bytes = sum(np.asarray(v).itemsize * int(np.prod(np.shape(v)[1:], dtype=np.int64)) for v in arrays.values())
    _check_every_rank(comm, int(received.sum()) * row_bytes, f"rank {comm.rank}'s domain and ghosts")
    out = {}
    for name in list(arrays):
        values = np.asarray(arrays.pop(name))
        per_row = int(np.prod(values.shape[1:], dtype=np.int64))
        send = np.ascontiguousarray(values[index])
        recv = np.empty((int(received.sum()), *values.shape[1:]), dtype=values.dtype)
        comm.Alltoallv(
            [send.reshape(-1), (counts * per_row, _displacements(counts) * per_row)],
            [recv.reshape(-1), (received * per_row, _displacements(received) * per_row)],
        )
        out[name] = recv
    return out


def _check_every_rank(comm, need: int, what: str) -> None:
    """:func:`~fieldscope.render.memory.check_memory` on every rank, failing on all of them when one fails
    (a rank that stopped alone would leave the others waiting in the exchange)."""
    from ..errors import ResourceError
    from ..render.memory import check_memory

    try:
        check_memory(need, "cpu", what)
        message = None
    except ResourceError as e:
        message = str(e)
    failed = [m for m in comm.allgather(message) if m is not None]
    if failed:
        raise ResourceError(message or failed[0])


def _displacements(counts: np.ndarray) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)


def share(n: int, rank: int, size: int) -> tuple[int, int]:
    """Rows [a, b) of ``n`` that ``rank`` of ``size`` reads: contiguous, within one row of n / size."""
    return rank * n // size, (rank + 1) * n // size

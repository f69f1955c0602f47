"""Under ``mpirun``: each rank reads its share of a snapshot by hyperslabs, the particles go to their box's
owner and, as ghosts, to every box their support reaches; checked against the whole file read by each rank
(for the check only). ``python -m tests.distributed.exchange_check FILE``; exits non-zero on a failure."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

from fieldscope.distributed.decompose import decompose
from fieldscope.distributed.exchange import destinations, exchange, owners, share
from fieldscope.io.sph_formats import read_gadget_hdf5


def main(path: str) -> None:
    comm = MPI.COMM_WORLD
    path = Path(path)
    whole = read_gadget_hdf5(path)
    n = len(whole.positions)
    a, b = share(n, comm.rank, comm.size)
    mine = read_gadget_hdf5(path, rows=(a, b))
    assert "smoothing" not in mine.meta, mine.meta.get("smoothing")
    assert mine.meta["bytes_read"] <= 2.0 * whole.meta["bytes_read"] / comm.size
    lo, hi = np.empty(3), np.empty(3)
    comm.Allreduce(np.ascontiguousarray(mine.bounds[0], np.float64), lo, op=MPI.MIN)
    comm.Allreduce(np.ascontiguousarray(mine.bounds[1], np.float64), hi, op=MPI.MAX)
    sample = np.concatenate(comm.allgather(mine.positions[::10]))
    tree = decompose(sample, [lo, hi], comm.size)
    ids = np.arange(a, b)
    index, rank = destinations(tree, mine.positions, mine.support)
    got = exchange(comm, {"ids": ids, "x": mine.positions, "h": mine.support}, index, rank)
    # Owned: exactly the particles whose centre the leaf holds; every particle owned once over all ranks.
    owner = owners(tree, whole.positions)
    owned = np.sort(got["ids"][owners(tree, got["x"]) == comm.rank])
    np.testing.assert_array_equal(owned, np.flatnonzero(owner == comm.rank))
    assert comm.allreduce(len(owned)) == n
    # Ghosts: exactly the others whose support meets the box; rows arrive whole.
    leaf = tree.leaf(comm.rank)
    gap = np.maximum(np.maximum(np.subtract(leaf.lo, whole.positions), whole.positions - np.asarray(leaf.hi)), 0)
    reach = np.einsum("ij,ij->i", gap, gap) < np.asarray(whole.support, np.float64) ** 2
    ghosts = np.sort(got["ids"][owners(tree, got["x"]) != comm.rank])
    np.testing.assert_array_equal(ghosts, np.flatnonzero(reach & (owner != comm.rank)))
    np.testing.assert_array_equal(got["x"], whole.positions[got["ids"]])
    np.testing.assert_array_equal(got["h"], whole.support[got["ids"]])


if __name__ == "__main__":
    main(sys.argv[1])

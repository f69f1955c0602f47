"""Under ``mpirun``: the distributed percentiles and medians equal NumPy's of the gathered values, bit for bit
(duplicates, empty ranks, uneven shares). ``python -m tests.distributed.statistics_check``."""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

from fieldscope.distributed import statistics


def main() -> None:
    comm = MPI.COMM_WORLD
    rng = np.random.default_rng(comm.rank)
    for trial in range(6):
        n = [0, 5, 20000, 123457, 7, 3][(trial + comm.rank) % 6]
        v = rng.lognormal(size=n) if trial % 2 else np.round(rng.normal(size=n), 1)  # duplicates
        every = np.concatenate(comm.allgather(v))
        for qs in ((1.0, 99.0), (0.0, 50.0, 100.0), (37.3,)):
            got = statistics.percentile(comm, v, qs)
            assert got == tuple(float(x) for x in np.percentile(every, qs)), (trial, qs, got)
        assert statistics.median(comm, v) == float(np.median(every)), trial


if __name__ == "__main__":
    main()

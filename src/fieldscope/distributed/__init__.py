"""Data-parallel rendering over MPI (issue 17): a k-d tree decomposition of the data, one box per rank
(:mod:`.decompose`), each rank drawing the part of every ray inside its box through the renderer's clip
range on the whole data's sample lattice, and an exact sort-last composite (:mod:`.composite`) of the
partial images on rank 0 (:mod:`.run`)."""

from __future__ import annotations

import os

#: Environment variables through which MPI launchers give each process its world's size (Open MPI, MPICH).
SIZE_VARIABLES = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE")


def world():
    """``MPI.COMM_WORLD`` when this process is one of several ranks an MPI launcher started (its environment
    says so), else ``None``: a lone process never imports mpi4py or initialises MPI."""
    from ..errors import InvalidParameterError

    size = next((int(os.environ[k]) for k in SIZE_VARIABLES if os.environ.get(k, "").isdigit()), 1)
    if size <= 1:
        return None
    try:
        from mpi4py import MPI
    except ImportError:
        raise InvalidParameterError(
            f"started as one of {size} MPI ranks, but mpi4py is not installed (pip install 'fieldscope[mpi]')"
        ) from None
    return MPI.COMM_WORLD


def finalize() -> None:
    """End MPI if this process started it (before ``os._exit``, which skips mpi4py's own exit hook: a rank
    that leaves without finalising fails the whole job)."""
    import sys

    mpi = sys.modules.get("mpi4py.MPI")
    if mpi is not None and mpi.Is_initialized() and not mpi.Is_finalized():
        mpi.Finalize()


def mpi_max():
    """``MPI.MAX`` (mpi4py imported only by the ranks of a job)."""
    from mpi4py import MPI

    return MPI.MAX

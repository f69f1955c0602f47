"""Under ``mpirun``: the negative control of the ghosts. ``python -m tests.distributed.ghosts_check OUT FILE``
reads FILE in shares twice, with ghosts and without (each rank then holds only the particles it owns), draws
each rank's box and composites on rank 0, which saves ``OUT/<mode>-ghosts.npy`` and ``OUT/<mode>-alone.npy``.
Every rank also checks that it read at most 2/N of the file's particle bytes."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

import fieldscope as fs
from fieldscope.distributed.composite import composite
from fieldscope.distributed.load import load
from fieldscope.distributed.run import leaf_clip

from .shares_check import MODES, scene


def main(out: Path, path: Path) -> None:
    comm = MPI.COMM_WORLD
    for ghosts in (True, False):
        field, tree = load(comm, fs.DataSource(path=str(path)), ghosts=ghosts)
        mine, whole = field.meta["rank_bytes_read"], field.meta["bytes_read"]
        assert 0 < mine <= 2 * whole / comm.size, (mine, whole)
        for mode in MODES:
            result = fs.render(scene(path, mode), field=field, device="cpu", clip=leaf_clip(tree, comm.rank))
            images = comm.gather(result.raw, root=0)
            if comm.rank == 0:
                order = tree.visibility_order(result.scene.camera)
                name = "ghosts" if ghosts else "alone"
                np.save(out / f"{mode}-{name}.npy", composite(mode, [images[k] for k in order]))


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))

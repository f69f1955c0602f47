"""Under ``mpirun``: dark matter read as a phase-space sheet by its Lagrangian blocks (each rank the blocks
its box meets) draws as one process draws the whole sheet. ``python -m tests.distributed.sheets_check OUT
FILE...``: rank 0 saves ``OUT/<file stem>-<case>.npy``; every rank checks it read at most 2/N of the
file's bytes, and for a file named ``fewer:FILE`` that it held fewer blocks than the whole."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

import fieldscope as fs
from fieldscope.distributed.load import load

#: Log-density colours from the sheet's own sample (the whole's, which the ranks draw together), fairly
#: transparent: the back ranks show through the front ones.
SHEET_TF = fs.TransferFunction(scale="log", opacity=[(0.0, 0.0), (1.0, 0.3)])

#: case → (renderer, mode, camera projection)
CASES = {"exact-dvr": ("psea-exact", "dvr", None), "projection": ("psea", "projection", "ortho")}


def scene(path: Path, case: str, transfer=None) -> fs.Scene:
    renderer, mode, projection = CASES[case]
    camera = fs.Camera(azimuth=25, elevation=15, projection=projection)
    settings = fs.RenderSettings(mode=mode, width=40, height=40, min_transmittance=0.0, renderer=renderer)
    return fs.Scene(data=fs.DataSource(path=str(path)), camera=camera, render=settings, transfer=transfer or SHEET_TF)


def main(out: Path, files: list[str]) -> None:
    comm = MPI.COMM_WORLD
    for name in files:
        path = Path(name.removeprefix("fewer:"))
        sheet, _ = load(comm, fs.DataSource(path=str(path)), renderer="psea-exact")
        held, total = len(sheet.blocks.index), sheet.blocks.per_side**3
        assert comm.allreduce(held) >= total and (held < total or not name.startswith("fewer:")), (held, total)
        assert sheet.meta["rank_bytes_read"] <= 2 * path.stat().st_size / comm.size, sheet.meta
        for case in CASES:
            result = fs.render(scene(path, case), device="cpu", comm=comm)
            if comm.rank == 0:
                np.save(out / f"{path.stem}-{case}.npy", result.raw)


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2:])

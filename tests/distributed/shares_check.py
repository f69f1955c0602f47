"""Under ``mpirun``: a snapshot read in shares (each rank its domain and ghosts, the whole's statistics)
renders as one process renders the whole file. ``python -m tests.distributed.shares_check OUT FILE...``:
rank 0 saves ``OUT/<file stem>-<mode>.npy`` for each file and mode; for a file named ``shares:FILE`` every
rank checks it held only a share (the others are ones every rank reads whole: placeholder supports)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

import fieldscope as fs
from fieldscope.distributed.load import load
from fieldscope.io.sph_formats import snapshot_rows

MODES = {"projection": None, "dvr": "exact", "mip": None}


#: An attribute drawn too, for files without densities (its weights m / ρ need every held particle's ρ).
ATTRIBUTE = "internal_energy"


def scene(path: Path, mode: str) -> fs.Scene:
    """``mode`` (one of :data:`MODES`, or ``dvr-<field>``) of the file's density or that field."""
    mode, _, field = mode.partition("-")
    camera = fs.Camera(azimuth=25, elevation=15, projection="ortho" if mode == "projection" else None)
    settings = fs.RenderSettings(mode=mode, width=40, height=40, min_transmittance=0.0, renderer=MODES[mode])
    return fs.Scene(data=fs.DataSource(path=str(path), field=field or None), camera=camera, render=settings)


def modes(path: Path) -> list[str]:
    """The modes drawn of ``path``: :data:`MODES`, and the DVR of :data:`ATTRIBUTE` where the file has no
    densities."""
    import h5py

    with h5py.File(path, "r") as f:
        summed = "Density" not in f["PartType0"] and "Densities" not in f["PartType0"]
    return [*MODES, *([f"dvr-{ATTRIBUTE}"] if summed else [])]


def main(out: Path, files: list[str]) -> None:
    comm = MPI.COMM_WORLD
    for name in files:
        path = Path(name.removeprefix("shares:"))
        shares = load(comm, fs.DataSource(path=str(path)))
        assert (shares is not None) == name.startswith("shares:"), name
        if shares is not None:
            n, held = snapshot_rows(path), len(shares[0].positions)
            assert held < n and comm.allreduce(held) > n, (held, n)  # a share, and ghosts
        for mode in modes(path):
            result = fs.render(scene(path, mode), device="cpu", comm=comm)
            if comm.rank == 0:
                np.save(out / f"{path.stem}-{mode}.npy", result.raw)


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2:])

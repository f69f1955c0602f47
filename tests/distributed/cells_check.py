"""Under ``mpirun``: Arepo cells read in shares (each rank its domain's cells and those that reach it)
render as one process renders the whole file, and every cell a rank owns has the neighbours the whole's
mesh gives it. ``python -m tests.distributed.cells_check OUT FILE...``: rank 0 saves
``OUT/<file stem>-<mode>.npy`` for each file and mode of :data:`MODES`; a file named ``whole:FILE`` (a
cutout) must be one every rank reads whole, one named ``shares:FILE`` one no rank holds all of."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

import fieldscope as fs
from fieldscope.distributed.exchange import owners
from fieldscope.distributed.load import load
from fieldscope.io.sph_formats import snapshot_rows

#: mode → renderer: the exact cell walk in every mode, and Arepo's linear reconstruction marched.
MODES = {"dvr": "voronoi-walk", "projection": "voronoi-walk", "mip": "voronoi-walk", "linear": "voronoi-linear"}


def scene(path: Path, mode: str) -> fs.Scene:
    camera = fs.Camera(azimuth=25, elevation=15, projection="ortho" if mode == "projection" else None)
    settings = fs.RenderSettings(
        mode="dvr" if mode == "linear" else mode, width=32, height=32, min_transmittance=0.0, renderer=MODES[mode]
    )
    return fs.Scene(data=fs.DataSource(path=str(path)), camera=camera, render=settings)


def neighbours(mesh, cells: np.ndarray) -> list[set[int]]:
    """Each cell's neighbouring cells (images mapped to their cells)."""
    return [set(mesh.owner[mesh.nbr[mesh.nbr_start[i] : mesh.nbr_start[i + 1]]].tolist()) for i in cells]


def main(out: Path, files: list[str]) -> None:
    comm = MPI.COMM_WORLD
    for name in files:
        path = Path(name.removeprefix("whole:").removeprefix("shares:"))
        shares = load(comm, fs.DataSource(path=str(path)), renderer="voronoi-walk")
        assert (shares is None) == name.startswith("whole:"), name
        if shares is None:  # a cutout: every rank reads it whole
            for mode in MODES:
                result = fs.render(scene(path, mode), device="cpu", comm=comm)
                if comm.rank == 0:
                    np.save(out / f"{path.stem}-{mode}.npy", result.raw)
            continue
        field, tree = shares
        n = snapshot_rows(path)
        # A share and its ghosts (a box of large cells may need all of them).
        assert len(field.positions) < n if name.startswith("shares:") else len(field.positions) <= n
        assert comm.allreduce(len(field.positions)) > n
        whole = fs.load(str(path))
        assert whole.boundary == field.boundary and np.allclose(whole.bounds, field.bounds), (
            whole.bounds,
            field.bounds,
        )
        # The owned cells' neighbours, by position in the whole, against the whole's mesh.
        index = {tuple(p): k for k, p in enumerate(whole.positions)}
        mine = np.flatnonzero(owners(tree, field.positions) == comm.rank)
        to_whole = np.array([index[tuple(p)] for p in field.positions])
        got = [{int(to_whole[j]) for j in s} for s in neighbours(field.mesh, mine)]
        want = neighbours(whole.mesh, to_whole[mine])
        wrong = sum(a != b for a, b in zip(got, want, strict=True))
        assert wrong == 0, f"rank {comm.rank}: {wrong} of {len(mine)} owned cells' neighbours differ"
        for mode in MODES:
            result = fs.render(scene(path, mode), device="cpu", comm=comm)
            if comm.rank == 0:
                assert result.extra["read_in_shares"], path
                np.save(out / f"{path.stem}-{mode}.npy", result.raw)


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2:])

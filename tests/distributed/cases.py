"""The scenes the distributed tests draw, on one rank (in the test process) and on N (under ``mpirun``).

Run as a script under ``mpirun`` (``python -m tests.distributed.cases OUT_DIR CASE...``) it renders each case
over ``MPI.COMM_WORLD`` and rank 0 saves the raw images as ``OUT_DIR/CASE.npy``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import fieldscope as fs
from fieldscope import datasets
from fieldscope.datasets import sheet
from fieldscope.fields import SphField
from fieldscope.render.renderers.stochastic import StochasticOptions

SIZE = 40


def _periodic_sph():
    f = datasets.load_demo("sph_clumps", n=4000)
    return SphField(f.positions, f.support, f.masses, box=1.0, kernel=f.kernel)


#: The stochastic estimator with importance and view-dependent sampling (p_t from the transmittance in front).
STOCHASTIC = StochasticOptions(sampling="importance", p_min=0.02, p_max=0.5)

#: Log-density colours for the sheet, fairly transparent: the back ranks show through the front ones.
SHEET_TF = fs.TransferFunction(scale="log", vmin=0.1, vmax=100.0, unit_distance=100.0)


def _scene(mode, renderer=None, transfer=None, **camera):
    settings = fs.RenderSettings(mode=mode, width=SIZE, height=SIZE, min_transmittance=0.0, renderer=renderer)
    camera = fs.Camera(**{"azimuth": 25, "elevation": 15, **camera})
    return fs.Scene(camera=camera, render=settings, transfer=transfer or fs.TransferFunction())


#: name → (field, scene): every exact renderer and mode, a periodic box seen obliquely, an eye inside the data,
#: and the stochastic renderer at a fixed seed (its ranks draw their boxes in turn, each ray's state carried).
CASES = {
    "grid-dvr": (lambda: datasets.load_demo("shells", n=32), lambda: _scene("dvr")),
    "grid-dvr-ortho": (lambda: datasets.load_demo("shells", n=32), lambda: _scene("dvr", projection="ortho")),
    "grid-dvr-inside": (
        lambda: datasets.load_demo("shells", n=32),
        lambda: _scene("dvr", projection="perspective", target=(0.1, 0.0, 0.05), distance=0.3),
    ),
    "grid-mip": (lambda: datasets.load_demo("marschner_lobb", n=24), lambda: _scene("mip")),
    "grid-projection": (lambda: datasets.load_demo("marschner_lobb", n=24), lambda: _scene("projection")),
    "grid-slice": (
        lambda: datasets.load_demo("shells", n=32),
        lambda: _scene("slice", projection="ortho", azimuth=0, elevation=0),
    ),
    "sph-dvr": (lambda: datasets.load_demo("sph_clumps", n=3000), lambda: _scene("dvr", renderer="exact")),
    "sph-projection-periodic": (_periodic_sph, lambda: _scene("projection", projection="ortho", azimuth=33)),
    "sph-projection-periodic-axis": (
        _periodic_sph,
        lambda: _scene("projection", projection="ortho", azimuth=0, elevation=0),
    ),
    "voronoi-walk": (lambda: datasets.load_demo("voronoi_cloud", n=1500), lambda: _scene("dvr", "voronoi-walk")),
    "stochastic-dvr": (lambda: datasets.bubble(n=3000), lambda: _scene("dvr", STOCHASTIC)),
    "stochastic-dvr-inside": (
        lambda: datasets.bubble(n=3000),
        lambda: _scene("dvr", STOCHASTIC, projection="perspective", distance=0.45),
    ),
    "psea-projection": (lambda: sheet(n=12), lambda: _scene("projection", "psea", projection="ortho")),
    "psea-exact-dvr": (lambda: sheet(n=12), lambda: _scene("dvr", "psea-exact", transfer=SHEET_TF)),
}

#: Kaehler's k-buffer (``psea`` DVR): each rank's nearest events and log-depth slices are its own, so the
#: composite only approximates the one-rank image; tests hold it to the one-rank error against ``psea-exact``.
APPROXIMATE = {
    "psea-dvr": (lambda: sheet(n=12), lambda: _scene("dvr", "psea", transfer=SHEET_TF)),
}


def render(name: str, comm=None) -> np.ndarray:
    make_field, make_scene = {**CASES, **APPROXIMATE}[name]
    result = fs.render(make_scene(), field=make_field(), device="cpu", comm=comm)
    return None if result is None else result.raw


def main(argv: list[str]) -> None:
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    out = Path(argv[0])
    for name in argv[1:]:
        raw = render(name, comm)
        if comm.rank == 0:
            np.save(out / f"{name}.npy", raw)


if __name__ == "__main__":
    main(sys.argv[1:])

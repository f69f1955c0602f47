"""Voronoi cells: preprocessing, seconds per frame of each reconstruction, their error against the walk, resampling.

For the ``voronoi_cloud`` demo (``--n`` cells, default 10⁶) and each real Arepo file in
``../shared/data/voronoi``: the mesh build (Delaunay adjacency with boundary images, seed grid; built,
not read back from the disk cache: ``benchmarks/bench_mesh.py`` measures that), then
``--size``² column-density projections by ``voronoi-nearest``, ``voronoi-linear`` (default quality step),
the exact ``voronoi-walk`` and ``sph-proxy`` (yt's convention: cells as SPH particles with
H = 2 (3V/4π)^(1/3), fieldscope's exact SPH projection), all from one orthographic camera and on the walk's
transfer-function range; medians of ``--runs``. RMSE (0–255) of each image against the walk's, and the
mass-conserving resampling to ``--grid``³ (``voronoi-mean``).

    python benchmarks/bench_voronoi.py [--n 1000000] [--size 512] [--runs 3] [--grid 256] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import fieldscope as fs
from fieldscope.datasets import voronoi_cloud
from fieldscope.render import renderers
from fieldscope.resample.voronoi_grid import resample

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "voronoi"
RENDERERS = ("voronoi-nearest", "voronoi-linear", "voronoi-walk", "sph-proxy")


def bench(cells, size: int, runs: int, grid: int, device: str) -> dict:
    t0 = time.perf_counter()
    _ = cells.mesh
    mesh_seconds = time.perf_counter() - t0
    base = fs.Scene(
        transfer=fs.TransferFunction(colormap="magma", scale="log"),
        camera=fs.Camera(projection="ortho", azimuth=30, elevation=20),
        render=fs.RenderSettings(mode="projection", width=size, height=size),
    )

    def frame(name, transfer):
        scene = base.model_copy(
            update=dict(
                transfer=transfer, render=base.render.model_copy(update=dict(renderer=renderers.get(name).options()))
            )
        )
        return fs.render(scene, field=cells, device=device)

    walk = frame("voronoi-walk", base.transfer)
    rows = {}
    for name in RENDERERS:
        frame(name, walk.scene.transfer)  # compile, upload (gradients for linear, the proxy's particles)
        results = [frame(name, walk.scene.transfer) for _ in range(runs)]
        rows[name] = {
            "seconds": statistics.median(r.seconds for r in results),
            "runs": [r.seconds for r in results],
            "rmse": fs.compare(results[-1].rgb8(), walk.rgb8())["rmse_255"],
        }
    t0 = time.perf_counter()
    g = resample(cells, grid, "mean", device)
    resample_seconds = time.perf_counter() - t0
    mass = float(g.values.astype("float64").sum() * g.spacing.prod()) if cells.name == "density" else None
    return {
        "cells": len(cells.positions),
        "boundary": cells.boundary,
        "mesh_seconds": mesh_seconds,
        "frames": rows,
        "resample_seconds": resample_seconds,
        "resample_dims": [int(x) for x in g.dims],
        "resample_mass": mass,
        "device": walk.device,
    }


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=1_000_000, help="cells of the voronoi_cloud demo (default 10⁶)")
    p.add_argument("--size", type=int, default=512)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--grid", type=int, default=256, help="resampling grid side (default 256)")
    p.add_argument("--device", default="auto")
    p.add_argument("--files", nargs="*", default=sorted(str(f) for f in DATA.glob("*.hdf5")))
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    # The mesh column is the build: meshes kept on disk by an earlier run (fields/delaunay.py) are not read.
    os.environ["FIELDSCOPE_CACHE_DIR"] = tempfile.mkdtemp(prefix="bench-voronoi-")

    datasets = {f"voronoi_cloud ({a.n:,} cells)": lambda: voronoi_cloud(n=a.n)}
    for f in a.files:
        datasets[Path(f).name] = lambda f=f: fs.load(f)
    results = {}
    for name, make in datasets.items():
        t0 = time.perf_counter()
        cells = make()
        results[name] = {"load_seconds": time.perf_counter() - t0, **bench(cells, a.size, a.runs, a.grid, a.device)}
    if a.json:
        print(json.dumps(results))
        return results
    print(f"column-density projections {a.size}×{a.size}, medians of {a.runs}; RMSE (0-255) against the walk")
    head = f"{'data':38s} {'cells':>9s} {'mesh s':>7s}"
    print(head + "".join(f" {r:>16s}" for r in RENDERERS) + f" {'resample ' + str(a.grid) + '³ s':>16s}")
    for name, r in results.items():
        line = f"{name:38s} {r['cells']:9,d} {r['mesh_seconds']:7.2f}"
        for k in RENDERERS:
            f = r["frames"][k]
            line += f" {f['seconds']:7.3f}s ({f['rmse']:5.1f})"
        print(line + f" {r['resample_seconds']:16.2f}")
    return results


if __name__ == "__main__":
    main()

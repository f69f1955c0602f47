"""Region reads: the whole ``fieldscope render`` command of a 1/64 sub-box against the whole file.

Writes a chunked HDF5 snapshot of ``--n`` clustered gas particles in the periodic unit box (float32
positions, masses, smoothing lengths, densities, internal energies, IDs, velocities: 48 bytes a particle;
chunks of 65536 rows), Gadget-like (no metadata: the region is found by a chunked scan) and SWIFT-like
(sorted by top-level cell, with ``Cells/`` metadata), then times ``fieldscope render FILE --mode projection``
at ``--size``² for the whole file and for ``--region`` of the central 1/64 of the box (a quarter of each
side), each as a whole process, the median of ``--runs``, with the ``--json`` bytes read.

    python benchmarks/bench_region.py [--n 1000000] [--size 1024] [--runs 3] [--folder /tmp] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np

REGION = "0.375,0.375,0.375,0.625,0.625,0.625"
CELLS = 16
N_NGB = 48


def clustered(n: int, seed: int = 0) -> np.ndarray:
    """Half uniform background, half in 64 Gaussian clumps, wrapped into the unit box (float32)."""
    rng = np.random.default_rng(seed)
    k = n // 2
    centres = rng.random((64, 3))
    clumps = centres[rng.integers(0, 64, n - k)] + 0.03 * rng.standard_normal((n - k, 3))
    return np.mod(np.concatenate([rng.random((k, 3)), clumps]), 1.0).astype(np.float32)


def smoothing_lengths(pos: np.ndarray, grid: int = 128) -> np.ndarray:
    """Supports holding about N_NGB neighbours, from the particle count of each cell of a grid³ mesh (a
    fast stand-in for a kNN search at 10⁷ particles)."""
    ijk = np.minimum((pos * grid).astype(np.int64), grid - 1)
    flat = (ijk[:, 0] * grid + ijk[:, 1]) * grid + ijk[:, 2]
    density = np.bincount(flat, minlength=grid**3)[flat] * grid**3
    return np.cbrt(3 * N_NGB / (4 * np.pi * density)).astype(np.float32)


def write(path: Path, n: int, swift: bool) -> None:
    pos = clustered(n)
    ijk = np.minimum((pos * CELLS).astype(np.int64), CELLS - 1)
    cell = (ijk[:, 0] * CELLS + ijk[:, 1]) * CELLS + ijk[:, 2]
    if swift:  # SWIFT writes its particles sorted by top-level cell
        order = np.argsort(cell, kind="stable")
        pos, cell = pos[order], cell[order]
    h = smoothing_lengths(pos)
    rng = np.random.default_rng(1)
    arrays = {
        "Coordinates": pos,
        "Masses": np.full(n, 1.0 / n, np.float32),
        "SmoothingLength": h / (1.825742 if swift else 1.0),
        "Density": (N_NGB / n / (4 / 3 * np.pi * h.astype(np.float64) ** 3)).astype(np.float32),
        "InternalEnergy": rng.random(n, dtype=np.float32),
        "ParticleIDs": np.arange(n, dtype=np.uint64),
        "Velocities": rng.standard_normal((n, 3), dtype=np.float32),
    }
    with h5py.File(path, "w") as f:
        header = f.create_group("Header")
        header.attrs.update({"BoxSize": 1.0, "NumPart_Total": [n, 0, 0, 0, 0, 0], "MassTable": np.zeros(6)})
        if swift:
            f.create_group("Units").attrs["Unit length in cgs (U_L)"] = 3.0857e24
        for name, values in arrays.items():
            f.create_dataset(f"PartType0/{name}", data=values, chunks=(min(n, 65536), *values.shape[1:]))
        if swift:
            counts = np.bincount(cell, minlength=CELLS**3)
            g = f.create_group("Cells")
            g.create_group("Meta-data").attrs.update({"size": np.full(3, 1 / CELLS), "dimension": [CELLS] * 3})
            centres = np.stack(np.unravel_index(np.arange(CELLS**3), (CELLS,) * 3), 1)
            g["Centres"] = (centres + 0.5) / CELLS
            g["Counts/PartType0"] = counts
            g["OffsetsInFile/PartType0"] = np.concatenate([[0], np.cumsum(counts)[:-1]])


def command(path: Path, size: int, region: bool) -> tuple[float, dict]:
    args = [sys.executable, "-m", "fieldscope.cli", "render", str(path), "--mode", "projection", "--width",
            str(size), "--height", str(size), "--json", "-o", str(path.with_suffix(".png"))]  # fmt: skip
    if region:
        args += ["--region", REGION]
    t0 = time.perf_counter()
    out = subprocess.run(args, capture_output=True, text=True, check=True).stdout
    return time.perf_counter() - t0, json.loads(out.splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=1_000_000)
    p.add_argument("--size", type=int, default=1024)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--folder", default="/tmp")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    rows = []
    for swift in (False, True):
        path = Path(a.folder) / f"bench_region_{'swift' if swift else 'gadget'}_{a.n}.hdf5"
        if not path.exists():
            write(path, a.n, swift)
        row = {"file": path.name, "file_bytes": path.stat().st_size}
        for region in (False, True):
            runs = [command(path, a.size, region) for _ in range(a.runs)]
            key = "region" if region else "full"
            row[f"{key}_seconds"] = statistics.median(r[0] for r in runs)
            row[f"{key}_bytes_read"] = runs[0][1].get("bytes_read")
        row["time_ratio"] = row["region_seconds"] / row["full_seconds"]
        rows.append(row)
    if a.json:
        print(json.dumps(rows))
        return
    print(f"{'file':38s} {'full s':>8s} {'region s':>9s} {'ratio':>6s} {'full bytes':>12s} {'region bytes':>13s}")
    for r in rows:
        print(f"{r['file']:38s} {r['full_seconds']:8.2f} {r['region_seconds']:9.2f} {r['time_ratio']:6.3f} "
              f"{r['full_bytes_read']:12d} {r['region_bytes_read']:13d}")  # fmt: skip


if __name__ == "__main__":
    main()

"""Chunked HDF5 snapshots written by the tests: Gadget-like (no cell metadata) and SWIFT-like (``Cells/``)."""

from __future__ import annotations

import h5py
import numpy as np

#: Top-level cells per side of the SWIFT-like files.
CELLS = 8


def clustered(n: int, seed: int = 0) -> np.ndarray:
    """``n`` positions in the periodic unit box: a uniform background and a few Gaussian clumps (wrapped)."""
    rng = np.random.default_rng(seed)
    k = n // 2
    centres = rng.random((6, 3))
    clumps = centres[rng.integers(0, 6, n - k)] + 0.05 * rng.standard_normal((n - k, 3))
    return np.mod(np.concatenate([rng.random((k, 3)), clumps]), 1.0)


def cell_index(positions: np.ndarray, cells: int = CELLS) -> np.ndarray:
    """The top-level cell of each position, C order (z fastest), as SWIFT numbers them."""
    ijk = np.minimum((positions * cells).astype(np.int64), cells - 1)
    return (ijk[:, 0] * cells + ijk[:, 1]) * cells + ijk[:, 2]


def write_snapshot(path, n: int, seed: int = 0, swift: bool = False, cells: bool = False, order: str = "cells",
                   chunk: int = 4096, bounds: bool = True) -> dict:  # fmt: skip
    """Write a gas snapshot of ``n`` particles in the periodic unit box; the arrays written, by name.

    ``order``: ``cells`` sorts the particles by top-level cell (SWIFT's order; Gadget's Peano-Hilbert order
    is as coherent), ``random`` leaves them shuffled. ``cells`` writes SWIFT's ``Cells/`` metadata (with
    the per-cell particle bounds when ``bounds``). Every dataset is chunked by ``chunk`` rows.
    """
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed + 1)
    pos = clustered(n, seed)
    if order == "cells":
        pos = pos[np.argsort(cell_index(pos), kind="stable")]
    dist, _ = cKDTree(pos, boxsize=1.0).query(pos, k=24, workers=-1)
    h = dist[:, -1] / (1.0 if not swift else 1.825742)  # SWIFT stores h, the support is 1.8257 h (cubic)
    arrays = {
        "Coordinates": pos,
        "Masses": np.full(n, 1.0 / n),
        "SmoothingLength": h.astype(np.float32),
        ("Densities" if swift else "Density"): (24.0 / n / (4.0 / 3.0 * np.pi * dist[:, -1] ** 3)).astype(np.float32),
        ("InternalEnergies" if swift else "InternalEnergy"): rng.random(n).astype(np.float32),
        "ParticleIDs": np.arange(n, dtype=np.uint64),
        "Velocities": rng.standard_normal((n, 3)).astype(np.float32),
    }
    with h5py.File(path, "w") as f:
        header = f.create_group("Header")
        header.attrs["BoxSize"] = np.array([1.0, 1.0, 1.0]) if swift else 1.0
        header.attrs["NumPart_ThisFile"] = np.array([n, 0, 0, 0, 0, 0])
        header.attrs["NumPart_Total"] = np.array([n, 0, 0, 0, 0, 0])
        header.attrs["MassTable"] = np.zeros(6)
        header.attrs["NumFilesPerSnapshot"] = 1
        if swift:
            units = f.create_group("Units")
            units.attrs["Unit length in cgs (U_L)"] = 3.0857e24
            units.attrs["Unit mass in cgs (U_M)"] = 1.989e43
            units.attrs["Unit time in cgs (U_t)"] = 3.0857e19
        else:
            header.attrs["UnitLength_in_cm"] = 3.085678e24
        g = f.create_group("PartType0")
        for name, values in arrays.items():
            g.create_dataset(name, data=values, chunks=(min(chunk, n), *values.shape[1:]))
        if cells:
            _write_cells(f, pos, bounds)
    return arrays


def _write_cells(f, pos: np.ndarray, bounds: bool) -> None:
    c = cell_index(pos)
    counts = np.bincount(c, minlength=CELLS**3)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    g = f.create_group("Cells")
    meta = g.create_group("Meta-data")
    meta.attrs["size"] = np.full(3, 1.0 / CELLS)
    meta.attrs["dimension"] = np.full(3, CELLS)
    meta.attrs["nr_cells"] = CELLS**3
    ijk = np.stack(np.unravel_index(np.arange(CELLS**3), (CELLS,) * 3), 1)
    g.create_dataset("Centres", data=(ijk + 0.5) / CELLS)
    g.create_dataset("Counts/PartType0", data=counts)
    g.create_dataset("OffsetsInFile/PartType0", data=offsets)
    g.create_dataset("Files/PartType0", data=np.zeros(CELLS**3, dtype=np.int64))
    if bounds:
        lo = np.full((CELLS**3, 3), np.inf)
        hi = np.full((CELLS**3, 3), -np.inf)
        np.minimum.at(lo, c, pos)
        np.maximum.at(hi, c, pos)
        g.create_dataset("MinPositions/PartType0", data=lo)
        g.create_dataset("MaxPositions/PartType0", data=hi)


def write_dark_matter(path, sheet, seed: int = 0, chunk: int = 4096) -> None:
    """Write the particles of ``sheet`` (a :class:`~fieldscope.fields.sheet.SheetField`) as a Gadget HDF5
    dark-matter snapshot in their periodic box: shuffled, with the IDs (1-based) that place them on their
    Lagrangian grid and one mass in the header's mass table."""
    order = np.random.default_rng(seed).permutation(len(sheet.positions))
    n = len(order)
    with h5py.File(path, "w") as f:
        header = f.create_group("Header")
        header.attrs["BoxSize"] = float(sheet.box)
        header.attrs["NumPart_ThisFile"] = np.array([0, n, 0, 0, 0, 0])
        header.attrs["NumPart_Total"] = np.array([0, n, 0, 0, 0, 0])
        header.attrs["MassTable"] = np.array([0.0, sheet.particle_mass, 0, 0, 0, 0])
        header.attrs["NumFilesPerSnapshot"] = 1
        g = f.create_group("PartType1")
        g.create_dataset("Coordinates", data=sheet.positions[order], chunks=(min(chunk, n), 3))
        g.create_dataset("ParticleIDs", data=(order + 1).astype(np.uint64), chunks=(min(chunk, n),))

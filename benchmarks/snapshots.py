"""Generated snapshot files for the end-to-end benchmark: clustered SPH gas as Gadget HDF5, Voronoi cells as Arepo
HDF5, cached on disk by count and variant.

**Particles** (:func:`gadget_snapshot`): the positions of :func:`fieldscope.datasets.sph_clumps` (16 Plummer
spheres in a 30 % uniform background, equal masses, total 1), scaled to a periodic box of :data:`BOX` = 100
(kpc: the header names no unit, Redshift 0, HubbleParam 1, so fieldscope and yt both read plain kpc), in
Morton (Z-curve) order on a 1024³ grid, as Gadget and Arepo write their particles in Peano–Hilbert order,
so a chunk of the file is a compact piece of space and a region read can skip chunks.

Smoothing lengths follow Gadget's convention, the one fieldscope's Gadget reader applies (H = h: the
``SmoothingLength`` is the kernel's support radius, ``fieldscope.sph.kernels.SUPPORT["gadget"]``): h is the
radius holding :data:`N_NGB` = 48 neighbours, fieldscope's own ``N_NGB``, so the reader's sampled check
(a median of 4 neighbours or more) passes and nothing is recomputed at load. An exact 48-neighbour search
costs ~30 s per 10⁶ particles on this shared 2-core machine (minutes at 10⁷), so h is estimated from a
random quarter of the particles: the distance to the 12th nearest of them encloses, on average, 48 of all
(12 = 48 / 4), with a Poisson scatter of ~10 % in h instead of ~5 %. Densities are the kernel-free
estimate of the same count, ρ = 48 m / (4/3 π h³) — Gadget's definition of h (4/3 π h³ ρ = N_ngb m) read
backwards — plausible to the scatter of h (they only need to be positive and of the right size: renders
use them for the SPH weights m / ρ and the automatic ranges). Each count is written twice, with and
without ``Density``.

**Cells** (:func:`arepo_cells`): :func:`fieldscope.datasets.voronoi_cloud` (Gaussian clumps in a
background, equal masses, ρ from the smooth number density), scaled to the same box (ρ / BOX³), as an
Arepo snapshot: ``Coordinates``, ``Masses``, ``Density`` and ``ParticleIDs``, no smoothing length, which
fieldscope's reader takes as Voronoi cells with volumes m / ρ.

Every file: ``Header`` attributes NumPart_ThisFile / NumPart_Total / NumPart_Total_HighWord, MassTable,
BoxSize, Time, Redshift, HubbleParam, Omega0, OmegaLambda (0: not cosmological, for yt),
NumFilesPerSnapshot; ``PartType0`` datasets float32 (IDs uint32), chunked by :data:`CHUNK` rows, not
compressed. Files are written under a temporary name and renamed, so an interrupted generation leaves no
file that looks complete; the name carries :data:`VERSION`, so a change here regenerates them.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

BOX = 100.0
N_NGB = 48
#: Rows per HDF5 chunk: 2¹⁸ (3 MiB of float32 positions), a compact piece of space in Morton order.
CHUNK = 2**18
#: A quarter of the particles estimate each smoothing length (see the module docstring).
SUBSAMPLE = 4
VERSION = "v1"
DEFAULT_DIR = Path("/tmp/fieldscope-bench")


def morton_order(positions: np.ndarray, box: float, bits: int = 10) -> np.ndarray:
    """The permutation sorting ``positions`` (in [0, box)³) along the Z-order curve of a 2^bits³ grid."""
    cells = np.clip((positions / box * (1 << bits)).astype(np.int64), 0, (1 << bits) - 1)
    key = np.zeros(len(positions), dtype=np.int64)
    for bit in range(bits):
        for axis in range(3):
            key |= ((cells[:, axis] >> bit) & 1) << (3 * bit + axis)
    return np.argsort(key, kind="stable")


def smoothing_lengths(positions: np.ndarray, seed: int = 0, block: int = 1 << 18) -> np.ndarray:
    """Gadget smoothing lengths (support radii) enclosing about :data:`N_NGB` particles, from a subsample.

    Parameters
    ----------
    positions : numpy.ndarray
        (N, 3) positions in box units, best spatially ordered (the queries then walk the tree in order).
    seed : int
        The subsample's random seed.
    block : int
        Particles queried at once (bounds the query's memory at ~24 bytes × block).

    Returns
    -------
    numpy.ndarray
        (N,) float64 h: the distance to the (48 / :data:`SUBSAMPLE`)-th nearest particle of a random
        1 / :data:`SUBSAMPLE` of them (fewer than that many particles: the distance to the farthest).
    """
    from scipy.spatial import cKDTree

    n = len(positions)
    rng = np.random.default_rng(seed)
    picked = np.sort(rng.choice(n, size=max(1, n // SUBSAMPLE), replace=False))
    k = min(N_NGB // SUBSAMPLE, len(picked))
    tree = cKDTree(positions[picked], balanced_tree=False, compact_nodes=False, leafsize=32)
    h = np.empty(n)
    for start in range(0, n, block):
        dist, _ = tree.query(positions[start : start + block], k=[k], workers=-1)
        h[start : start + block] = dist[:, 0]
    return np.maximum(h, h[h > 0].min())


def _header(h5, n: int, part: int = 0) -> None:
    counts = np.zeros(6, dtype=np.uint64)
    counts[part] = n
    attrs = h5.create_group("Header").attrs
    attrs["NumPart_ThisFile"] = counts.astype(np.int32 if n < 2**31 else np.int64)
    attrs["NumPart_Total"] = (counts & 0xFFFFFFFF).astype(np.uint32)
    attrs["NumPart_Total_HighWord"] = (counts >> 32).astype(np.uint32)
    attrs["MassTable"] = np.zeros(6)
    attrs["BoxSize"] = BOX
    attrs["Time"] = 1.0
    attrs["Redshift"] = 0.0
    attrs["HubbleParam"] = 1.0
    attrs["Omega0"] = 1.0
    attrs["OmegaLambda"] = 0.0
    attrs["NumFilesPerSnapshot"] = 1
    attrs["Flag_DoublePrecision"] = 0


def _write(path: Path, columns: dict, part: int = 0) -> None:
    """One ``PartType<part>`` snapshot holding ``columns`` (name → array), chunked, written atomically."""
    import h5py

    n = len(columns["Coordinates"])
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with h5py.File(tmp, "w") as h5:
        _header(h5, n, part)
        gas = h5.create_group(f"PartType{part}")
        for name, values in columns.items():
            chunks = (min(n, CHUNK), *values.shape[1:]) if n else None
            gas.create_dataset(name, data=values, chunks=chunks)
    tmp.replace(path)


def snapshot_path(data_dir: Path, n: int, densities: bool) -> Path:
    """Where the particle file of ``n`` particles (with or without densities) is cached."""
    return Path(data_dir) / f"clumps_{VERSION}_n{n}_{'rho' if densities else 'norho'}.hdf5"


def cells_path(data_dir: Path, n: int) -> Path:
    """Where the Voronoi cell file of ``n`` cells is cached."""
    return Path(data_dir) / f"cloud_{VERSION}_n{n}.hdf5"


def gadget_snapshot(n: int, densities: bool = True, data_dir: Path = DEFAULT_DIR, seed: int = 0, log=print) -> Path:
    """The Gadget HDF5 file of ``n`` clustered particles, generated (both variants at once) unless cached.

    Parameters
    ----------
    n : int
        Particle count.
    densities : bool
        Whether the file holds ``PartType0/Density``.
    data_dir : pathlib.Path
        The cache folder (created when missing).
    seed : int
        The realisation of :func:`fieldscope.datasets.clump_positions`.
    log : callable
        Receives one line when a file is generated.

    Returns
    -------
    pathlib.Path
        The file.
    """
    from fieldscope.datasets import clump_positions

    path = snapshot_path(data_dir, n, densities)
    if path.exists():
        return path
    Path(data_dir).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    positions, _, _ = clump_positions(n, seed=seed)
    positions *= BOX
    positions = positions[morton_order(positions, BOX)]
    h = smoothing_lengths(positions, seed)
    mass = 1.0 / n
    rho = N_NGB * mass / (4.0 / 3.0 * np.pi * h**3)
    coordinates = positions.astype(np.float32)
    del positions
    coordinates[coordinates >= BOX] -= BOX  # the clip to [0, 1] leaves some on the far face: wrap them
    columns = {
        "Coordinates": coordinates,
        "Masses": np.full(n, mass, dtype=np.float32),
        "SmoothingLength": h.astype(np.float32),
        "ParticleIDs": np.arange(1, n + 1, dtype=np.uint32),
    }
    _write(snapshot_path(data_dir, n, False), columns)
    _write(snapshot_path(data_dir, n, True), {**columns, "Density": rho.astype(np.float32)})
    log(f"generated {n:,} particles (with and without densities) in {time.perf_counter() - t0:.1f} s")
    return path


def arepo_cells(n: int, data_dir: Path = DEFAULT_DIR, seed: int = 0, log=print) -> Path:
    """The Arepo HDF5 file of ``n`` Voronoi cells (:func:`fieldscope.datasets.voronoi_cloud`), unless cached."""
    from fieldscope.datasets import voronoi_cloud

    path = cells_path(data_dir, n)
    if path.exists():
        return path
    Path(data_dir).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    cloud = voronoi_cloud(n, seed=seed)
    positions = cloud.positions * BOX
    order = morton_order(positions, BOX)
    coordinates = positions[order].astype(np.float32)
    coordinates[coordinates >= BOX] -= BOX
    columns = {
        "Coordinates": coordinates,
        "Masses": np.asarray(cloud.attributes["masses"])[order].astype(np.float32),
        "Density": (np.asarray(cloud.attributes["density"])[order] / BOX**3).astype(np.float32),
        "ParticleIDs": np.arange(1, n + 1, dtype=np.uint32),
    }
    _write(path, columns)
    log(f"generated {n:,} Voronoi cells in {time.perf_counter() - t0:.1f} s")
    return path


def sheet_path(data_dir: Path, side: int) -> Path:
    """Where the dark-matter file of ``side``³ particles is cached."""
    return Path(data_dir) / f"sheet_{VERSION}_n{side}.hdf5"


def dark_matter(side: int, data_dir: Path = DEFAULT_DIR, seed: int = 0, log=print) -> Path:
    """The Gadget HDF5 dark matter of a ``side``³ Zel'dovich sheet (:func:`fieldscope.datasets.sheet`, past
    shell crossing) in the periodic box, in space-filling-curve order, IDs placing each particle on its
    Lagrangian grid, unless cached."""
    from fieldscope.datasets import sheet

    path = sheet_path(data_dir, side)
    if path.exists():
        return path
    Path(data_dir).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    positions = sheet(n=side, box=BOX, seed=seed).positions
    order = morton_order(positions, BOX)
    columns = {
        "Coordinates": positions[order].astype(np.float32),
        "Masses": np.full(len(order), 1.0 / len(order), np.float32),
        "ParticleIDs": (order + 1).astype(np.uint32),
    }
    _write(path, columns, part=1)
    log(f"generated a {side}³ dark-matter sheet in {time.perf_counter() - t0:.1f} s")
    return path

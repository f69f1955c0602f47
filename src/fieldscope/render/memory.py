"""What a render needs in memory beyond its field, from the data structures it builds: checked against
the device's free memory before anything is prepared, so a render that would not fit is refused in one line
naming the bytes (:func:`fieldscope.render.film.check_memory`) instead of failing half-way.

Bytes per particle (float32 device arrays; measured peaks in ``benchmarks/bench_e2e.py``):

* SPH projection (:mod:`.integrators.sph_projection_inputs`): image-plane positions relative to the field's
  centre (12) and supports (4) kept per field, the weights (4), and per render the projected positions (12)
  and weights (4): :data:`PROJECTION_BYTES` = 36, for each particle and each periodic image (about a quarter
  more particles in a box whose supports reach its faces), plus the pyramid's lattices, one copy per scatter
  group on the CPU.
* Cell-table walk (stochastic and exact DVR, :mod:`fieldscope.sph.cellgrid`), from the tables' plan (their
  cells, known before they are built): per particle its 32-byte record and place in the table
  (:data:`CELL_PARTICLE_BYTES`), per cell its start, near-cell bit and rank, and at most an importance and a
  typical value (:data:`CELL_BYTES`); while a level is placed, its particles' indices, table coordinates,
  cell ids, shuffle keys and permutation (:data:`CELL_BUILD_BYTES`) and every particle's level.
* Resampling (:mod:`fieldscope.resample.sph_grid`): the voxel pyramid (float32, its conserving margins
  included), one copy per scatter group on the CPU as for projections, and the grid cut out of it (4 per
  voxel); per particle its grid coordinates, support, weight and place on the space-filling curve
  (:data:`~fieldscope.resample.sph_grid.PARTICLE_BYTES`).
"""

from __future__ import annotations

import numpy as np

#: Bytes per particle (and per periodic image) of an SPH projection.
PROJECTION_BYTES = 36
#: Share of extra periodic images assumed for a periodic box before they are counted.
IMAGE_SHARE = 0.25
#: Bytes per particle of the cell tables the stochastic and exact DVR walk: record (32) and order (4).
CELL_PARTICLE_BYTES = 36
#: Bytes per cell: start (4), near-cell bit and rank (1/4), importance and typical value (12, at most).
CELL_BYTES = 16.25
#: Bytes per particle of the level being placed: indices (8), table coordinates (12), cell ids (8), shuffle
#: keys (8), their sort (16) and the permutation (8); per cell of it, its counts and their sums (16) and the
#: near-cell masks and list (2 + 12 at most).
CELL_BUILD_BYTES = 60
CELL_BUILD_CELL_BYTES = 30


def lattice_bytes(width: int, height: int, device: str) -> int:
    """The projection pyramid's lattices (4/3 of the margined image, float32), per
    :func:`fieldscope.device.scatter_copies`."""
    from ..device import scatter_copies
    from ..sph.pyramid import MARGIN

    floats = (width + 2 * MARGIN) * (height + 2 * MARGIN) * 4 // 3
    return 4 * floats * scatter_copies(device)


def projection_bytes(field, width: int, height: int, device: str) -> int:
    """Bytes an SPH projection of ``field`` allocates beyond the field's arrays."""
    n = len(field.positions)
    images = IMAGE_SHARE * n if field.periodic else 0.0
    return int(PROJECTION_BYTES * (n + images)) + lattice_bytes(width, height, device)


def cell_table_bytes(field, axis: int = 0) -> int:
    """Bytes the cell tables (rows along world axis ``axis``) of the stochastic (and exact) DVR of ``field``
    allocate at their peak: while the largest level is placed, or once the records are written."""
    from ..sph.cellgrid import cell_table_plan

    n = len(field.positions)
    plan = cell_table_plan(field, axis)
    level_cells = [int(np.prod(shape[1])) + 1 for _, _, shape in plan]
    cells = sum(level_cells)
    counts = [count for _, count, _ in plan]
    placing = max(CELL_BUILD_BYTES * m + CELL_BUILD_CELL_BYTES * c for m, c in zip(counts, level_cells, strict=True))
    build = 4 * n + 4 * cells + 2 * n + placing
    return int(max(build, CELL_PARTICLE_BYTES * n + CELL_BYTES * cells))


def resample_bytes(field, n: int, device: str, bounds=None) -> int:
    """Bytes an exact resampling of the SPH ``field`` to ``n`` voxels along the longest side of ``bounds``
    (default the field's) allocates (:func:`fieldscope.resample.sph_grid.deposit_bytes`)."""
    from ..resample.sph_grid import deposit_bytes

    return deposit_bytes(field, n, device, bounds)

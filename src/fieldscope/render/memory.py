"""What a render needs in memory beyond its field, from the data structures it builds: checked against
the device's free memory before anything is prepared, so a render that would not fit is refused in one line
naming the bytes (:func:`fieldscope.render.film.check_memory`) instead of failing half-way.

Bytes per particle (float32 device arrays; measured peaks in ``benchmarks/bench_e2e.py``):

* SPH projection (:mod:`.integrators.sph_projection_inputs`): image-plane positions relative to the field's
  centre (12) and supports (4) kept per field, the weights (4), and per render the projected positions (12)
  and weights (4): :data:`PROJECTION_BYTES` = 36, for each particle and each periodic image (about a quarter
  more particles in a box whose supports reach its faces), plus the pyramid's lattices, one copy per scatter
  group on the CPU.
* Cell-table walk (stochastic and exact DVR, :mod:`fieldscope.sph.cellgrid`): one 32-byte record per particle
  and its place in the table (8), plus the table's build (cell ids, sort keys and the permutation: 32 more,
  while it is built): :data:`CELL_TABLE_BYTES` = 72.
* Resampling (:mod:`fieldscope.resample.sph_grid`): the voxel pyramid (float32, its conserving margins
  included), one copy per scatter group on the CPU as for projections, and the grid cut out of it (4 per
  voxel); per particle its grid coordinates, support, weight and place on the space-filling curve
  (:data:`RESAMPLE_PARTICLE_BYTES`).
"""

from __future__ import annotations

import numpy as np

#: Bytes per particle (and per periodic image) of an SPH projection.
PROJECTION_BYTES = 36
#: Share of extra periodic images assumed for a periodic box before they are counted.
IMAGE_SHARE = 0.25
#: Bytes per particle of the cell tables the stochastic and exact DVR walk.
CELL_TABLE_BYTES = 72
#: Bytes per particle of a resampling: grid coordinates (12), support (4), weight (4), Morton order (8).
RESAMPLE_PARTICLE_BYTES = 28


def scatter_copies(device: str) -> int:
    """Copies of a scatter target alive at once: one per scatter group on the CPU
    (:func:`fieldscope.device.scatter`), plus the sum; one on CUDA, plus its host copy."""
    from .. import device as devices

    return (devices.SCATTER_GROUPS * devices.cpu_workers() if device == "cpu" else 1) + 1


def lattice_bytes(width: int, height: int, device: str) -> int:
    """The projection pyramid's lattices (4/3 of the margined image, float32), per :func:`scatter_copies`."""
    from ..sph.pyramid import MARGIN

    floats = (width + 2 * MARGIN) * (height + 2 * MARGIN) * 4 // 3
    return 4 * floats * scatter_copies(device)


def projection_bytes(field, width: int, height: int, device: str) -> int:
    """Bytes an SPH projection of ``field`` allocates beyond the field's arrays."""
    n = len(field.positions)
    images = IMAGE_SHARE * n if field.periodic else 0.0
    return int(PROJECTION_BYTES * (n + images)) + lattice_bytes(width, height, device)


def cell_table_bytes(field) -> int:
    """Bytes the cell tables of the stochastic (and exact) DVR of ``field`` allocate."""
    return CELL_TABLE_BYTES * len(field.positions)


def resample_bytes(field, n: int, device: str, bounds=None) -> int:
    """Bytes an exact resampling of the SPH ``field`` to ``n`` voxels along the longest side of ``bounds``
    (default the field's) allocates: the voxel pyramid the deposit builds
    (:func:`fieldscope.resample.sph_grid.resample`), per :func:`scatter_copies`, the grid cut out of it, and
    the particles' deposit inputs."""
    from ..resample.sph_grid import COARSE, grid_geometry
    from ..sph import pyramid

    _, voxel, dims = grid_geometry(np.asarray(field.bounds if bounds is None else bounds), n)
    levels = pyramid.levels_for(float(field.support.max(initial=0.0)) / voxel, COARSE)
    floats = int(pyramid.starts(pyramid.dims(dims, levels, pyramid.margins(levels, conserving=True)))[-1])
    voxels = int(np.prod(dims))
    return 4 * floats * scatter_copies(device) + 4 * voxels + RESAMPLE_PARTICLE_BYTES * len(field.positions)

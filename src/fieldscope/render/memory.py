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
* Resampling: the grid (4 per voxel) and its accumulation (8 per voxel, float64), plus the grid renderer's
  float32 copy.
"""

from __future__ import annotations

import numpy as np

#: Bytes per particle (and per periodic image) of an SPH projection.
PROJECTION_BYTES = 36
#: Share of extra periodic images assumed for a periodic box before they are counted.
IMAGE_SHARE = 0.25
#: Bytes per particle of the cell tables the stochastic and exact DVR walk.
CELL_TABLE_BYTES = 72
#: Bytes per voxel of a resampled grid while it is built and drawn.
RESAMPLE_VOXEL_BYTES = 16


def lattice_bytes(width: int, height: int, device: str) -> int:
    """The projection pyramid's lattices (4/3 of the margined image, float32), one per scatter group on
    the CPU (:func:`fieldscope.device.scatter`) and one on CUDA."""
    from .. import device as devices
    from ..sph.pyramid import MARGIN

    floats = (width + 2 * MARGIN) * (height + 2 * MARGIN) * 4 // 3
    copies = devices.SCATTER_GROUPS * devices.cpu_workers() if device == "cpu" else 1
    return 4 * floats * (copies + 1)


def projection_bytes(field, width: int, height: int, device: str) -> int:
    """Bytes an SPH projection of ``field`` allocates beyond the field's arrays."""
    n = len(field.positions)
    images = IMAGE_SHARE * n if field.periodic else 0.0
    return int(PROJECTION_BYTES * (n + images)) + lattice_bytes(width, height, device)


def cell_table_bytes(field) -> int:
    """Bytes the cell tables of the stochastic (and exact) DVR of ``field`` allocate."""
    return CELL_TABLE_BYTES * len(field.positions)


def resample_bytes(n: int, bounds) -> int:
    """Bytes of a resampling to ``n`` voxels along the longest side of ``bounds``."""
    extent = np.ptp(np.asarray(bounds, dtype=np.float64), axis=0)
    dims = np.maximum(np.ceil(extent / (extent.max() / n)), 1)
    return int(RESAMPLE_VOXEL_BYTES * np.prod(dims))

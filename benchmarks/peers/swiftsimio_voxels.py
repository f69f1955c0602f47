"""Peer: swiftsimio's parallel voxel deposit of a Gadget HDF5 file's gas onto a grid, as a whole process.

    python swiftsimio_voxels.py FILE OUT.npy [--grid 256]

Reads ``PartType0`` Coordinates, Masses and SmoothingLength with h5py and calls the scatter that
``swiftsimio.visualisation.volume_render.render_gas_voxel_grid(..., parallel=True)`` runs
(``volume_render_backends.backends_parallel["scatter"]``: each particle's 3-D Wendland C2 sampled at the
voxel centres it covers) over the whole periodic box: positions in box units, h = H / 1.936492 (its
support is γ h; the file's SmoothingLength is the support H). The density grid (mass per volume, indexed
[x, y, z]) is saved with ``numpy.save`` and its extent as ``OUT.npy.json``. Prints nothing.
"""

import argparse
import json

import numpy as np
from _gas import read_gas  # beside this script
from swiftsimio.visualisation.slice_backends.sph import kernel_gamma
from swiftsimio.visualisation.volume_render_backends import backends_parallel

parser = argparse.ArgumentParser()
parser.add_argument("file")
parser.add_argument("out")
parser.add_argument("--grid", type=int, default=256)
a = parser.parse_args()
box, pos, m, h = read_gas(a.file, kernel_gamma)
x, y, z = (pos[:, i].astype(np.float64) / box for i in range(3))
del pos
grid = backends_parallel["scatter"](x, y, z, m, h, a.grid, 1.0, 1.0, 1.0) / box**3
np.save(a.out, grid)
with open(a.out + ".json", "w") as f:
    json.dump({"extent": [0.0, box] * 3, "shape": list(grid.shape)}, f)

"""Peer: swiftsimio's parallel ``fast`` projection of a Gadget HDF5 file's gas, as a whole process.

    python swiftsimio_projection.py FILE OUT.png [--size 1024]

Reads ``PartType0`` Coordinates, Masses and SmoothingLength with h5py and calls the scatter that
``swiftsimio.visualisation.projection.project_pixel_grid(..., backend="fast", parallel=True)`` runs
(``projection_backends.backends_parallel["fast"]``) over the whole periodic box seen down z: positions in
box units, h = H / 1.897367 (swiftsimio's 2-D Wendland C2 has support γ h; the file's SmoothingLength is
the support H, Gadget's convention), masses as weights. The column density (mass per area) is saved as a
log-scaled PNG over its 1st–99th percentile (matplotlib ``imsave``, no axes) and the image's extent as
``OUT.png.json``. Prints nothing.
"""

import argparse
import json

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from _gas import read_gas  # noqa: E402 (beside this script)
from swiftsimio.visualisation.projection_backends import backends_parallel  # noqa: E402
from swiftsimio.visualisation.projection_backends.kernels import kernel_gamma  # noqa: E402

parser = argparse.ArgumentParser()
parser.add_argument("file")
parser.add_argument("out")
parser.add_argument("--size", type=int, default=1024)
a = parser.parse_args()
box, pos, m, h = read_gas(a.file, kernel_gamma)
x = pos[:, 0].astype(np.float64) / box
y = pos[:, 1].astype(np.float64) / box
del pos
image = backends_parallel["fast"](x, y, m, h, a.size, 1.0, 1.0) / box**2  # [x, y], mass per area
picture = image.T[::-1]  # rows from the top, x to the right
positive = picture[picture > 0]
lo, hi = np.percentile(positive, [1, 99]) if positive.size else (1.0, 10.0)
with np.errstate(divide="ignore"):
    plt.imsave(a.out, np.log10(picture), cmap="inferno", vmin=np.log10(lo), vmax=np.log10(hi))
with open(a.out + ".json", "w") as f:
    json.dump({"extent": [0.0, box, 0.0, box], "shape": list(picture.shape)}, f)

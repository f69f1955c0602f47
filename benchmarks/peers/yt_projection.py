"""Peer: yt 4's ``ProjectionPlot`` of a Gadget HDF5 file's gas density down z, as a whole process.

    python yt_projection.py FILE OUT.png [--size 1024]

``yt.load`` (the Gadget HDF5 frontend: cubic kernel with support = SmoothingLength, the file's masses and
densities), ``ProjectionPlot(ds, "z", ("gas", "density"))`` centred on the box with width = the box and
``buff_size`` = size², so its image spends every pixel on the box, saved as a PNG with axes and a colour
bar (yt's default figure). yt writes its particle index (``FILE.index*.ewah``) beside the file on the first
load and reads it afterwards. The extent is saved as ``OUT.png.json``. Prints nothing (logging off).
"""

import argparse
import json

import yt

parser = argparse.ArgumentParser()
parser.add_argument("file")
parser.add_argument("out")
parser.add_argument("--size", type=int, default=1024)
a = parser.parse_args()
yt.set_log_level(50)
ds = yt.load(a.file)
left, right = ds.domain_left_edge.to("kpc"), ds.domain_right_edge.to("kpc")
width = float((right - left)[0])
plot = yt.ProjectionPlot(
    ds, "z", ("gas", "density"), center=(left + right) / 2, width=(width, "kpc"), buff_size=(a.size, a.size)
)
plot.save(a.out)
frb = plot.frb
bounds = [float(b.to("kpc")) for b in frb.bounds]
with open(a.out + ".json", "w") as f:
    json.dump({"extent": bounds, "shape": list(frb[("gas", "density")].shape)}, f)

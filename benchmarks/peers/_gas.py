"""What the swiftsimio peers read: a Gadget HDF5 file's gas, with h5py, in swiftsimio's units."""

import h5py
import numpy as np


def read_gas(path: str, kernel_gamma: float):
    """The box size, positions (as stored), masses (float32) and smoothing lengths h = H / (γ box) in box
    units (float32; the file's SmoothingLength is the support H, Gadget's convention)."""
    with h5py.File(path, "r") as h5:
        box = float(np.ravel(h5["Header"].attrs["BoxSize"])[0])
        gas = h5["PartType0"]
        pos = gas["Coordinates"][()]
        m = gas["Masses"][()].astype(np.float32)
        h = (gas["SmoothingLength"][()] / (kernel_gamma * box)).astype(np.float32)
    return box, pos, m, h

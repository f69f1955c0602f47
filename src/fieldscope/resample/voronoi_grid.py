"""Voronoi cells onto a regular grid: the nearest or linear reconstruction at voxel centres, or voxel means.

``nearest`` and ``linear`` sample the reconstruction (:mod:`fieldscope.fields.voronoi`) at each voxel
centre. ``mean`` (mass-conserving) averages the nearest-cell field over :data:`SUBSAMPLES`³ stratified
points per voxel, so each voxel holds the volume-weighted mean of the cells that overlap it; for density
that is mass per voxel volume, and the grid's mass converges to the cells' (∫ρ over the tessellation) as
the voxels shrink or the subsamples grow. One grid row runs per thread, each sample located by a greedy
walk from the previous one's cell.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import numpy as np
import warp as wp

from .. import device as devices
from .. import progress
from ..device import KERNEL_OPTIONS, kernel_factory
from ..errors import InvalidParameterError
from ..fields.base import DeviceRequest
from ..fields.voronoi import VoronoiData, voronoi_locate, voronoi_seed, voronoi_value
from .sph_grid import check_spread, grid_geometry, resampled_grid

#: Subsamples per voxel side for the mass-conserving mean.
SUBSAMPLES = 3

METHODS = ("nearest", "linear", "mean")


@progress.staged("resample")
def resample(field, n: int, method: str = "nearest", device: str = "auto", bounds=None):
    """Resample a :class:`~fieldscope.fields.voronoi.VoronoiField` onto ``n`` voxels along its longest side;
    a :class:`~fieldscope.fields.grid.GridField` of the selected field."""
    if method not in METHODS:
        raise InvalidParameterError(f"unknown Voronoi resampling method '{method}' (use {', '.join(METHODS)})")
    dev = devices.resolve(device)
    if bounds is None:
        check_spread(field, n, "cells")
    origin, voxel, dims = grid_geometry(np.asarray(field.bounds if bounds is None else bounds), n)
    linear = method == "linear"
    data = field.device_arg(dev, DeviceRequest(linear=linear))
    sub = SUBSAMPLES if method == "mean" else 1
    out = wp.zeros(int(np.prod(dims)), dtype=wp.float32, device=dev)
    args = [data, wp.vec3(*map(float, origin)), float(voxel), wp.vec3i(*dims), sub, out]
    devices.launch(voronoi_rows_kernel(), dims[0] * dims[1], args, dev)
    values = out.numpy().reshape(dims)
    return resampled_grid(values, origin, voxel, field, method)


@kernel_factory(variants=lambda: [()])
def voronoi_rows_kernel() -> wp.Kernel:
    """Kernel ``(offset, cells, origin, voxel, dims, sub, out)``: one grid row along z per thread, each voxel
    the mean of sub³ stratified samples, every sample located from the previous one's cell."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def voronoi_rows(
        offset: int,
        v: VoronoiData,
        origin: wp.vec3,
        voxel: float,
        dims: wp.vec3i,
        sub: int,
        out: wp.array(dtype=wp.float32),
    ):
        row = wp.tid() + offset
        i = row // dims[1]
        j = row % dims[1]
        inv = 1.0 / float(sub)
        c = voronoi_seed(v, origin + wp.vec3(float(i), float(j), 0.0) * voxel)
        for k in range(dims[2]):
            total = float(0.0)
            for a in range(sub):
                for b in range(sub):
                    for s in range(sub):
                        q = wp.vec3(
                            float(i) + (float(a) + 0.5) * inv,
                            float(j) + (float(b) + 0.5) * inv,
                            float(k) + (float(s) + 0.5) * inv,
                        )
                        p = origin + q * voxel
                        c = voronoi_locate(v, p, c)
                        total = total + voronoi_value(v, c, p)
            out[row * dims[2] + k] = total * inv * inv * inv

    return voronoi_rows

"""Voronoi cells onto a regular grid: the nearest or linear reconstruction at voxel centres, or voxel means.

``nearest`` and ``linear`` sample the reconstruction (:mod:`fieldscope.fields.voronoi`) at each voxel
centre. ``mean`` (mass-conserving) averages the nearest-cell field over :data:`SUBSAMPLES`³ stratified
points per voxel, so each voxel holds the volume-weighted mean of the cells that overlap it; for density
that is mass per voxel volume, and the grid's mass converges to the cells' (∫ρ over the tessellation) as
the voxels shrink or the subsamples grow.
"""

from __future__ import annotations

import numpy as np

from .. import device as devices
from ..errors import InvalidParameterError
from .points import sample_points
from .sph_grid import grid_geometry

#: Subsamples per voxel side for the mass-conserving mean.
SUBSAMPLES = 3
#: Most points sampled in one launch.
CHUNK = 1 << 22

METHODS = ("nearest", "linear", "mean")


def resample(field, n: int, method: str = "nearest", device: str = "auto", bounds=None):
    """Resample a :class:`~fieldscope.fields.voronoi.VoronoiField` onto ``n`` voxels along its longest side;
    a :class:`~fieldscope.fields.grid.GridField` of the selected field."""
    from ..fields.grid import GridField

    if method not in METHODS:
        raise InvalidParameterError(f"unknown Voronoi resampling method '{method}' (use {', '.join(METHODS)})")
    dev = devices.resolve(device)
    origin, voxel, dims = grid_geometry(np.asarray(field.bounds if bounds is None else bounds), n)
    linear = method == "linear"
    data = field.device_data(dev, linear)
    key = ("voronoi", "linear" if linear else "nearest")
    offsets = [0.5] if method != "mean" else list((np.arange(SUBSAMPLES) + 0.5) / SUBSAMPLES)
    values = np.zeros(dims, dtype=np.float64)
    for ox in offsets:
        for oy in offsets:
            for oz in offsets:
                values += _sample_grid(key, data, origin, voxel, dims, (ox, oy, oz), dev)
    values /= len(offsets) ** 3
    return GridField(
        values.astype(np.float32),
        spacing=(voxel,) * 3,
        origin=origin,
        name=field.name,
        units=field.units,
        length_units=field.length_units,
        source=field.source,
        meta={"resampled": method, "from": "voronoi"},
    )


def _sample_grid(key, data, origin, voxel, dims, offset, dev) -> np.ndarray:
    """The field at ``origin + (index + offset) · voxel`` over the grid, x slowest (chunked launches)."""
    nx, ny, nz = dims
    out = np.empty(nx * ny * nz)
    plane = ny * nz
    j, k = np.meshgrid(np.arange(ny), np.arange(nz), indexing="ij")
    yz = np.stack([(j.ravel() + offset[1]) * voxel, (k.ravel() + offset[2]) * voxel], axis=1) + origin[1:]
    rows = max(1, CHUNK // plane)
    for x0 in range(0, nx, rows):
        xs = np.arange(x0, min(nx, x0 + rows))
        pts = np.empty((len(xs) * plane, 3))
        pts[:, 0] = np.repeat(origin[0] + (xs + offset[0]) * voxel, plane)
        pts[:, 1:] = np.tile(yz, (len(xs), 1))
        out[x0 * plane : (x0 + len(xs)) * plane] = sample_points(key, data, pts, dev)
    return out.reshape(dims)

"""SPH → regular grid: point sampling at voxel centres, or the exact kernel integral over each voxel.

``exact`` gives voxel v the mass Σ_j m_j f_j(v), f_j(v) = ∫_v W(|x − x_j|, H_j) dV, by s³ sub-voxel midpoint
quadrature (s = ⌈4 Δ / H⌉ ≤ 8) normalised per particle so that Σ_v f_j(v) = 1: total mass is conserved to
rounding, and particles under Δ/8 put their mass in the voxel holding their centre. Density is mass / voxel
volume; an attribute A is resampled as its mass-weighted mean Σ m A f / Σ m f. This is the "volume
resampling" baseline of Piochowiak, Rapp & Dachsbacher (2020). Both passes gather (no atomics), so the
result is the same on every run and device.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import numpy as np
import warp as wp

from .. import device as devices
from ..device import KERNEL_OPTIONS, kernel_factory
from ..errors import InvalidParameterError, ResourceError
from ..sph.kernels import DEVICE_KERNELS
from .points import sample_points

MAX_SUB = 8


@wp.struct
class VoxelData:
    x: wp.array(dtype=wp.vec3)  # particle positions, level-sorted
    h: wp.array(dtype=wp.float32)
    m: wp.array(dtype=wp.float32)  # what is deposited (mass, or mass × attribute)
    norm: wp.array(dtype=wp.float64)
    grids: wp.array(dtype=wp.uint64)
    offsets: wp.array(dtype=wp.int32)
    radii: wp.array(dtype=wp.float32)
    levels: int
    origin: wp.vec3
    voxel: float
    nx: int
    ny: int
    nz: int


def _voxel_funcs(kernel: str):
    w_kernel = DEVICE_KERNELS[kernel]

    @wp.func
    def fraction(g: VoxelData, j: int, i: int, k: int, l: int) -> wp.float64:
        """∫ W over voxel (i, k, l) of particle j, by s³ midpoint quadrature."""
        h = g.h[j]
        s = wp.clamp(int(wp.ceil(4.0 * g.voxel / h)), 1, MAX_SUB)
        step = g.voxel / float(s)
        first = g.origin + wp.vec3(float(i), float(k), float(l)) * g.voxel + wp.vec3(0.5 * step)
        acc = wp.float64(0.0)  # float64 sums: the fractions must add up to 1 to ~1e-7
        ih = 1.0 / h
        for a in range(s):
            for b in range(s):
                for c in range(s):
                    p = first + wp.vec3(float(a), float(b), float(c)) * step
                    acc = acc + wp.float64(w_kernel(wp.length(p - g.x[j]) * ih))
        return acc * wp.float64(step * step * step * ih * ih * ih)

    return fraction


@kernel_factory(variants=lambda: [(k,) for k in DEVICE_KERNELS])
def voxel_normaliser_kernel(kernel: str) -> wp.Kernel:
    """Kernel ``(offset, grid)``: norm[j] = Σ over particle j's voxels of its fractions (1 if large)."""
    fraction = _voxel_funcs(kernel)

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def normalise(offset: int, g: VoxelData):
        j = wp.tid() + offset
        h = g.h[j]
        total = wp.float64(1.0)
        if h * float(MAX_SUB) >= g.voxel and h < 8.0 * g.voxel:
            lo = (g.x[j] - wp.vec3(h) - g.origin) / g.voxel
            hi = (g.x[j] + wp.vec3(h) - g.origin) / g.voxel
            total = wp.float64(0.0)
            for i in range(int(wp.floor(lo[0])), int(wp.floor(hi[0])) + 1):
                for k in range(int(wp.floor(lo[1])), int(wp.floor(hi[1])) + 1):
                    for l in range(int(wp.floor(lo[2])), int(wp.floor(hi[2])) + 1):
                        total = total + fraction(g, j, i, k, l)
        g.norm[j] = total

    return normalise


@kernel_factory(variants=lambda: [(k,) for k in DEVICE_KERNELS])
def voxel_gather_kernel(kernel: str) -> wp.Kernel:
    """Kernel ``(offset, grid, out)``: out[voxel] = Σ_j m_j f_j(voxel) / norm_j."""
    fraction = _voxel_funcs(kernel)

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def gather(offset: int, g: VoxelData, out: wp.array(dtype=wp.float64)):
        vid = wp.tid() + offset
        l = vid % g.nz
        k = (vid // g.nz) % g.ny
        i = vid // (g.nz * g.ny)
        centre = g.origin + (wp.vec3(float(i), float(k), float(l)) + wp.vec3(0.5)) * g.voxel
        reach = 0.867 * g.voxel  # half the voxel diagonal
        acc = wp.float64(0.0)
        for level in range(g.levels):
            query = wp.hash_grid_query(g.grids[level], centre, g.radii[level] + reach)
            n = int(0)
            while wp.hash_grid_query_next(query, n):
                j = n + g.offsets[level]
                h = g.h[j]
                d = wp.abs(g.x[j] - centre)
                if d[0] < h + 0.5 * g.voxel and d[1] < h + 0.5 * g.voxel and d[2] < h + 0.5 * g.voxel:
                    if h * float(MAX_SUB) < g.voxel:  # under Δ/8: all of it to the voxel of its centre
                        c = (g.x[j] - g.origin) / g.voxel
                        if int(wp.floor(c[0])) == i and int(wp.floor(c[1])) == k and int(wp.floor(c[2])) == l:
                            acc = acc + wp.float64(g.m[j])
                    elif g.norm[j] > wp.float64(0.0):
                        acc = acc + wp.float64(g.m[j]) * fraction(g, j, i, k, l) / g.norm[j]
        out[vid] = acc

    return gather


def grid_geometry(bounds: np.ndarray, n: int) -> tuple[np.ndarray, float, tuple[int, int, int]]:
    """Origin, cubic voxel size and dims of a grid with ``n`` voxels along the longest side of ``bounds``."""
    if n < 1:
        raise InvalidParameterError(f"--grid must be at least 1 (got {n})")
    extent = bounds[1] - bounds[0]
    voxel = float(extent.max()) / n
    dims = tuple(int(max(1, np.ceil(e / voxel - 1e-9))) for e in extent)
    if np.prod(dims, dtype=np.int64) * 4 * 3 > 16 << 30:
        raise ResourceError(f"a {'x'.join(map(str, dims))} grid needs more than 16 GiB")
    return bounds[0].astype(np.float64), voxel, dims


def resample(field, n: int, method: str = "exact", device: str = "auto", bounds=None):
    """Resample an SPH field onto a regular grid of ``n`` voxels along its longest side.

    Returns a :class:`~fieldscope.fields.grid.GridField` of the selected field: density (mass / voxel
    volume) or the mass-weighted mean of an attribute for ``exact``; the SPH interpolant at voxel centres
    for ``point``.
    """
    from ..fields.grid import GridField

    dev = devices.resolve(device)
    origin, voxel, dims = grid_geometry(np.asarray(field.bounds if bounds is None else bounds), n)
    if method == "point":
        axes = [origin[a] + (np.arange(dims[a]) + 0.5) * voxel for a in range(3)]
        centres = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        values = sample_points(("sph", field.kernel), field.device_data(dev), centres, dev).reshape(dims)
    elif method == "exact":
        mass = _deposit(field, None, origin, voxel, dims, dev)
        if field.name in ("density", "masses"):
            values = mass / voxel**3 if field.name == "density" else mass
        else:
            weighted = _deposit(field, field.masses * field.particle_values(), origin, voxel, dims, dev)
            with np.errstate(invalid="ignore", divide="ignore"):
                values = np.where(mass > 0, weighted / mass, 0.0)
    else:
        raise InvalidParameterError(f"unknown resampling method '{method}' (use exact or point)")
    return GridField(
        values.astype(np.float32),
        spacing=(voxel,) * 3,
        origin=origin,
        name=field.name,
        units=field.units,
        length_units=field.length_units,
        source=field.source,
        meta={"resampled": method, "from": field.kind},
    )


def _deposit(field, weights, origin, voxel, dims, dev) -> np.ndarray:
    pg = field.particle_grid(dev)
    order = pg.order
    w = field.masses if weights is None else np.asarray(weights, dtype=np.float64)
    g = VoxelData()
    g.x = pg.points
    g.h = wp.array(field.support[order].astype(np.float32), dtype=wp.float32, device=dev)
    g.m = wp.array(w[order].astype(np.float32), dtype=wp.float32, device=dev)
    g.norm = wp.zeros(len(order), dtype=wp.float64, device=dev)
    g.grids, g.offsets, g.radii, g.levels = pg.ids, pg.offsets, pg.radii, pg.levels
    g.origin = wp.vec3(*origin)
    g.voxel = voxel
    g.nx, g.ny, g.nz = dims
    devices.launch(voxel_normaliser_kernel(field.kernel), len(order), [g], dev)
    out = wp.zeros(int(np.prod(dims)), dtype=wp.float64, device=dev)
    devices.launch(voxel_gather_kernel(field.kernel), int(np.prod(dims)), [g, out], dev)
    return out.numpy().astype(np.float64).reshape(dims)

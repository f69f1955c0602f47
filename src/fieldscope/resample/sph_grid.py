"""SPH → regular grid: point sampling at voxel centres, or the kernel integrated over each voxel.

``exact`` gives voxel v the mass Σ_j m_j f_j(v), f_j(v) = ∫_v W(|x − x_j|, H_j) dV, scattered per particle:

* H < :data:`COARSE` voxels: the eight-corner difference of the kernel's cumulative volume table
  (:func:`~fieldscope.sph.kernels.volume_table`), exact to the table's interpolation (~1e-4 of the
  particle's mass per voxel); the fractions telescope, so Σ_v f_j(v) = 1 to rounding, for particles far
  below a voxel too.
* larger particles: the cell-centre value plus (Δ²/24)∇²W, the cell average to O((Δ/H)⁴), divided by the
  particle's sum over all its cells, so Σ_v f_j(v) = 1 again; particles over 2 × COARSE voxels are sampled
  as quadratic B-spline coefficients on the level of a pyramid (:mod:`fieldscope.sph.pyramid`) where they
  span COARSE to 2 × COARSE cells, and the levels are refined into the grid by B-spline subdivision, whose
  weights are positive and preserve lattice sums: no voxel of positive data goes below zero.

When the grid holds every support (the default bounds), the lattices' margins are wide enough for
everything interpolation puts past the edge, and the edge voxels take it back: total mass is conserved to
rounding. Density is mass / voxel volume; an attribute A is resampled as its mass-weighted mean
Σ m A f / Σ m f. This is the "volume resampling" baseline of Piochowiak, Rapp & Dachsbacher (2020).
Scattering adds with atomics on CUDA and into per-thread copies on the CPU
(:func:`fieldscope.device.scatter`), walking particles in Morton order.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import math

import numpy as np
import warp as wp

from .. import device as devices
from .. import progress
from ..device import KERNEL_OPTIONS, kernel_factory
from ..errors import InvalidParameterError, ResourceError
from ..fields.points import sample_points
from ..sph import pyramid
from ..sph.kernels import kernel_table, volume_table

#: Supports (in cells) under which cell integrals come from the cumulative volume table, and from which
#: particles move up the pyramid (:mod:`fieldscope.sph.pyramid`), where they span COARSE to 2 COARSE cells.
COARSE = 3.0

#: One plane of the corner values of V for a table-integrated particle: H < COARSE voxels spans at most
#: ⌈2 COARSE⌉ + 1 cells, so ⌈2 COARSE⌉ + 2 corners, per axis (sized from COARSE, so changing it stays safe).
Plane = wp.types.vector(length=(math.ceil(2 * COARSE) + 2) ** 2, dtype=wp.float32)


@wp.struct
class VoxelData:
    x: wp.array(dtype=wp.vec3)  # particle positions in voxel units from the grid origin
    h: wp.array(dtype=wp.float32)  # support radius in voxels
    m: wp.array(dtype=wp.float32)  # what is deposited (mass, or mass × attribute)
    kernel: wp.array2d(dtype=wp.float32)  # σw and ∇²σw against q²
    volume: wp.array3d(dtype=wp.float32)  # cumulative volume table V[z, y, x]
    level_start: wp.array(dtype=wp.int32)  # flat offset of each pyramid lattice
    level_dims: wp.array(dtype=wp.vec3i)
    level_margin: wp.array(dtype=wp.int32)
    levels: int


@wp.func
def cumulative(g: VoxelData, x: float, y: float, z: float) -> float:
    """Trilinear lookup of V at x, y, z ∈ [-1, 1] (clamped), units of H."""
    n = g.volume.shape[0]
    fx = wp.clamp(0.5 * x + 0.5, 0.0, 1.0) * float(n - 1)
    fy = wp.clamp(0.5 * y + 0.5, 0.0, 1.0) * float(n - 1)
    fz = wp.clamp(0.5 * z + 0.5, 0.0, 1.0) * float(n - 1)
    i = wp.min(int(fx), n - 2)
    j = wp.min(int(fy), n - 2)
    k = wp.min(int(fz), n - 2)
    tx = fx - float(i)
    ty = fy - float(j)
    tz = fz - float(k)
    v = g.volume
    lo = wp.lerp(wp.lerp(v[k, j, i], v[k, j, i + 1], tx), wp.lerp(v[k, j + 1, i], v[k, j + 1, i + 1], tx), ty)
    hi = wp.lerp(
        wp.lerp(v[k + 1, j, i], v[k + 1, j, i + 1], tx), wp.lerp(v[k + 1, j + 1, i], v[k + 1, j + 1, i + 1], tx), ty
    )
    return wp.lerp(lo, hi, tz)


@wp.func
def smoothed(tab: wp.array2d(dtype=wp.float32), last: float, q2: float, blur: float) -> float:
    """σw(q) + blur ∇²σw(q) from the q² table ``tab`` (0 beyond the support); ``last`` = entries − 1."""
    x = wp.min(q2, 1.0) * last
    i = wp.min(int(x), int(last) - 1)
    f = x - float(i)
    return wp.lerp(tab[0, i], tab[0, i + 1], f) + blur * wp.lerp(tab[1, i], tab[1, i + 1], f)


@kernel_factory(variants=lambda: [()])
def deposit_kernel() -> wp.Kernel:
    """Kernel ``(offset, grid, out)``: add every particle's voxel masses into ``out`` (x fastest)."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def deposit(offset: int, g: VoxelData, out: wp.array(dtype=wp.float32)):
        j = wp.tid() + offset
        # The pyramid level where the particle spans under 2 × COARSE cells (level 0 for anything smaller).
        level = int(0)
        shrink = float(1.0)
        while level + 1 < g.levels and g.h[j] >= COARSE * 2.0 * shrink:
            level += 1
            shrink = shrink * 2.0
        dims = g.level_dims[level]
        base = g.level_start[level]
        # Cell coordinates on this level's lattice (margin included); deposits in mass per level-0 voxel.
        c = g.x[j] / shrink + wp.vec3(float(g.level_margin[level]))
        r = g.h[j] / shrink
        mj = g.m[j] / (shrink * shrink * shrink)
        inv = 1.0 / r
        x0 = int(wp.floor(c[0] - r))
        x1 = int(wp.floor(c[0] + r))
        y0 = int(wp.floor(c[1] - r))
        y1 = int(wp.floor(c[1] + r))
        z0 = int(wp.floor(c[2] - r))
        z1 = int(wp.floor(c[2] + r))
        nx = dims[0]
        ny = dims[1]
        nz = dims[2]
        if x1 < 0 or y1 < 0 or z1 < 0 or x0 >= nx or y0 >= ny or z0 >= nz:
            return
        if x0 == x1 and y0 == y1 and z0 == z1:
            # Inside one cell: its corners lie outside the support, so the fraction is exactly 1.
            wp.atomic_add(out, base + (z0 * ny + y0) * nx + x0, mj)
        elif r < COARSE:
            # Eight-corner differences; the previous plane of corners stays in registers.
            below = Plane()
            above = Plane()
            w = x1 - x0 + 2
            for b in range(y1 - y0 + 2):
                for a in range(w):
                    below[b * w + a] = cumulative(
                        g, (float(x0 + a) - c[0]) * inv, (float(y0 + b) - c[1]) * inv, (float(z0) - c[2]) * inv
                    )
            for k in range(z0, z1 + 1):
                zt = (float(k + 1) - c[2]) * inv
                for b in range(y1 - y0 + 2):
                    for a in range(w):
                        above[b * w + a] = cumulative(g, (float(x0 + a) - c[0]) * inv, (float(y0 + b) - c[1]) * inv, zt)
                if k >= 0 and k < nz:
                    for jj in range(y0, y1 + 1):
                        if jj >= 0 and jj < ny:
                            b = jj - y0
                            for i in range(wp.max(x0, 0), wp.min(x1, nx - 1) + 1):
                                a = i - x0
                                p = b * w + a
                                q = p + w
                                frac = (above[q + 1] - above[q] - above[p + 1] + above[p]) - (
                                    below[q + 1] - below[q] - below[p + 1] + below[p]
                                )
                                if frac != 0.0:
                                    wp.atomic_add(out, base + (k * ny + jj) * nx + i, mj * frac)
                below = above
        else:
            # Level 0: voxel-centre samples with the Laplacian term, the voxel averages to O((Δ/H)⁴); coarser
            # levels: the B-spline coefficients max(σw − (Δ²/8)∇²σw, 0) (:mod:`~fieldscope.sph.pyramid`).
            # Either is normalised by its sum over the whole support.
            blur = 1.0 / (24.0 * g.h[j] * g.h[j])
            if level > 0:
                blur = -inv * inv / 8.0
            tab = g.kernel
            last = float(tab.shape[1] - 1)
            total = float(0.0)
            for k in range(z0, z1 + 1):
                dz = (float(k) + 0.5 - c[2]) * inv
                for jj in range(y0, y1 + 1):
                    dy = (float(jj) + 0.5 - c[1]) * inv
                    rest = 1.0 - dy * dy - dz * dz
                    if rest > 0.0:
                        reach = wp.sqrt(rest) * r
                        i = int(wp.ceil(c[0] - reach - 0.5))
                        i_end = int(c[0] + reach - 0.5)
                        while i <= i_end:
                            dx = (float(i) + 0.5 - c[0]) * inv
                            total += wp.max(smoothed(tab, last, dx * dx + dy * dy + dz * dz, blur), 0.0)
                            i += 1
            if total > 0.0:
                scale = mj / total
                for k in range(wp.max(z0, 0), wp.min(z1, nz - 1) + 1):
                    dz = (float(k) + 0.5 - c[2]) * inv
                    for jj in range(wp.max(y0, 0), wp.min(y1, ny - 1) + 1):
                        dy = (float(jj) + 0.5 - c[1]) * inv
                        rest = 1.0 - dy * dy - dz * dz
                        if rest > 0.0:
                            reach = wp.sqrt(rest) * r
                            i = wp.max(int(wp.ceil(c[0] - reach - 0.5)), 0)
                            i_end = wp.min(int(c[0] + reach - 0.5), nx - 1)
                            row = base + (k * ny + jj) * nx
                            while i <= i_end:
                                dx = (float(i) + 0.5 - c[0]) * inv
                                value = wp.max(smoothed(tab, last, dx * dx + dy * dy + dz * dz, blur), 0.0)
                                wp.atomic_add(out, row + i, scale * value)
                                i += 1

    return deposit


#: How much longer the longest side of all the particles' bounds may be than that of the central 98 %
#: (:meth:`~fieldscope.fields.sph.SphField.view_bounds`) before resampling refuses: the real files span up to
#: 2.6 times; a stray particle far outside leaves the rest a few voxels (or, in float32, no mass at all).
MAX_SPREAD = 16.0


def grid_geometry(bounds: np.ndarray, n: int) -> tuple[np.ndarray, float, tuple[int, int, int]]:
    """Origin, cubic voxel size and dims of a grid with ``n`` voxels along the longest side of ``bounds``
    (at least two along every axis: a one-voxel axis would read as the flat axis of an image)."""
    if n < 1:
        raise InvalidParameterError(f"--grid must be at least 1 (got {n})")
    extent = bounds[1] - bounds[0]
    voxel = float(extent.max()) / n
    if not (np.isfinite(voxel) and voxel > 0):
        raise InvalidParameterError(f"cannot resample onto a grid spanning {extent.tolist()}")
    dims = tuple(int(max(2, np.ceil(e / voxel - 1e-9))) for e in extent)
    if np.prod(dims, dtype=np.int64) * 4 * 3 > 16 << 30:
        raise ResourceError(f"a {'x'.join(map(str, dims))} grid needs more than 16 GiB")
    return bounds[0].astype(np.float64), voxel, dims


@progress.staged("resample")
def resample(field, n: int, method: str = "exact", device: str = "auto", bounds=None):
    """Resample an SPH field onto a regular grid of ``n`` voxels along its longest side.

    Returns a :class:`~fieldscope.fields.grid.GridField` of the selected field: density (mass / voxel
    volume) or the mass-weighted mean of an attribute for ``exact``; the SPH interpolant at voxel centres
    for ``point``.
    """

    dev = devices.resolve(device)
    if bounds is None:
        check_spread(field, n)
    origin, voxel, dims = grid_geometry(np.asarray(field.bounds if bounds is None else bounds), n)
    if method == "point":
        axes = [origin[a] + (np.arange(dims[a]) + 0.5) * voxel for a in range(3)]
        centres = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        values = sample_points(("sph", field.kernel), field.device_arg(dev), centres, dev).reshape(dims)
    elif method == "exact":
        from ..render.memory import check_memory

        need = deposit_bytes(field, n, dev, bounds)
        check_memory(need, dev, f"resampling {len(field.positions):,} particles to {'x'.join(map(str, dims))} voxels")
        mass = _deposit(field, None, origin, voxel, dims, dev)  # per unit volume: density
        if field.name in ("density", "masses"):
            values = mass if field.name == "density" else mass * np.float32(voxel**3)
        else:
            weighted = _deposit(field, field.masses * field.particle_values(), origin, voxel, dims, dev)
            with np.errstate(invalid="ignore", divide="ignore"):
                values = np.where(mass > 0, weighted / mass, 0.0)
    else:
        raise InvalidParameterError(f"unknown resampling method '{method}' (use exact or point)")
    return resampled_grid(values, origin, voxel, field, method)


#: Bytes per particle of a resampling: grid coordinates (12), support (4), weight (4), Morton order (8).
PARTICLE_BYTES = 28


def deposit_bytes(field, n: int, device: str, bounds=None) -> int:
    """Bytes an exact resampling of the SPH ``field`` to ``n`` voxels along the longest side of ``bounds``
    (default the field's) allocates: the voxel pyramid :func:`_deposit` builds (its conserving margins
    included), one copy per :func:`fieldscope.device.scatter_copies`, the grid cut out of it (4 a voxel),
    and the particles' deposit inputs (:data:`PARTICLE_BYTES`)."""
    _, voxel, dims = grid_geometry(np.asarray(field.bounds if bounds is None else bounds), n)
    levels = pyramid.levels_for(float(field.support.max(initial=0.0)) / voxel, COARSE)
    floats = int(pyramid.starts(pyramid.dims(dims, levels, pyramid.margins(levels, conserving=True)))[-1])
    voxels = int(np.prod(dims))
    return 4 * floats * devices.scatter_copies(device) + 4 * voxels + PARTICLE_BYTES * len(field.positions)


def check_spread(field, n: int, what: str = "particles") -> None:
    """Refuse to resample particles (or cells) of which a few lie far outside the rest (:data:`MAX_SPREAD`),
    naming them and the voxels a grid over all of them would need to resolve the rest with ``n``."""
    full = field.bounds[1] - field.bounds[0]
    core_lo, core_hi = field.view_bounds()
    core = core_hi - core_lo
    spread = float(full.max() / max(core.max(), 1e-300))
    if not spread > MAX_SPREAD:
        return
    centre, reach = 0.5 * (core_lo + core_hi), 0.5 * MAX_SPREAD * core.max()
    far = int(np.count_nonzero(np.any(np.abs(field.positions - centre) > reach, axis=1)))
    raise InvalidParameterError(
        f"{far} of {len(field.positions)} {what} lie far outside the rest: the bounds span {full.max():.3g} "
        f"but 98 % of the {what} lie within {core.max():.3g}, so a grid resolving them with {n} voxels "
        f"would take {n * spread:.3g} voxels along its longest side; remove or cut away the outliers"
    )


def resampled_grid(values: np.ndarray, origin, voxel: float, field, method: str):
    """The :class:`~fieldscope.fields.grid.GridField` holding ``field`` resampled by ``method``."""
    from ..fields.grid import GridField

    return GridField(
        values.astype(np.float32, copy=False),
        spacing=(voxel,) * 3,
        origin=origin,
        name=field.name,
        units=field.units,
        length_units=field.length_units,
        source=field.source,
        meta={"resampled": method, "from": field.kind},
    )


def _deposit(field, weights, origin, voxel, dims, dev) -> np.ndarray:
    """Voxel masses (or weights) per unit volume, a float32 array of ``dims`` ([x, y, z])."""
    w = field.masses if weights is None else np.asarray(weights, dtype=np.float64)
    # Particles in space-filling-curve order: neighbours in a thread's run touch the same grid rows.
    order = field.spatial_order()
    support = field.support[order] / voxel
    levels = pyramid.levels_for(float(support.max(initial=0.0)), COARSE)
    margin = pyramid.margins(levels, conserving=True)
    level_dims = pyramid.dims(dims, levels, margin)
    start = pyramid.starts(level_dims)
    g = VoxelData()
    g.x = wp.array(((field.positions[order] - origin) / voxel).astype(np.float32), dtype=wp.vec3, device=dev)
    g.h = wp.array(support.astype(np.float32), dtype=wp.float32, device=dev)
    g.m = wp.array((w[order] / voxel**3).astype(np.float32), dtype=wp.float32, device=dev)
    g.kernel = wp.array(kernel_table(field.kernel), dtype=wp.float32, device=dev)
    g.volume = wp.array(volume_table(field.kernel), dtype=wp.float32, device=dev)
    g.level_start = wp.array(start[:-1].astype(np.int32), dtype=wp.int32, device=dev)
    g.level_dims = wp.array(np.array(level_dims, dtype=np.int32), dtype=wp.vec3i, device=dev)
    g.level_margin = wp.array(np.array(margin, dtype=np.int32), dtype=wp.int32, device=dev)
    g.levels = levels
    out = devices.scatter(deposit_kernel(), len(w), [g], int(start[-1]), dev)
    pyramid.refine(out, level_dims, dev, margin)
    nx, ny, nz = level_dims[0]
    # The lattice is x-fastest ([z, y, x] in memory); grids are indexed [x, y, z].
    finest = out.numpy()[: nx * ny * nz].reshape(nz, ny, nx)
    m = margin[0]
    lo, hi = origin, origin + voxel * np.asarray(dims)
    holds_all = np.all(field.bounds[0] >= lo - 1e-9 * voxel) and np.all(field.bounds[1] <= hi + 1e-9 * voxel)
    if holds_all:
        # Every support is inside the grid, so the margin holds only what the coarse levels' splines reach
        # past the edge: the edge cells take it back and the grid keeps the total to rounding.
        for axis, n in zip((2, 1, 0), dims, strict=True):
            view = np.moveaxis(finest, axis, 0)
            view[m] += view[:m].sum(axis=0)
            view[m + n - 1] += view[m + n :].sum(axis=0)
    grid = finest[m : m + dims[2], m : m + dims[1], m : m + dims[0]].transpose(2, 1, 0)
    if holds_all and weights is None:
        _check_mass(grid, float(w.sum()), voxel)
    return grid


def _check_mass(density: np.ndarray, mass: float, voxel: float) -> None:
    """Refuse a grid that holds every support yet lost mass: voxel densities m / voxel³ beyond float32's
    range (the image would be blank, or wrong, with exit 0)."""
    kept = float(density.sum(dtype=np.float64)) * voxel**3
    if mass > 0 and not abs(kept - mass) <= 1e-3 * mass:
        raise InvalidParameterError(
            f"resampling keeps {kept:.4g} of the particles' mass {mass:.4g}: densities near {mass / voxel**3:.3g} "
            "per voxel volume are beyond single precision (rescale the units)"
        )

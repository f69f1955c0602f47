"""Exact, pixel-averaged SPH projections (column density and mass-weighted attributes), orthographic.

A particle of mass m and support H at image-plane position c adds m σF(b/H)/H² to the column density at
distance b from c (F the kernel's line integral, :func:`fieldscope.sph.kernels.line_integral`). Sampling that
at pixel centres is wrong for particles near or below the pixel size (yt#4993, py-sphviewer#16): here
each pixel receives the particle's **average over the pixel**, by s × s sub-pixel midpoint quadrature
with s = ⌈8 Δ / H⌉ (≤ 16; sub-samples never farther apart than H / 8, so the average is within ~0.5 %),
and each particle's pixel masses are normalised to sum to m, so mass in view is conserved to rounding.
Particles under Δ/16 put their mass in the pixel holding their centre.

Two passes, both deterministic (no atomics): per particle, the normaliser of its footprint; per pixel,
a gather over the particles listed for its 8 × 8-pixel screen tile (those whose projected support
reaches the tile, in particle order: tiled splatting as in rasterisers).
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import warp as wp

from ...device import KERNEL_OPTIONS, kernel_factory

MAX_SUB = 16


@wp.struct
class ProjectionData:
    """Projected particles (image-plane coordinates u, v in field units) and their screen-tile lists."""

    c: wp.array(dtype=wp.vec3)  # (u, v, 0)
    h: wp.array(dtype=wp.float32)  # support radius H
    m: wp.array(dtype=wp.float32)  # mass (or mass × attribute)
    norm: wp.array(dtype=wp.float32)  # Σ over the footprint of the pixel fractions (pass 1)
    table: wp.array(dtype=wp.float32)  # σF(b), b = i / (n − 1)
    tile_particles: wp.array(dtype=wp.int32)
    tile_start: wp.array(dtype=wp.int32)
    tiles_x: int
    tile: int  # tile edge in pixels
    u0: float  # image left edge
    v1: float  # image top edge
    pixel: float  # pixel size (square pixels)
    width: int
    height: int


@wp.func
def column(p: ProjectionData, b: float) -> float:
    """σF(b) for b in units of H (0 beyond the support)."""
    n = p.table.shape[0]
    x = wp.min(b, 1.0) * float(n - 1)
    i = wp.min(int(x), n - 2)
    return wp.lerp(p.table[i], p.table[i + 1], x - float(i))


@wp.func
def subsamples(p: ProjectionData, h: float) -> int:
    return wp.clamp(int(wp.ceil(8.0 * p.pixel / h)), 1, MAX_SUB)


@wp.func
def pixel_fraction(p: ProjectionData, j: int, px: int, py: int) -> float:
    """The fraction of particle j's projected mass in pixel (px, py): mean of σF/H² over s × s points × area."""
    h = p.h[j]
    cj = p.c[j]
    s = subsamples(p, h)
    step = p.pixel / float(s)
    u_first = p.u0 + float(px) * p.pixel + 0.5 * step
    v_first = p.v1 - float(py) * p.pixel - 0.5 * step
    acc = float(0.0)
    for a in range(s):
        for bb in range(s):
            du = u_first + float(bb) * step - cj[0]
            dv = v_first - float(a) * step - cj[1]
            acc = acc + column(p, wp.sqrt(du * du + dv * dv) / h)
    return acc * step * step / (h * h)


@wp.func
def is_tiny(p: ProjectionData, h: float) -> bool:
    return h * float(MAX_SUB) < p.pixel


@kernel_factory(variants=lambda: [()])
def normaliser_kernel() -> wp.Kernel:
    """Kernel ``(offset, proj)``: norm[j] = Σ over particle j's footprint of its pixel fractions."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def normalise(offset: int, p: ProjectionData):
        j = wp.tid() + offset
        h = p.h[j]
        total = float(1.0)  # large particles: the Riemann sum of a unit integral is 1
        if not is_tiny(p, h) and h < 8.0 * p.pixel:
            cj = p.c[j]
            x0 = int(wp.floor((cj[0] - h - p.u0) / p.pixel))
            x1 = int(wp.floor((cj[0] + h - p.u0) / p.pixel))
            y0 = int(wp.floor((p.v1 - cj[1] - h) / p.pixel))
            y1 = int(wp.floor((p.v1 - cj[1] + h) / p.pixel))
            total = float(0.0)
            for py in range(y0, y1 + 1):
                for px in range(x0, x1 + 1):
                    total = total + pixel_fraction(p, j, px, py)
        p.norm[j] = total

    return normalise


@kernel_factory(variants=lambda: [()])
def projection_kernel() -> wp.Kernel:
    """Kernel ``(offset, proj, out)``: out[pixel] += Σ_j m_j × fraction_j(pixel) / norm_j / pixel area."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def project(offset: int, p: ProjectionData, out: wp.array(dtype=wp.float32)):
        pid = wp.tid() + offset
        px = pid % p.width
        py = pid // p.width
        centre = wp.vec3(p.u0 + (float(px) + 0.5) * p.pixel, p.v1 - (float(py) + 0.5) * p.pixel, 0.0)
        acc = float(0.0)
        tile = (py // p.tile) * p.tiles_x + px // p.tile
        for e in range(p.tile_start[tile], p.tile_start[tile + 1]):
            j = p.tile_particles[e]
            h = p.h[j]
            cj = p.c[j]
            du = wp.abs(cj[0] - centre[0])
            dv = wp.abs(cj[1] - centre[1])
            if du < h + 0.5 * p.pixel and dv < h + 0.5 * p.pixel:
                if is_tiny(p, h):
                    # The whole mass to the pixel that holds the centre (half-open pixel bounds).
                    qx = int(wp.floor((cj[0] - p.u0) / p.pixel))
                    qy = int(wp.floor((p.v1 - cj[1]) / p.pixel))
                    if qx == px and qy == py:
                        acc = acc + p.m[j]
                elif h >= 8.0 * p.pixel:
                    # One sample resolves the pixel (norm is 1 for these): the centre value × pixel area.
                    q = wp.sqrt(du * du + dv * dv) / h
                    if q < 1.0:
                        acc = acc + p.m[j] * column(p, q) * p.pixel * p.pixel / (h * h)
                elif p.norm[j] > 0.0:
                    acc = acc + p.m[j] * pixel_fraction(p, j, px, py) / p.norm[j]
        out[pid] = out[pid] + acc / (p.pixel * p.pixel)

    return project

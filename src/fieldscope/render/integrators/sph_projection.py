"""Pixel-averaged SPH projections (column density and mass-weighted attributes), orthographic.

A particle of mass m and support H at image-plane position c adds m σF(b/H)/H² to the column density at
distance b from c (F the kernel's line integral, :func:`fieldscope.sph.kernels.line_integral`). Sampling that
at pixel centres is wrong for particles near or below the pixel size (yt#4993, py-sphviewer#16); what each
pixel should hold is the particle's **average over the pixel**. With ``c`` the preset's threshold
(:data:`THRESHOLDS`: 4 for ``quality``, 3 for ``fast``) and L the pyramid's (below), particles are
scattered by size:

* H < c pixels: the exact pixel integral, the four-corner difference of the projected kernel's cumulative area
  table (:func:`~fieldscope.sph.kernels.area_table`). The fractions telescope, so the particle's mass in view
  is conserved to float rounding, down to particles far below a pixel.
* c ≤ H < 2L pixels: the value at the pixel centre plus (Δ²/24)∇²F, the pixel average to O((Δ/H)⁴).
* H ≥ 2L pixels: quadratic B-spline coefficients max(σF − (Δ_k²/8)∇²σF, 0) on the coarser lattice of a
  pyramid where the particle spans L to 2L spacings Δ_k; the lattices are added finest-ward by B-spline
  subdivision and averaged over the pixels (:mod:`fieldscope.sph.pyramid`). A particle then costs ~π(1.5 L)²
  deposits however large it is: what makes a 1e6-particle projection with supports spanning decades cheap.
  The error is that of the spline at L to 2L coefficients per H, ~3 r⁻³ (L1) for a lone particle at r
  spacings; where many particles overlap it averages out. L is chosen per view between the preset's
  bounds (4–8 for ``quality``, 3–6 for ``fast``): the finest that :data:`.sph_projection_inputs.DEPOSIT_BUDGET`
  deposits afford (:func:`~.sph_projection_inputs.lift_for`), so a sparse view's lone particles are
  sampled finely and a dense view stays as fast as at the lower bound.

Deposits are divided by their lattice sums (:func:`~fieldscope.sph.kernels.lattice_sum_table`,
:func:`~fieldscope.sph.kernels.spline_sum_table`), and subdivision and pixel averaging preserve lattice
sums, so every path conserves each particle's mass. Every deposit and every refinement weight is
non-negative, so no pixel of a positive field goes below zero. The ``exact`` preset puts every particle on
the image lattice with exact pixel integrals: slow, the reference the benchmark measures errors against.

Every lattice carries a margin of :data:`~fieldscope.sph.pyramid.MARGIN` points beyond the image, so
interpolation at the image edge sees the particles just outside it. Periodic boxes: particles whose support a
box face cuts are replaced by their periodic images, each integrated only along the part of every ray inside
the box (the partial line integral table :func:`~fieldscope.sph.kernels.depth_table`), so a particle
straddling a face contributes its mass once, for any view direction.

**Clip range** (:mod:`fieldscope.render.clip`): only the part of each ray inside an axis-aligned box counts.
Particles inside the box scatter as above and those outside drop out; a particle the box's faces cut
scatters the same deposits, each scaled by the fraction of its line integral that the deposit's ray (pixel
or lattice-point centre) collects inside the box, [G(b, ζ₁) − G(b, ζ₀)] / G(b, 1) from the depth table.
Boxes that tile the data give fractions summing to one along every ray, so their images add up to the
whole's to float rounding; within one box a cut pixel's value is its centre ray's share of the pixel average.

Scattering adds into the lattices with atomics on CUDA and into one private copy per thread on the CPU
(:func:`fieldscope.device.scatter`).
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import numpy as np
import warp as wp

from ... import device as devices
from ...device import KERNEL_OPTIONS, kernel_factory
from ...sph import pyramid
from ...sph.pyramid import MARGIN
from .common import ceil_int, floor_int, ray_box
from .sph_projection_inputs import projection_inputs, silhouette_cover

#: Where a rim pixel's ray is pulled in to (fraction of the support radius) to find the box it goes to.
RIM = 0.999

#: Corner values of one row of an exactly integrated particle, kept in registers (footprints ≤ 11 pixels).
CORNERS = 12
Corners = wp.types.vector(length=CORNERS, dtype=wp.float32)


@wp.struct
class ProjectionData:
    """Projected particles (image-plane u right, v up from the image's top-left corner; field units) and
    the pyramid of lattices they scatter into."""

    c: wp.array(dtype=wp.vec3)  # (u, v, depth along the view direction)
    h: wp.array(dtype=wp.float32)  # support radius H
    m: wp.array(dtype=wp.float32)  # mass (or mass × attribute)
    column: wp.array(dtype=wp.vec2)  # (σF(√t), its Laplacian), t = b² = i / (n − 1)
    area: wp.array2d(dtype=wp.float32)  # cumulative area table A[y, x] over [-1, 1]²
    depth: wp.array2d(dtype=wp.float32)  # partial line integrals G[b, ζ]
    sums: wp.array4d(dtype=wp.float32)  # lattice sums of σF and ∇²σF over r ∈ [coarse, 2 lift]
    spline_sums: wp.array4d(dtype=wp.float32)  # sums of the B-spline coefficients over r ∈ [lift, 2 lift]
    level_start: wp.array(dtype=wp.int32)  # flat offset of each lattice
    level_nx: wp.array(dtype=wp.int32)
    level_ny: wp.array(dtype=wp.int32)
    levels: int
    pixel: float  # pixel size (square pixels)
    coarse: float  # H / pixel below which a pixel integral is exact
    lift: float  # H / spacing from which a particle moves up the pyramid
    # Partial line integrals: the image plane's top-left corner in the world, its axes, and the box each
    # ray is integrated inside (periodic images: the periodic box; a clip range: the clip box).
    corner: wp.vec3
    right: wp.vec3
    up: wp.vec3
    forward: wp.vec3
    box_lo: wp.vec3
    box_hi: wp.vec3
    # A clipped projection's classes (clip_class_kernel): with want ≠ 0 only the particles of that class
    # scatter, so the clip's parts share the particle arrays instead of copying their subsets.
    kind: wp.array(dtype=wp.int8)
    want: int


@wp.func
def table2(t: wp.array2d(dtype=wp.float32), x: float, y: float) -> float:
    """Bilinear lookup of ``t[y, x]`` at x, y ∈ [0, 1] (clamped) in units of the table's extent."""
    n = t.shape[0]
    fx = wp.clamp(x, 0.0, 1.0) * float(n - 1)
    fy = wp.clamp(y, 0.0, 1.0) * float(n - 1)
    i = wp.min(int(fx), n - 2)
    j = wp.min(int(fy), n - 2)
    ax = fx - float(i)
    ay = fy - float(j)
    lo = wp.lerp(t[j, i], t[j, i + 1], ax)
    hi = wp.lerp(t[j + 1, i], t[j + 1, i + 1], ax)
    return wp.lerp(lo, hi, ay)


@wp.func
def lattice_sum(
    sums: wp.array4d(dtype=wp.float32), lo: float, hi: float, k: int, r: float, dx: float, dy: float
) -> float:
    """Trilinear lookup of lattice sum ``k`` at support ``r`` (lattice spacings; the table spans ``lo`` to
    ``hi``) and offsets dx, dy ∈ [0, 1).

    The device functions a particle calls take the arrays they read, not the ``ProjectionData``: a struct
    argument is copied at every call on the CPU."""
    nr = sums.shape[1]
    nd = sums.shape[2]
    fr = wp.clamp((r - lo) / (hi - lo), 0.0, 1.0) * float(nr - 1)
    fx = wp.min(dx, 1.0 - dx) * 2.0 * float(nd - 1)
    fy = wp.min(dy, 1.0 - dy) * 2.0 * float(nd - 1)
    i = wp.min(int(fr), nr - 2)
    a = wp.min(int(fx), nd - 2)
    b = wp.min(int(fy), nd - 2)
    tr = fr - float(i)
    tx = fx - float(a)
    ty = fy - float(b)
    lo = wp.lerp(
        wp.lerp(sums[k, i, a, b], sums[k, i, a + 1, b], tx),
        wp.lerp(sums[k, i, a, b + 1], sums[k, i, a + 1, b + 1], tx),
        ty,
    )
    hi = wp.lerp(
        wp.lerp(sums[k, i + 1, a, b], sums[k, i + 1, a + 1, b], tx),
        wp.lerp(sums[k, i + 1, a, b + 1], sums[k, i + 1, a + 1, b + 1], tx),
        ty,
    )
    return wp.lerp(lo, hi, tr)


@wp.func
def level_of(levels: int, pixel: float, lift: float, h: float) -> int:
    """The pyramid level a particle of support ``h`` scatters into: where it spans ``lift`` to 2 ``lift``
    spacings (level 0 for anything smaller)."""
    k = int(0)
    spacing = pixel
    while k + 1 < levels and h >= lift * 2.0 * spacing:
        k += 1
        spacing = spacing * 2.0
    return k


@wp.func
def area_strip(p: ProjectionData, x: float, y_lo: float, y_hi: float) -> float:
    """A(x, y_hi) − A(x, y_lo): the fraction left of x between y_lo and y_hi (units of H, centred)."""
    return table2(p.area, 0.5 * x + 0.5, 0.5 * y_hi + 0.5) - table2(p.area, 0.5 * x + 0.5, 0.5 * y_lo + 0.5)


@wp.func
def depth_span(o: wp.vec3, forward: wp.vec3, lo: wp.vec3, hi: wp.vec3, depth: float, h: float) -> wp.vec2:
    """(ζ₀, ζ₁): where the ray from ``o`` on the image plane along ``forward`` enters and leaves the box
    [lo, hi], in units of H from the depth of a particle at ``depth`` (ζ₁ ≤ ζ₀: the ray misses the box)."""
    t0, t1 = ray_box(o, forward, lo, hi)
    return wp.vec2((t0 - depth) / h, (t1 - depth) / h)


@wp.struct
class LatticeRays:
    """The rays through one lattice's points and the box they are integrated inside: lattice point
    (fu, fv)'s ray starts at ``origin + fu step_u + fv step_v`` and runs along ``forward``. Small, so a
    function taking it copies a few vectors, not the ``ProjectionData`` struct (11× a deposit's cost)."""

    origin: wp.vec3
    step_u: wp.vec3
    step_v: wp.vec3
    forward: wp.vec3
    lo: wp.vec3
    hi: wp.vec3


@wp.func
def lattice_rays(p: ProjectionData, spacing: float) -> LatticeRays:
    """The :class:`LatticeRays` of ``p``'s lattice of spacing ``spacing`` (its v index runs down)."""
    rays = LatticeRays()
    rays.origin = p.corner + (float(MARGIN) * spacing) * (p.up - p.right)
    rays.step_u = spacing * p.right
    rays.step_v = -spacing * p.up
    rays.forward = p.forward
    rays.lo = p.box_lo
    rays.hi = p.box_hi
    return rays


@wp.func
def inside_fraction(
    depth: wp.array2d(dtype=wp.float32),
    rays: LatticeRays,
    fu: float,
    fv: float,
    gu: float,
    gv: float,
    r: float,
    z: float,
    h: float,
) -> float:
    """The fraction of a particle's line integral that the ray through lattice point (fu, fv) (lattice units,
    ``rays``; the particle at (gu, gv) and depth ``z``, support r lattice spacings or ``h`` in the field's
    units) collects inside the rays' box: [G(b, ζ₁) − G(b, ζ₀)] / G(b, 1)
    (:func:`fieldscope.sph.kernels.depth_table`).

    The fractions of boxes that tile the support sum to 1 along every ray (G telescopes), so the images
    of adjacent clip boxes add up to the image of the whole. Where the ray misses the support (G(b, 1) = 0:
    pixels at its rim, whose area meets it), one box takes all: the one holding the closest approach of the
    ray pulled in to just inside the support, so it is always a box the support reaches (one that holds the
    particle, or its ghost).
    """
    du = (fu - gu) / r
    dv = (fv - gv) / r
    q = wp.sqrt(du * du + dv * dv)
    au = fu
    av = fv
    if q >= 1.0:
        pull = RIM / q
        au = gu + (fu - gu) * pull
        av = gv + (fv - gv) * pull
    zs = depth_span(rays.origin + au * rays.step_u + av * rays.step_v, rays.forward, rays.lo, rays.hi, z, h)
    return span_fraction(depth, zs, fu, fv, gu, gv, r)


@wp.func
def span_fraction(
    depth: wp.array2d(dtype=wp.float32), zs: wp.vec2, fu: float, fv: float, gu: float, gv: float, r: float
) -> float:
    """:func:`inside_fraction` for a ray whose depth span (ζ₀, ζ₁) is known."""
    du = (fu - gu) / r
    dv = (fv - gv) / r
    q = wp.sqrt(du * du + dv * dv)
    f = float(0.0)
    if zs[1] > zs[0]:
        whole = table2(depth, 1.0, q)
        if whole > 0.0:
            # A span reaching past the support's far (near) side collects G(b, 1) (G(b, −1) = 0): one lookup
            # fewer, the same floats (the table is clamped there).
            hi = whole
            if zs[1] < 1.0:
                hi = table2(depth, 0.5 * zs[1] + 0.5, q)
            lo = float(0.0)
            if zs[0] > -1.0:
                lo = table2(depth, 0.5 * zs[0] + 0.5, q)
            f = (hi - lo) / whole
        elif zs[0] <= 0.0 and 0.0 < zs[1]:
            f = 1.0
    return f


@kernel_factory(variants=lambda: [(False,), (True,)])
def scatter_kernel(clip: bool) -> wp.Kernel:
    """Kernel ``(offset, proj, out)``: add every particle's column density into its pyramid lattice.

    Level 0 holds pixel averages, coarser levels point values at their lattice points. With ``clip`` (the
    particles a clip box's faces cut) each deposit is scaled by the fraction of its ray's line integral
    inside the box (:func:`inside_fraction`); without, the code is today's, unchanged (a static branch).
    """

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def scatter(offset: int, p: ProjectionData, out: wp.array(dtype=wp.float32)):
        j = wp.tid() + offset
        if p.want != 0:
            if int(p.kind[j]) != p.want:
                return
        h = p.h[j]
        cj = p.c[j]
        k = level_of(p.levels, p.pixel, p.lift, h)
        spacing = p.pixel * float(1 << k)
        nx = p.level_nx[k]
        ny = p.level_ny[k]
        base = p.level_start[k]
        # Lattice index a has its cell on [(a − MARGIN) s, (a − MARGIN + 1) s] in u (and −v downwards).
        gu = cj[0] / spacing + float(MARGIN)
        gv = -cj[1] / spacing + float(MARGIN)
        r = h / spacing
        # Clamped as floats: a particle far off the lattice must not convert an out-of-range float to int.
        a0 = floor_int(gu - r, 0, nx)
        a1 = floor_int(gu + r, -1, nx - 1)
        b0 = floor_int(gv - r, 0, ny)
        b1 = floor_int(gv + r, -1, ny - 1)
        mj = p.m[j]
        if wp.static(clip):
            # The box and the rays through this lattice's points, read out of the struct once.
            depth = p.depth
            rays = lattice_rays(p, spacing)
        if k == 0 and r < p.coarse and a1 - a0 < CORNERS - 1:
            # Exact pixel integrals from the corner values of A, each looked up once: the previous row of
            # corners stays in registers. u, v in units of H from the particle, y pointing up.
            scale = mj / (p.pixel * p.pixel)
            inv = 1.0 / r
            upper = Corners()
            y = (gv - float(b0)) * inv
            for a in range(a0, a1 + 2):
                upper[a - a0] = table2(p.area, 0.5 * (float(a) - gu) * inv + 0.5, 0.5 * y + 0.5)
            for b in range(b0, b1 + 1):
                y = y - inv
                below_left = table2(p.area, 0.5 * (float(a0) - gu) * inv + 0.5, 0.5 * y + 0.5)
                for a in range(a0, a1 + 1):
                    i = a - a0
                    below = table2(p.area, 0.5 * (float(a + 1) - gu) * inv + 0.5, 0.5 * y + 0.5)
                    frac = (upper[i + 1] - upper[i]) - (below - below_left)
                    # Rounding can leave a pixel the support only grazes a fraction just below zero.
                    if frac > 0.0:
                        amount = scale * frac
                        if wp.static(clip):
                            amount = amount * inside_fraction(
                                depth, rays, float(a) + 0.5, float(b) + 0.5, gu, gv, r, cj[2], h
                            )
                        wp.atomic_add(out, base + b * nx + a, amount)
                    upper[i] = below_left
                    below_left = below
                upper[a1 - a0 + 1] = below_left
        elif k == 0 and r < p.coarse:
            # The same integrals for particles too wide for the register row (the exact reference only).
            scale = mj / (p.pixel * p.pixel)
            inv = 1.0 / r
            for b in range(b0, b1 + 1):
                y_hi = (gv - float(b)) * inv
                y_lo = y_hi - inv
                left = area_strip(p, (float(a0) - gu) * inv, y_lo, y_hi)
                for a in range(a0, a1 + 1):
                    right = area_strip(p, (float(a + 1) - gu) * inv, y_lo, y_hi)
                    if right > left:
                        amount = scale * (right - left)
                        if wp.static(clip):
                            amount = amount * inside_fraction(
                                depth, rays, float(a) + 0.5, float(b) + 0.5, gu, gv, r, cj[2], h
                            )
                        wp.atomic_add(out, base + b * nx + a, amount)
                    left = right
        else:
            # Deposits at cell centres, row by row over the cells inside the support only: on level 0 the
            # pixel averages σF + (Δ²/24)∇²σF (the midpoint rule with its Laplacian term, to O((Δ/H)⁴)),
            # on coarser levels the B-spline coefficients max(σF − (Δ²/8)∇²σF, 0) (:mod:`~fieldscope.sph.pyramid`).
            inv = 1.0 / r
            table = p.column
            last = float(table.shape[0] - 1)
            top = table.shape[0] - 2
            # Dividing by the deposits' lattice sum makes them hold exactly the particle's mass.
            dx = gu - 0.5 - wp.floor(gu - 0.5)
            dy = gv - 0.5 - wp.floor(gv - 0.5)
            hi = 2.0 * p.lift
            if k == 0:
                blur = p.pixel * p.pixel / (24.0 * h * h)
                total = lattice_sum(p.sums, p.coarse, hi, 0, r, dx, dy)
                total += blur * lattice_sum(p.sums, p.coarse, hi, 1, r, dx, dy)
            else:
                blur = -inv * inv / 8.0
                total = lattice_sum(p.spline_sums, p.lift, hi, 0, r, dx, dy)
            scale = mj / (h * h * total)
            weights = wp.vec2(scale, scale * blur)  # a deposit: (σF, ∇²σF) · weights, never below zero
            step = wp.sqrt(last) * inv  # table rows per lattice spacing, in √(q²)
            deposited = float(0.0)
            for b in range(b0, b1 + 1):
                dv = (float(b) + 0.5 - gv) * inv
                half = 1.0 - dv * dv
                if half > 0.0:
                    reach = wp.sqrt(half) * r
                    row = base + b * nx
                    # The hot loop, inline; a while loop compiles tighter than range() on the CPU.
                    a = ceil_int(gu - reach - 0.5, a0, a1 + 1)
                    a_end = floor_int(gu + reach - 0.5, a0 - 1, a1)
                    rows_v = dv * dv * last
                    while a <= a_end:
                        du = (float(a) + 0.5 - gu) * step
                        # σF and its Laplacian by linear interpolation in q² (no square root), one row pair.
                        x = wp.min(du * du + rows_v, last)
                        i = wp.min(int(x), top)
                        amount = wp.max(wp.dot(wp.lerp(table[i], table[i + 1], x - float(i)), weights), 0.0)
                        deposited += amount
                        if wp.static(clip):
                            amount = amount * inside_fraction(
                                depth, rays, float(a) + 0.5, float(b) + 0.5, gu, gv, r, cj[2], h
                            )
                        wp.atomic_add(out, row + a, amount)
                        a += 1
            # The lattice sum is tabulated to ~1e-5: a particle the lattice holds whole puts what its deposits
            # missed (or overshot) of its mass on its own cell, so it holds its mass to rounding (a clipped
            # one, the share of that its cell's ray has inside the box).
            if gu - r >= 0.0 and gu + r < float(nx) and gv - r >= 0.0 and gv + r < float(ny):
                a = floor_int(gu, 0, nx - 1)
                b = floor_int(gv, 0, ny - 1)
                rest = mj / (spacing * spacing) - deposited
                if wp.static(clip):
                    rest = rest * inside_fraction(depth, rays, float(a) + 0.5, float(b) + 0.5, gu, gv, r, cj[2], h)
                wp.atomic_add(out, base + b * nx + a, rest)

    return scatter


@kernel_factory(variants=lambda: [()])
def clipped_kernel() -> wp.Kernel:
    """Kernel ``(offset, proj, out)``: periodic images cut by the box, integrated inside the box only.

    Scattered into level 0 as pixel averages of s × s sub-pixel rays (s = ⌈4 Δ / H⌉ ≤ 8).
    """

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def clipped(offset: int, p: ProjectionData, out: wp.array(dtype=wp.float32)):
        j = wp.tid() + offset
        h = p.h[j]
        cj = p.c[j]
        nx = p.level_nx[0]
        ny = p.level_ny[0]
        gu = cj[0] / p.pixel + float(MARGIN)
        gv = -cj[1] / p.pixel + float(MARGIN)
        r = h / p.pixel
        a0 = floor_int(gu - r, 0, nx)
        a1 = floor_int(gu + r, -1, nx - 1)
        b0 = floor_int(gv - r, 0, ny)
        b1 = floor_int(gv + r, -1, ny - 1)
        s = wp.clamp(int(wp.ceil(4.0 / r)), 1, 8)
        scale = p.m[j] / (h * h * float(s * s))
        depth = p.depth
        rays = lattice_rays(p, p.pixel)
        for b in range(b0, b1 + 1):
            for a in range(a0, a1 + 1):
                acc = float(0.0)
                for sy in range(s):
                    for sx in range(s):
                        # Sub-pixel position in pixels from the lattice origin, then in field units.
                        fu = float(a) + (float(sx) + 0.5) / float(s)
                        fv = float(b) + (float(sy) + 0.5) / float(s)
                        du = (fu - gu) / r
                        dv = (fv - gv) / r
                        q = wp.sqrt(du * du + dv * dv)
                        if q < 1.0:
                            o = rays.origin + fu * rays.step_u + fv * rays.step_v
                            zs = depth_span(o, rays.forward, rays.lo, rays.hi, cj[2], h)
                            if zs[1] > zs[0]:
                                acc = acc + table2(depth, 0.5 * zs[1] + 0.5, q) - table2(depth, 0.5 * zs[0] + 0.5, q)
                if acc != 0.0:
                    wp.atomic_add(out, b * nx + a, scale * acc)

    return clipped


#: The clip classes of :func:`clip_class_kernel`.
CLIP_OUTSIDE = wp.constant(0)
CLIP_INSIDE = wp.constant(1)
CLIP_CUT = wp.constant(2)


@kernel_factory(variants=lambda: [()])
def clip_class_kernel() -> wp.Kernel:
    """Kernel ``(offset, p, corner, lo, hi, slack, out)``: each particle's support against the clip box ``lo``–``hi``
    (``corner``, the image plane's, and the box relative to the field's centre): 0 outside, 1 inside, 2 cut
    by its faces. Both tests are widened by ``slack`` (float32 rounding), so a particle near
    a face counts as cut: the cut path's fractions are then 0 or 1, right either way."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def clip_class(
        offset: int,
        p: ProjectionData,
        corner: wp.vec3,
        lo: wp.vec3,
        hi: wp.vec3,
        slack: float,
        out: wp.array(dtype=wp.int8),
    ):
        j = wp.tid() + offset
        c = p.c[j]
        x = corner + c[0] * p.right + c[1] * p.up + c[2] * p.forward
        reach = p.h[j] + slack
        gap = float(0.0)
        inside = int(1)
        for a in range(3):
            d = wp.max(wp.max(lo[a] - x[a], x[a] - hi[a]), 0.0)
            gap += d * d
            if x[a] - reach < lo[a] or x[a] + reach > hi[a]:
                inside = 0
        kind = CLIP_CUT
        if inside == 1:
            kind = CLIP_INSIDE
        elif gap >= reach * reach:
            kind = CLIP_OUTSIDE
        out[j] = wp.int8(kind)

    return clip_class


#: Per render preset, the support (pixels) below which a particle gets its exact pixel integral, and the
#: range of supports (lattice spacings) from which particles move up the pyramid
#: (:func:`~.sph_projection_inputs.lift_for` picks one per view); ``exact`` gives every particle the exact
#: pixel integral (slow: the reference the benchmark measures errors against).
THRESHOLDS = {"exact": None, "quality": (4.0, 4.0, 8.0), "fast": (3.0, 3.0, 6.0)}


def project(
    field,
    camera,
    width: int,
    height: int,
    device: str,
    attribute: str | None = None,
    preset: str = "quality",
    cancel=None,
    clip=None,
) -> np.ndarray:
    """The pixel-averaged projection of the masses (column density) or, given ``attribute`` (a field name),
    of m × that field, ``(height, width)``.

    ``cancel`` is asked between rounds of the scatters and refinements (see :func:`fieldscope.device.launch`).
    ``clip`` (:class:`~fieldscope.render.clip.Clip`) keeps only the part of each ray inside its box: the
    projections of boxes that tile the data add up to the whole's (a projection has no sample lattice, so
    the clip's lattice box plays no part). An attribute's mass-weighted mean is a ratio: a distributed
    composite adds each box's ``project(attribute=A)`` and ``project()`` and divides the sums.
    """
    inputs = projection_inputs(
        ProjectionData, field, camera, width, height, device, attribute, THRESHOLDS[preset], clip
    )
    regular, cut, size = inputs.regular, inputs.cut, inputs.size
    what = f"the projection's lattices for {width}x{height} pixels"
    if clip is not None:
        image = _clipped_projection(field, regular, cut, size, width, height, clip, device, cancel, what)
    else:
        out = devices.scatter(scatter_kernel(False), regular.h.shape[0], [regular], size, device, cancel, what)
        if cut is not None and cut.h.shape[0]:
            clipped = devices.scatter(clipped_kernel(), cut.h.shape[0], [cut], size, device, cancel, what)
            out = wp.array(out.numpy() + clipped.numpy(), dtype=wp.float32, device=device)
        image = _finest(out, regular.levels, width, height, device, cancel)
    if inputs.silhouette is not None:
        cover = silhouette_cover(inputs.silhouette, regular.pixel, width, height)
        if cover is not None:
            image *= cover.astype(np.float32)
    return image


def _finest(out: wp.array, levels: int, width: int, height: int, device: str, cancel) -> np.ndarray:
    """Refine the pyramid ``out`` down to its finest lattice and cut the image out of its margin."""
    level_dims = pyramid.dims((width, height), levels)
    pyramid.refine(out, level_dims, device, cancel=cancel)
    nx, ny, _ = level_dims[0]
    finest = out.numpy()[: nx * ny].reshape(ny, nx)
    return finest[MARGIN : MARGIN + height, MARGIN : MARGIN + width].copy()


def _clipped_projection(field, regular, cut, size, width, height, clip, device, cancel, what) -> np.ndarray:
    """:func:`project` inside a clip box: the particles inside it scatter as without a clip, those outside
    drop out, those its faces cut scatter with each deposit scaled by its ray's fraction inside the box
    (:func:`inside_fraction`); periodic images cut by the periodic box (oblique views) integrate inside both
    boxes. Along a box axis the periodic images are those of the whole (shifted across the view only): the
    clip boxes that tile the depth share each one's column, wherever its support reaches."""
    from ...sph.kernels import depth_table

    lo, hi = np.asarray(clip.lo, np.float64), np.asarray(clip.hi, np.float64)
    depth = wp.array(depth_table(field.kernel), dtype=wp.float32, device=device)
    total = np.zeros(size, np.float32)
    # In float32 relative to the field's centre (as the particles are kept), with a slack of 10⁻⁵ of the
    # data's extent: far beyond the rounding of a position, so no cut particle counts as inside or outside.
    origin = 0.5 * (field.bounds[0] + field.bounds[1])
    slack = 1e-5 * float(np.max(np.abs(field.bounds - origin)))
    corner = np.asarray(list(regular.corner), np.float64) - origin
    kind = devices.empty(regular.h.shape[0], wp.int8, device, "the particles' clip classes")
    box = [wp.vec3(*map(float, v)) for v in (corner, lo - origin, hi - origin)]
    devices.launch(clip_class_kernel(), regular.h.shape[0], [regular, *box, slack, kind], device)
    parts = [(scatter_kernel(False), _only(regular, kind, CLIP_INSIDE))]
    partial = _only(regular, kind, CLIP_CUT)
    partial.depth, partial.box_lo, partial.box_hi = depth, wp.vec3(*lo), wp.vec3(*hi)
    parts.append((scatter_kernel(True), partial))
    if cut is not None:
        cut.box_lo = wp.vec3(*np.maximum(lo, np.asarray(list(cut.box_lo))))
        cut.box_hi = wp.vec3(*np.minimum(hi, np.asarray(list(cut.box_hi))))
        parts.append((clipped_kernel(), cut))
    for kernel, p in parts:
        if p.h.shape[0]:
            total += devices.scatter(kernel, p.h.shape[0], [p], size, device, cancel, what).numpy()
    out = wp.array(total, dtype=wp.float32, device=device)
    return _finest(out, regular.levels, width, height, device, cancel)


def _only(p: ProjectionData, kind: wp.array, want: int) -> ProjectionData:
    """``p`` scattering only its particles of clip class ``want`` (the arrays are shared, not copied)."""
    q = ProjectionData()
    for name in ProjectionData.vars:
        setattr(q, name, getattr(p, name))
    q.kind, q.want = kind, want
    return q

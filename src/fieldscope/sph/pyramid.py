"""Lattice pyramids: coarse copies of an image or grid that large particles are deposited on, refined
finest-ward as quadratic B-splines.

A particle of support H costs ~(H/Δ)^d samples on a lattice of spacing Δ; deposited on the level where it
spans ``coarse`` to 2 × ``coarse`` spacings it costs a bounded number, however large it is. Level k has
spacing 2^k Δ and ``ceil(n / 2^k) + 2 MARGIN`` points per axis: the margin carries the particles just
outside the image or grid, so refinement near the edge sees them.

The finest level holds values (pixel or voxel averages); every coarser level holds the coefficients of a
tensor-product quadratic B-spline on its lattice. Quadratic B-splines on cell-centred lattices nest (a
coarse one is the sum of fine ones with weights ¼, ¾, ¾, ¼ along each axis: Chaikin's subdivision), so
refinement from level k + 1 to k maps coefficients to coefficients exactly, one axis at a time, each fine
point taking ¾ of its own coarse point and ¼ of the next. At level 0 the coefficients become pixel
averages of the spline: the average over a cell of a quadratic B-spline centred on a neighbouring cell is
the cubic B-spline at integers, weights 1/6, 4/6, 1/6 (de Boor, *A Practical Guide to Splines*, 1978).

Every weight is non-negative and each pass preserves the lattice's sum per unit length, so refinement
keeps positive deposits positive and conserves mass exactly (Catmull–Rom interpolation, used before,
rang below zero outside a lone large particle). A particle deposits the quasi-interpolant
max(f − (Δ²/8)∇²f, 0) of its profile f (the spline's second moment is Δ²/4 per axis, so the spline of
those coefficients reproduces f to O(Δ⁴) where f is smooth), divided by the coefficients' sum.

Lattices are stored flat, x fastest: index ((z ny) + y) nx + x, one level after another.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .. import device as devices
from ..device import KERNEL_OPTIONS, kernel_factory

#: Lattice points beyond the image or grid on every side: a fine point's refinement reads its coarse
#: neighbour, and the final filter one more, so the edge's values see the particles just past it.
MARGIN = 3


def levels_for(largest: float, coarse: float, limit: int = 12) -> int:
    """Number of levels so that a particle of ``largest`` support (level-0 spacings) spans < 2 coarse."""
    levels = 1
    while levels < limit and largest >= coarse * 2**levels:
        levels += 1
    return levels


def margins(levels: int, conserving: bool = False) -> list[int]:
    """Margin (in its own spacings) of each level.

    :data:`MARGIN` lets interpolation near the edge see particles just outside it. ``conserving`` widens
    the finer levels to hold everything the coarser ones put beyond the edge (a coarse particle's
    spline reaches 1.5 of its spacings past its deposits), so the finest lattice holds
    exactly the mass that was scattered.
    """
    if not conserving:
        return [MARGIN] * levels
    return [MARGIN + (2 ** (levels - k) if k < levels - 1 else 0) for k in range(levels)]


def dims(shape: tuple[int, ...], levels: int, margin: list[int] | None = None) -> list[tuple[int, int, int]]:
    """(nx, ny, nz) of each level's lattice for an image (w, h) or grid (nx, ny, nz), margins included."""
    margin = margins(levels) if margin is None else margin
    shape = tuple(shape) + (1,) * (3 - len(shape))
    flat = [s == 1 for s in shape]
    return [
        tuple(1 if f else -(-s // 2**k) + 2 * margin[k] for s, f in zip(shape, flat, strict=True))
        for k in range(levels)
    ]


def starts(level_dims: list[tuple[int, int, int]]) -> np.ndarray:
    """Flat offset of each level, and the total size last."""
    return np.concatenate([[0], np.cumsum([int(np.prod(d)) for d in level_dims])]).astype(np.int64)


@kernel_factory(variants=lambda: [()])
def refine_kernel() -> wp.Kernel:
    """Kernel ``(offset, src, src_start, src_dims, src_margin, dst, dst_start, dst_dims, dst_margin, axis,
    accumulate)``.

    Chaikin's subdivision along ``axis``: the quadratic B-spline coefficients ``src`` (coarse along ``axis``,
    equal to ``dst`` along the others) as coefficients on ``dst``'s finer points; adds into ``dst`` with
    ``accumulate``, else overwrites. Past the lattice the coefficients are zero.
    """

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def refine(
        offset: int,
        src: wp.array(dtype=wp.float32),
        src_start: int,
        src_dims: wp.vec3i,
        src_margin: int,
        dst: wp.array(dtype=wp.float32),
        dst_start: int,
        dst_dims: wp.vec3i,
        dst_margin: int,
        axis: int,
        accumulate: int,
    ):
        i = wp.tid() + offset
        at = wp.vec3i(i % dst_dims[0], (i // dst_dims[0]) % dst_dims[1], i // (dst_dims[0] * dst_dims[1]))
        # Fine point (f − M_f + ½) s in units of the coarse spacing 2s, from the first coarse point: it lies
        # a quarter of a coarse spacing from its own coarse point, and takes ¾ of it and ¼ of the next.
        g = 0.5 * (float(at[axis] - dst_margin) + 0.5) + float(src_margin) - 0.5
        first = int(wp.floor(g))
        t = g - float(first)
        stride = 1
        if axis >= 1:
            stride = src_dims[0]
        if axis == 2:
            stride = src_dims[0] * src_dims[1]
        base = src_start + (at[2] * src_dims[1] + at[1]) * src_dims[0] + at[0] - at[axis] * stride
        acc = float(0.0)
        if first >= 0 and first < src_dims[axis]:
            acc += (1.0 - t) * src[base + first * stride]
        if first + 1 >= 0 and first + 1 < src_dims[axis]:
            acc += t * src[base + (first + 1) * stride]
        if accumulate == 1:
            acc = acc + dst[dst_start + i]
        dst[dst_start + i] = acc

    return refine


@kernel_factory(variants=lambda: [()])
def average_kernel() -> wp.Kernel:
    """Kernel ``(offset, src, dst, dims, axis, accumulate)``: along ``axis``, each cell's average of the
    quadratic B-spline whose coefficients are ``src`` (1/6, 4/6, 1/6 of the cell and its two neighbours;
    zero past the lattice), added into ``dst`` with ``accumulate``, else written."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def average(
        offset: int,
        src: wp.array(dtype=wp.float32),
        dst: wp.array(dtype=wp.float32),
        dims: wp.vec3i,
        axis: int,
        accumulate: int,
    ):
        i = wp.tid() + offset
        at = wp.vec3i(i % dims[0], (i // dims[0]) % dims[1], i // (dims[0] * dims[1]))
        stride = 1
        if axis >= 1:
            stride = dims[0]
        if axis == 2:
            stride = dims[0] * dims[1]
        acc = (4.0 / 6.0) * src[i]
        if at[axis] > 0:
            acc += (1.0 / 6.0) * src[i - stride]
        if at[axis] + 1 < dims[axis]:
            acc += (1.0 / 6.0) * src[i + stride]
        if accumulate == 1:
            acc = acc + dst[i]
        dst[i] = acc

    return average


def refine(lattices: wp.array, level_dims: list[tuple[int, int, int]], device: str, margin=None, cancel=None) -> None:
    """Add every level into the next finer one, coarsest first, so level 0 ends up holding the sum: the
    coarse levels' B-splines refined to level 0's lattice and averaged over its cells.

    ``cancel`` is asked between rounds of each pass (see :func:`fieldscope.device.launch`).
    """
    if len(level_dims) < 2:
        return
    margin = margins(len(level_dims)) if margin is None else margin
    offsets = starts(level_dims)
    devices.check_elements(int(offsets[-1]), f"a lattice pyramid of {level_dims[0]} points")
    axes = [a for a in range(3) if level_dims[0][a] > 1]
    finest = int(np.prod(level_dims[0]))
    scratch = [devices.empty(finest, wp.float32, device, "a lattice pyramid's scratch level") for _ in range(2)]

    def spare(src):
        """The scratch lattice a pass reading ``src`` writes (a pass never reads what it writes)."""
        return scratch[1] if src is scratch[0] else scratch[0]

    for level in range(len(level_dims) - 2, -1, -1):
        src, src_start, src_shape = lattices, int(offsets[level + 1]), tuple(level_dims[level + 1])
        src_margin = [margin[level + 1]] * 3
        for n, axis in enumerate(axes):
            shape = list(src_shape)
            shape[axis] = level_dims[level][axis]
            # Coarse levels take their finer neighbour's coefficients; level 0, which holds cell averages,
            # takes the refined spline's averages over its cells (:func:`average_kernel`) instead.
            final = level > 0 and n == len(axes) - 1
            dst, dst_start = (lattices, int(offsets[level])) if final else (spare(src), 0)
            inputs = [src, src_start, wp.vec3i(*src_shape), src_margin[axis], dst, dst_start, wp.vec3i(*shape)]
            inputs += [margin[level], axis, int(final)]
            devices.launch(refine_kernel(), int(np.prod(shape)), inputs, device, cancel=cancel)
            src, src_start, src_shape = dst, dst_start, tuple(shape)
            src_margin[axis] = margin[level]
    for n, axis in enumerate(axes):
        final = n == len(axes) - 1
        dst = lattices if final else spare(src)
        devices.launch(
            average_kernel(), finest, [src, dst, wp.vec3i(*level_dims[0]), axis, int(final)], device, cancel=cancel
        )
        src = dst

"""Lattice pyramids: coarse copies of an image or grid that large particles are sampled on, refined
finest-ward by separable Catmull–Rom interpolation.

A particle of support H costs ~(H/Δ)^d samples on a lattice of spacing Δ; sampled on the level where it
spans ``coarse`` to 2 × ``coarse`` spacings it costs a bounded number, however large it is. Level k has
spacing 2^k Δ and ``ceil(n / 2^k) + 2 MARGIN`` points per axis: the margin carries the particles just
outside the image or grid, so interpolation near the edge sees them.

Refinement from level k + 1 to k interpolates along one axis at a time (x, then y, then z), each fine
point at phase ¼ or ¾ between coarse points. Catmull–Rom weights are a partition of unity at every phase,
so each pass preserves the lattice's sum per unit length exactly: refinement conserves mass.

Lattices are stored flat, x fastest: index ((z ny) + y) nx + x, one level after another.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .. import device as devices
from ..device import KERNEL_OPTIONS, kernel_factory

#: Lattice points beyond the image or grid on every side: Catmull–Rom needs two coarse points past the
#: last fine one.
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
    interpolated profile rings up to two of its spacings past its support), so the finest lattice holds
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

    Interpolates ``src`` (coarse along ``axis``, equal to ``dst`` along the others) to ``dst``'s points
    along ``axis``; adds into ``dst`` with ``accumulate``, else overwrites.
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
        # Fine point (f − M_f + ½) s in units of the coarse spacing 2s, from the first coarse point; then
        # the Catmull–Rom weights of the four coarse points around it.
        g = 0.5 * (float(at[axis] - dst_margin) + 0.5) + float(src_margin) - 0.5
        first = int(wp.floor(g))
        t = g - float(first)
        stride = 1
        if axis >= 1:
            stride = src_dims[0]
        if axis == 2:
            stride = src_dims[0] * src_dims[1]
        base = src_start + (at[2] * src_dims[1] + at[1]) * src_dims[0] + at[0] - at[axis] * stride
        t2 = t * t
        t3 = t2 * t
        last = src_dims[axis] - 1
        acc = 0.5 * (-t3 + 2.0 * t2 - t) * src[base + wp.clamp(first - 1, 0, last) * stride]
        acc += 0.5 * (3.0 * t3 - 5.0 * t2 + 2.0) * src[base + wp.clamp(first, 0, last) * stride]
        acc += 0.5 * (-3.0 * t3 + 4.0 * t2 + t) * src[base + wp.clamp(first + 1, 0, last) * stride]
        acc += 0.5 * (t3 - t2) * src[base + wp.clamp(first + 2, 0, last) * stride]
        if accumulate == 1:
            acc = acc + dst[dst_start + i]
        dst[dst_start + i] = acc

    return refine


def refine(lattices: wp.array, level_dims: list[tuple[int, int, int]], device: str, margin=None, cancel=None) -> None:
    """Add every level into the next finer one, coarsest first, so level 0 ends up holding the sum.

    ``cancel`` is asked between rounds of each pass (see :func:`fieldscope.device.launch`).
    """
    margin = margins(len(level_dims)) if margin is None else margin
    offsets = starts(level_dims)
    devices.check_elements(int(offsets[-1]), f"a lattice pyramid of {level_dims[0]} points")
    axes = [a for a in range(3) if level_dims[0][a] > 1]
    finest = int(np.prod(level_dims[0]))
    scratch = [devices.empty(finest, wp.float32, device, "a lattice pyramid's scratch level") for _ in axes[1:]]
    for level in range(len(level_dims) - 2, -1, -1):
        src, src_start, src_shape = lattices, int(offsets[level + 1]), tuple(level_dims[level + 1])
        src_margin = [margin[level + 1]] * 3
        for n, axis in enumerate(axes):
            shape = list(src_shape)
            shape[axis] = level_dims[level][axis]
            last = n == len(axes) - 1
            dst, dst_start = (lattices, int(offsets[level])) if last else (scratch[n], 0)
            inputs = [
                src,
                src_start,
                wp.vec3i(*src_shape),
                src_margin[axis],
                dst,
                dst_start,
                wp.vec3i(*shape),
                margin[level],
                axis,
                int(last),
            ]
            devices.launch(refine_kernel(), int(np.prod(shape)), inputs, device, cancel=cancel)
            src, src_start, src_shape = dst, dst_start, tuple(shape)
            src_margin[axis] = margin[level]

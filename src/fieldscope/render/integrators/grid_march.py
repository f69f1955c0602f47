"""Emission–absorption ray marching through a regular grid, with empty-space skipping.

Each ray is cut into segments of length ``step`` (the last one shortened to end at the exit of the
bounds); one sample per segment is classified by the transfer function into colour c and extinction σ and
composited front to back with α = 1 − exp(−σ Δt) (exact for piecewise-constant σ, so the result does
not depend on the step for a constant slab). Rays stop when the transmittance drops below
``min_transmittance``. With ``skip_empty`` the walk jumps over macrocells whose value range is
transparent (:mod:`fieldscope.fields.grid`), to the first sample past the brick, so the image is
unchanged.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import warp as wp

from ...device import kernel_factory, product
from ...fields.grid import SAMPLERS, GridData, brick_box, brick_of
from ..camera import CameraParams
from ..transfer import TransferParams, classify
from .common import MarchParams, pixel_ray, ray_box


@kernel_factory(variants=product(("nearest", "trilinear"), (False, True)))
def grid_dvr_kernel(interpolation: str, skip_empty: bool) -> wp.Kernel:
    """Kernel ``(offset, cam, grid, tf, march, accum)`` adding one DVR frame into ``accum``."""
    sample = SAMPLERS[interpolation]
    skip = 1 if skip_empty else 0

    @wp.kernel(module="unique")
    def grid_dvr(
        offset: int,
        cam: CameraParams,
        g: GridData,
        tf: TransferParams,
        mp: MarchParams,
        accum: wp.array(dtype=wp.vec4),
    ):
        pid = wp.tid() + offset
        o, d, js = pixel_ray(cam, mp, pid)
        t0, t1 = ray_box(o, d, g.lo, g.hi)
        t0 = wp.max(t0, 0.0)
        colour = wp.vec3(0.0)
        trans = float(1.0)
        if t1 > t0:
            dt = mp.step
            nseg = int(wp.ceil((t1 - t0) / dt))
            k = int(0)
            while k < nseg:
                ts = t0 + float(k) * dt
                seg = wp.min(ts + dt, t1) - ts
                p = o + d * (ts + js * seg)
                k_next = k + 1
                transparent = bool(False)
                if wp.static(skip == 1):
                    b = brick_of(g, p)
                    if g.empty[b[0], b[1], b[2]] != wp.uint8(0):
                        transparent = True
                        blo, bhi = brick_box(g, b)
                        bt0, bt1 = ray_box(o, d, blo, bhi)
                        # First segment whose sample lies past the brick; one earlier absorbs rounding.
                        k_next = wp.max(k_next, int(wp.ceil((bt1 - t0) / dt - js)) - 1)
                if not transparent:
                    e = classify(tf, sample(g, p))
                    if e[3] > 0.0:
                        a = 1.0 - wp.exp(-e[3] * seg)
                        colour = colour + wp.vec3(e[0], e[1], e[2]) * (trans * a)
                        trans = trans * (1.0 - a)
                        if trans < mp.min_transmittance:
                            k_next = nseg
                k = k_next
        accum[pid] = accum[pid] + wp.vec4(colour[0], colour[1], colour[2], 1.0 - trans)

    return grid_dvr

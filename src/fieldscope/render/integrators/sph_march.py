"""Exact SPH volume rendering: every sample sums every neighbour within its support.

The field at a sample is A(x) = Σ_j a_j W(|x − x_j|, H_j) from the particles' level grids
(:mod:`fieldscope.sph.cellgrid`), classified and composited as in the grid integrator: segments of
``step`` with a jittered offset per frame, α from the opacity-corrected step LUT, early termination.
This is the reference the stochastic renderer (Piochowiak et al. 2020) is measured against.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import warp as wp

from ...device import KERNEL_OPTIONS, kernel_factory
from ...fields import SAMPLERS
from ..camera import CameraParams
from ..transfer import TransferParams, segment_emission
from .common import MarchParams, block_pixel, pixel_ray, ray_box


@kernel_factory(variants=lambda: [(key,) for key in SAMPLERS if key[0] == "sph"])
def sph_dvr_kernel(key: tuple) -> wp.Kernel:
    """Kernel ``(offset, cam, sph, tf, march, accum)`` adding one exact DVR frame into ``accum``."""
    data_type, sample, bounds = SAMPLERS[key]

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def sph_dvr(
        offset: int,
        cam: CameraParams,
        s: data_type,
        tf: TransferParams,
        mp: MarchParams,
        accum: wp.array(dtype=wp.vec4),
    ):
        pid = block_pixel(cam, wp.tid() + offset)
        if pid < 0:
            return
        o, d, js = pixel_ray(cam, mp, pid)
        lo, hi = bounds(s)
        t0, t1 = ray_box(o, d, lo, hi)
        t0 = wp.max(t0, 0.0)
        colour = wp.vec3(0.0)
        trans = float(1.0)
        if t1 > t0:
            dt = mp.step
            nseg = int(wp.ceil((t1 - t0) / dt))
            nfull = int((t1 - t0) / dt)
            k = int(0)
            while k < nseg:
                t = t0 + (float(k) + js) * dt
                seg = dt
                if k >= nfull:  # the last segment ends at the exit, shortened
                    seg = t1 - (t0 + float(k) * dt)
                    t = t1 - (1.0 - js) * seg
                v = sample(s, o + d * t)
                e = segment_emission(tf, v, seg, k >= nfull)
                colour = colour + wp.vec3(e[0], e[1], e[2]) * trans
                trans = trans * (1.0 - e[3])
                if trans < mp.min_transmittance:
                    k = nseg
                k = k + 1
        accum[pid] = accum[pid] + wp.vec4(colour[0], colour[1], colour[2], 1.0 - trans)

    return sph_dvr

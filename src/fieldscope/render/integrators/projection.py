"""Scalar images of any field: maximum intensity projection, line integral (projection) and slices.

* ``mip``: the largest sampled value along the ray (NaN where the ray misses the data: no sample).
* ``projection``: ∫ f dt along the ray, midpoint rule on segments of ``step`` (in field units × length);
  0 where the ray misses the data (an integral over nothing), so the image sums to the integral in view.
* ``slice``: the value where the ray crosses the plane ``x[slice_axis] = slice_position`` (NaN off the data).

With a clip range (:mod:`fieldscope.render.clip`) MIP takes the samples of the lattice segments that meet the
range, the projection weighs each by its overlap with the range, and a slice is drawn only where its point
lies in the range, so the boxes of a decomposition composite (max, sum, the one drawn) to the whole image.

The kernels are built per sampler: a field kind registers ``(data struct, sampler, bounds)`` in
:data:`fieldscope.fields.SAMPLERS`, and the factory closes over them, so one source serves every field and
device.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import warp as wp

from ...device import KERNEL_OPTIONS, kernel_factory
from ...fields import SAMPLERS
from ..camera import CameraParams
from .common import MarchParams, block_pixel, ray_prologue

MODES = ("mip", "projection", "slice")


@kernel_factory(variants=lambda: [(*key, mode) for key in SAMPLERS for mode in MODES])
def scalar_kernel(kind: str, variant: str, mode: str) -> wp.Kernel:
    """Kernel ``(offset, cam, data, march, accum)`` adding one scalar frame into ``accum``."""
    data_type, sample, bounds = SAMPLERS[(kind, variant)]
    m = MODES.index(mode)

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def scalar_image(
        offset: int,
        cam: CameraParams,
        data: data_type,
        mp: MarchParams,
        accum: wp.array(dtype=wp.float32),
    ):
        pid = block_pixel(cam, wp.tid() + offset)
        if pid < 0:
            return
        lo, hi = bounds(data)
        r = ray_prologue(cam, mp, pid, lo, hi)
        o = r.o
        d = r.d
        result = float(wp.nan)  # no sample (mip, slice)
        if wp.static(m == 1):
            result = 0.0  # a line integral over nothing
        if wp.static(m == 2):
            a = mp.slice_axis
            if wp.abs(d[a]) > 1.0e-20:
                t = (mp.slice_position - o[a]) / d[a]
                if t >= r.ta and t <= r.tb:
                    result = sample(data, o + d * t)
        elif r.end > r.first:
            dt = r.dt
            acc = float(0.0)
            if wp.static(m == 0):
                acc = -float(wp.inf)
            for k in range(r.first, r.end):
                # The midpoint rule's own arithmetic (not segment()'s): it draws today's images bit for bit.
                ts = r.t0 + float(k) * dt
                te = wp.min(ts + dt, r.t1)
                seg = te - ts
                v = sample(data, o + d * (ts + r.js * seg))
                if wp.static(m == 0):
                    acc = wp.max(acc, v)  # every sample of a segment that meets the range
                else:
                    if k == r.head or k == r.tail:  # cut by the clip range: its overlap with [ta, tb]
                        seg = wp.max(wp.min(te, r.tb) - wp.max(ts, r.ta), 0.0)
                    acc = acc + v * seg
            result = acc
        accum[pid] = accum[pid] + result

    return scalar_image

"""Emission–absorption ray marching through a regular grid, with empty-space skipping.

Each ray is cut into segments of length ``step`` (the last one shortened to end at the exit of the
bounds); one sample per segment is classified by the transfer function into colour c and extinction σ and
composited front to back with α = 1 − exp(−σ Δt) (exact for piecewise-constant σ, so the result does
not depend on the step for a constant slab). Full-length segments read α from the step LUT baked for Δt
(:func:`~fieldscope.render.transfer.classify_step`); the last, shorter one computes it. Rays stop when
the transmittance drops below ``min_transmittance``.

With ``skip_empty`` the walk goes one macrocell at a time and jumps over those whose value range is
transparent (:mod:`fieldscope.fields.grid`) to the first sample past them, so the image is unchanged.
With a clip range only the lattice segments meeting it are drawn (:func:`~.common.segment`), the walk
starting at the first of them; bricks are judged at the segments' own samples, so skipping stays exact.
Trilinear samples inside one cell of the stencil come from the cell's exact cubic along the ray
(:func:`~fieldscope.fields.grid.ray_cubic`), rebuilt only when the ray leaves the cell (Amanatides & Woo
1987 for the cell exits).

A neural field (:mod:`fieldscope.fields.neural`) is walked the same way, over the geometry and stored
macrocells of the grid it stands for, and its network is evaluated at every sample (the ``network``
variant): there is no grid of values.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import warp as wp

from ...device import KERNEL_OPTIONS, kernel_factory, product
from ...fields.grid import (
    GridData,
    brick_box,
    brick_of,
    cell_corners,
    cell_exit,
    nearest_voxel,
    ray_cubic,
    to_voxel,
    trilinear_cell,
)
from ...fields.neural import NeuralData, network_at_voxel
from ..camera import CameraParams
from ..transfer import TransferParams, segment_emission
from .common import MarchParams, block_pixel, box_exit, ray_prologue, segment


@wp.func
def geometry(g: GridData) -> GridData:
    return g


@wp.func
def geometry(d: NeuralData) -> GridData:  # noqa: F811 (a Warp overload: the neural field's grid)
    return d.grid


@kernel_factory(variants=product(("nearest", "trilinear", "network"), (False, True)))
def grid_dvr_kernel(interpolation: str, skip_empty: bool) -> wp.Kernel:
    """Kernel ``(offset, cam, grid, tf, march, accum)`` adding one DVR frame into ``accum``; ``grid`` is a
    :class:`~fieldscope.fields.grid.GridData` (``nearest``, ``trilinear``) or, for ``network``, a
    :class:`~fieldscope.fields.neural.NeuralData`."""
    trilinear = interpolation == "trilinear"
    neural = interpolation == "network"
    data_type = NeuralData if neural else GridData
    skip = 1 if skip_empty else 0

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def grid_dvr(
        offset: int,
        cam: CameraParams,
        data: data_type,
        tf: TransferParams,
        mp: MarchParams,
        accum: wp.array(dtype=wp.vec4),
    ):
        pid = block_pixel(cam, wp.tid() + offset)
        if pid < 0:
            return
        g = geometry(data)
        r = ray_prologue(cam, mp, pid, g.lo, g.hi)
        colour = wp.vec3(0.0)
        trans = float(1.0)
        if r.end > r.first:
            # March in voxel coordinates: c(t) = ov + dv t.
            ov = to_voxel(g, r.o)
            dv = wp.cw_mul(r.d, g.inv_spacing)
            inv_dv = wp.vec3(1.0 / dv[0], 1.0 / dv[1], 1.0 / dv[2])  # inf on axis-parallel rays: unused there
            t0 = r.t0
            t1 = r.t1
            js = r.js
            dt = r.dt
            k = r.first
            t_ref = float(0.0)
            tau_exit = float(-1.0)  # no cell yet
            cubic = wp.vec4()
            while k < r.end:
                k_end = r.end
                if wp.static(skip == 1):
                    # One macrocell at a time: skip it whole if transparent, else march its samples. The
                    # bricks hold the samples at their lattice places, whatever the clip cuts of the segments.
                    ts = t0 + float(k) * dt
                    c = ov + dv * (ts + js * (wp.min(ts + dt, t1) - ts))
                    b = brick_of(g, c)
                    blo, bhi = brick_box(g, b)
                    bt1 = box_exit(ov, dv, inv_dv, blo, bhi)
                    past = int(wp.ceil((bt1 - t0) / dt - js))  # first sample beyond the brick
                    if g.empty[b[0], b[1], b[2]] != wp.uint8(0):
                        # One sample early, so that rounding never skips a sample outside the brick.
                        k_end = k
                        k = wp.clamp(past - 1, k + 1, r.end)
                    else:
                        k_end = wp.clamp(past, k + 1, r.end)
                while k < k_end:
                    t, seg, exact = segment(r, k)
                    v = float(0.0)
                    if wp.static(neural):
                        v = network_at_voxel(data, ov + dv * t)
                    elif wp.static(trilinear):
                        # Inside a cell the interpolant along the ray is a cubic in t (ray_cubic):
                        # rebuild it only when the ray leaves the cell.
                        tau = t - t_ref
                        if tau >= tau_exit:
                            n, frac = trilinear_cell(g, ov + dv * t)
                            low, high = cell_corners(g, n)
                            cubic = ray_cubic(low, high, frac, dv)
                            tau_exit = cell_exit(frac, dv, inv_dv)
                            t_ref = t
                            tau = 0.0
                        v = ((cubic[3] * tau + cubic[2]) * tau + cubic[1]) * tau + cubic[0]
                    else:
                        v = nearest_voxel(g, ov + dv * t)
                    e = segment_emission(tf, v, seg, exact)
                    colour = colour + wp.vec3(e[0], e[1], e[2]) * trans
                    trans = trans * (1.0 - e[3])
                    if trans < mp.min_transmittance:
                        k_end = k
                        k = r.end
                    k = k + 1
        accum[pid] = accum[pid] + wp.vec4(colour[0], colour[1], colour[2], 1.0 - trans)

    return grid_dvr

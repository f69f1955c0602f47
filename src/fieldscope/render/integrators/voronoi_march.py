"""Voronoi integrators: the exact cell walk, and ray marching over the nearest or linear reconstruction.

**Walk** (``voronoi-walk``): a ray starts in the cell of the generator nearest its entry point and passes
from cell to cell through the faces. In cell i the face shared with Delaunay neighbour j lies in the
bisector plane through (x_i + x_j) / 2 with normal n = x_j − x_i; a ray o + t·d with d·n > 0 crosses it at
t = ((x_i + x_j)/2 − o)·n / (d·n), and the exit is the smallest such crossing (the cell is convex and holds
the ray's current point, so every crossing lies ahead). The next cell is that neighbour. Each cell's
constant value is integrated over its exact chord: DVR composites α = 1 − exp(−σ·chord), projection adds
value × chord, MIP takes the largest value met — no step size, so no sampling aliasing.

**March** (``voronoi-nearest``, ``voronoi-linear``): DVR, MIP and projections sample at segment midpoints
(jittered with the frame), each located by a greedy Delaunay walk from the previous sample's cell and
reconstructed there (:mod:`fieldscope.fields.voronoi`); slices go through the shared scalar kernel.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import warp as wp

from ...device import KERNEL_OPTIONS, kernel_factory, product
from ...fields.voronoi import MAX_WALK, VoronoiData, voronoi_locate, voronoi_seed, voronoi_value
from ..camera import CameraParams
from ..transfer import TransferParams, segment_emission
from .common import MarchParams, block_pixel, pixel_ray, ray_box

WALK_MODES = ("dvr", "mip", "projection")


@wp.func
def cell_exit(v: VoronoiData, c: int, o: wp.vec3, d: wp.vec3, t: float):
    """Where the ray leaves generator ``c``'s cell (never before ``t``) and the generator it enters."""
    pc = v.points[c]
    best = float(1.0e30)
    nxt = int(-1)
    for k in range(v.nbr_start[c], v.nbr_start[c + 1]):
        j = v.nbr[k]
        pj = v.points[j]
        n = pj - pc
        dn = wp.dot(d, n)
        if dn > 0.0:
            tj = wp.dot(0.5 * (pj + pc) - o, n) / dn
            if tj < best:
                best = tj
                nxt = j
    return wp.max(best, t), nxt


@kernel_factory(variants=product(WALK_MODES))
def voronoi_walk_kernel(mode: str) -> wp.Kernel:
    """Kernel ``(offset, cam, cells, tf, march, accum)`` adding one walked frame into ``accum``."""
    m = WALK_MODES.index(mode)
    accum_type = wp.vec4 if m == 0 else wp.float32

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def voronoi_walk(
        offset: int,
        cam: CameraParams,
        v: VoronoiData,
        tf: TransferParams,
        mp: MarchParams,
        accum: wp.array(dtype=accum_type),
    ):
        pid = block_pixel(cam, wp.tid() + offset)
        if pid < 0:
            return
        o, d, js = pixel_ray(cam, mp, pid)
        t0, t1 = ray_box(o, d, v.lo, v.hi)
        t0 = wp.max(t0, 0.0)
        colour = wp.vec3(0.0)
        trans = float(1.0)
        total = float(0.0)
        if wp.static(m == 1):
            total = -float(wp.inf)
        if t1 > t0:
            p = o + d * t0
            c = voronoi_locate(v, p, voronoi_seed(v, p))
            t = t0
            for _ in range(MAX_WALK):
                t_out, nxt = cell_exit(v, c, o, d, t)
                t_end = wp.min(t_out, t1)
                chord = t_end - t
                val = v.value[v.owner[c]]
                if wp.static(m == 0):
                    e = segment_emission(tf, val, chord, True)
                    colour = colour + wp.vec3(e[0], e[1], e[2]) * trans
                    trans = trans * (1.0 - e[3])
                    if trans < mp.min_transmittance:
                        break
                elif wp.static(m == 1):
                    if chord > 0.0:
                        total = wp.max(total, val)
                else:
                    total = total + val * chord
                if t_out >= t1 or nxt < 0:
                    break
                t = t_out
                c = nxt
        if wp.static(m == 0):
            accum[pid] = accum[pid] + wp.vec4(colour[0], colour[1], colour[2], 1.0 - trans)
        else:
            if t1 <= t0:
                total = float(wp.nan)
            accum[pid] = accum[pid] + total

    return voronoi_walk


MARCH_MODES = ("dvr", "mip", "projection")


@kernel_factory(variants=product(MARCH_MODES))
def voronoi_march_kernel(mode: str) -> wp.Kernel:
    """Kernel ``(offset, cam, cells, tf, march, accum)`` marching the nearest or linear reconstruction (the
    gradients in ``cells`` are zero for nearest): DVR, MIP or the line integral, midpoint rule."""
    m = MARCH_MODES.index(mode)
    accum_type = wp.vec4 if m == 0 else wp.float32

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def voronoi_march(
        offset: int,
        cam: CameraParams,
        v: VoronoiData,
        tf: TransferParams,
        mp: MarchParams,
        accum: wp.array(dtype=accum_type),
    ):
        pid = block_pixel(cam, wp.tid() + offset)
        if pid < 0:
            return
        o, d, js = pixel_ray(cam, mp, pid)
        t0, t1 = ray_box(o, d, v.lo, v.hi)
        t0 = wp.max(t0, 0.0)
        colour = wp.vec3(0.0)
        trans = float(1.0)
        total = float(0.0)
        if wp.static(m == 1):
            total = -float(wp.inf)
        if t1 > t0:
            dt = mp.step
            nseg = int(wp.ceil((t1 - t0) / dt))
            nfull = int((t1 - t0) / dt)
            c = voronoi_seed(v, o + d * t0)
            for k in range(nseg):
                t = t0 + (float(k) + js) * dt
                seg = dt
                if k >= nfull:
                    seg = t1 - (t0 + float(k) * dt)
                    t = t1 - (1.0 - js) * seg
                p = o + d * t
                c = voronoi_locate(v, p, c)  # from the previous sample's cell: a step or two
                val = voronoi_value(v, c, p)
                if wp.static(m == 0):
                    e = segment_emission(tf, val, seg, k >= nfull)
                    colour = colour + wp.vec3(e[0], e[1], e[2]) * trans
                    trans = trans * (1.0 - e[3])
                    if trans < mp.min_transmittance:
                        break
                elif wp.static(m == 1):
                    total = wp.max(total, val)
                else:
                    total = total + val * seg
        if wp.static(m == 0):
            accum[pid] = accum[pid] + wp.vec4(colour[0], colour[1], colour[2], 1.0 - trans)
        else:
            if t1 <= t0:
                total = float(wp.nan)
            accum[pid] = accum[pid] + total

    return voronoi_march

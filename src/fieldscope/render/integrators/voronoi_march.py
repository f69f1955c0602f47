"""Voronoi integrators: the exact cell walk, and ray marching over the nearest or linear reconstruction.

**Walk** (``voronoi-walk``): a ray starts in the cell of the generator nearest its entry point and passes
from cell to cell through the faces. In cell i the face shared with Delaunay neighbour j lies in the
bisector plane through (x_i + x_j) / 2 with normal n = x_j − x_i; a ray o + t·d with d·n > 0 crosses it at
t = ((x_i + x_j)/2 − o)·n / (d·n), and the exit is the smallest such crossing (the cell is convex and holds
the ray's current point, so every crossing lies ahead). The next cell is that neighbour. Each cell's
constant value is integrated over its exact chord: DVR composites α = 1 − exp(−σ·chord), projection adds
value × chord, MIP takes the largest value met — no step size, so no sampling aliasing. A ray that misses
the cells gives 0 in a projection and NaN (no sample) in a MIP, as every integrator does.

**March** (``voronoi-nearest``, ``voronoi-linear``): DVR, MIP and projections sample at segment midpoints
(jittered with the frame), each located by a greedy Delaunay walk from the previous sample's cell and
reconstructed there (:mod:`fieldscope.fields.voronoi`); slices go through the shared scalar kernel.

With a clip range (:mod:`fieldscope.render.clip`) the walk starts in the cell holding the range's start and
clips its chords to the range (it needs no lattice); the march draws the lattice segments meeting the range
(:func:`~.common.segment`).
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import warp as wp

from ...device import KERNEL_OPTIONS, kernel_factory, product
from ...fields.voronoi import MAX_WALK, VoronoiData, voronoi_locate, voronoi_seed, voronoi_value
from ..camera import CameraParams
from ..transfer import TransferParams, segment_emission
from .common import MarchParams, block_pixel, ray_prologue, segment

MODES = ("dvr", "mip", "projection")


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


METHODS = ("walk", "march")


@kernel_factory(variants=product(METHODS, MODES))
def voronoi_kernel(method: str, mode: str) -> wp.Kernel:
    """Kernel ``(offset, cam, cells, tf, march, accum)`` adding one frame of ``mode`` (dvr, mip, projection)
    into ``accum``: by the exact cell ``walk``, or by marching (``march``) the nearest or linear reconstruction
    (the gradients in ``cells`` are zero for nearest) at midpoints of steps of ``march.step``."""
    walk = method == "walk"
    m = MODES.index(mode)
    accum_type = wp.vec4 if m == 0 else wp.float32

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def voronoi_image(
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
        r = ray_prologue(cam, mp, pid, v.lo, v.hi)
        o = r.o
        d = r.d
        colour = wp.vec3(0.0)
        trans = float(1.0)
        total = float(0.0)
        if wp.static(m == 1):
            total = -float(wp.inf)
        if r.tb > r.ta:
            # The walk starts in the cell holding the range's start and needs no lattice; the march starts
            # from the first drawn segment (each sample is located from the previous one's cell).
            p0 = o + d * r.ta
            c = voronoi_seed(v, p0)
            if wp.static(walk):
                c = voronoi_locate(v, p0, c)
            t = r.ta
            t_out = r.ta
            nxt = int(-1)
            k = r.first
            for _ in range(MAX_WALK):
                # One segment: a cell's chord (walk) or a step (march), with the value that fills it.
                seg = float(0.0)
                val = float(0.0)
                shortened = True
                if wp.static(walk):
                    t_out, nxt = cell_exit(v, c, o, d, t)
                    seg = wp.min(t_out, r.tb) - t
                    val = v.value[v.owner[c]]
                else:
                    if k >= r.end:
                        break
                    ts, seg, shortened = segment(r, k)
                    p = o + d * ts
                    c = voronoi_locate(v, p, c)  # from the previous sample's cell: a step or two
                    val = voronoi_value(v, c, p)
                if wp.static(m == 0):
                    e = segment_emission(tf, val, seg, shortened)
                    colour = colour + wp.vec3(e[0], e[1], e[2]) * trans
                    trans = trans * (1.0 - e[3])
                    if trans < mp.min_transmittance:
                        break
                elif wp.static(m == 1):
                    if seg > 0.0:
                        total = wp.max(total, val)
                else:
                    total = total + val * seg
                if wp.static(walk):
                    if t_out >= r.tb or nxt < 0:
                        break
                    t = t_out
                    c = nxt
                else:
                    k = k + 1
        if wp.static(m == 0):
            accum[pid] = accum[pid] + wp.vec4(colour[0], colour[1], colour[2], 1.0 - trans)
        else:
            if wp.static(m == 1):
                nothing = r.tb <= r.ta
                if wp.static(not walk):
                    nothing = r.end <= r.first  # no segment drawn (first = end = 0 where ta ≥ tb)
                if nothing:
                    total = float(wp.nan)  # mip: no sample; a projection that misses stays 0
            accum[pid] = accum[pid] + total

    return voronoi_image

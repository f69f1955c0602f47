"""Device pieces every integrator shares: march settings, the ray prologue, ray–box clipping, random streams.

Every ray-marching kernel starts with :func:`ray_prologue` (pixel → camera ray → entry and exit of the data,
lattice and clip boxes → the lattice segments to draw) and takes its segments from :func:`segment`, so the
clip range (:mod:`fieldscope.render.clip`) and the sample lattice mean the same in every integrator.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import warp as wp

from ..camera import CameraParams, generate_ray


@wp.struct
class MarchParams:
    """Per-frame ray-marching settings."""

    step: float  # segment length along the ray, field units
    frame: int
    seed: int
    jitter: int  # 0: pixel centres and segment midpoints; 1: random offsets per (pixel, frame)
    min_transmittance: float  # early ray termination threshold
    slice_axis: int
    slice_position: float  # world coordinate of the slice plane
    # Clip range (fieldscope.render.clip): with clip = 1, only the part of each ray inside [clip_lo,
    # clip_hi] is rendered, on the sample lattice anchored where the ray enters [lattice_lo, lattice_hi]
    # (lattice_lo[0] > lattice_hi[0]: the data's own bounds). clip = 0: whole rays, as without a clip.
    clip: int
    clip_lo: wp.vec3
    clip_hi: wp.vec3
    lattice_lo: wp.vec3
    lattice_hi: wp.vec3


@wp.func
def ray_box(o: wp.vec3, d: wp.vec3, lo: wp.vec3, hi: wp.vec3):
    """Parametric entry and exit of ray ``o + t d`` through the box (t_enter > t_exit if missed)."""
    t0 = float(-1.0e30)
    t1 = float(1.0e30)
    for a in range(3):
        if wp.abs(d[a]) < 1.0e-20:
            if o[a] < lo[a] or o[a] > hi[a]:
                t0 = 1.0e30
                t1 = -1.0e30
        else:
            inv = 1.0 / d[a]
            ta = (lo[a] - o[a]) * inv
            tb = (hi[a] - o[a]) * inv
            t0 = wp.max(t0, wp.min(ta, tb))
            t1 = wp.min(t1, wp.max(ta, tb))
    return t0, t1


@wp.func
def ray_span(o: wp.vec3, d: wp.vec3, lo: wp.vec3, hi: wp.vec3, mp: MarchParams) -> wp.vec4:
    """The ray's sample lattice and the part of it to render: ``(T0, T1, ta, tb)``.

    Segments of ``mp.step`` are laid from T0, where the ray enters the lattice box (the data bounds
    ``lo``–``hi``, or ``mp.lattice_lo``–``lattice_hi`` when set), the last one ending at its exit T1; only
    ``ta ≤ t ≤ tb`` is rendered: [T0, T1] itself without a clip, its part inside the clip box with one
    (:mod:`fieldscope.render.clip`). Nothing is rendered where ``ta ≥ tb``.
    """
    t0, t1 = ray_box(o, d, lo, hi)
    t0 = wp.max(t0, 0.0)
    span = wp.vec4(t0, t1, t0, t1)
    if mp.clip != 0:
        if mp.lattice_lo[0] <= mp.lattice_hi[0]:
            l0, l1 = ray_box(o, d, mp.lattice_lo, mp.lattice_hi)
            span = wp.vec4(wp.max(l0, 0.0), l1, t0, t1)
        c0, c1 = ray_box(o, d, mp.clip_lo, mp.clip_hi)
        span = wp.vec4(span[0], span[1], wp.max(span[2], wp.max(c0, span[0])), wp.min(span[3], wp.min(c1, span[1])))
    return span


@wp.func
def box_exit(o: wp.vec3, d: wp.vec3, inv_d: wp.vec3, lo: wp.vec3, hi: wp.vec3) -> float:
    """Parametric exit of ray ``o + t d`` from a box it is inside; ``inv_d`` = 1 / d."""
    t = float(1.0e30)
    for a in range(3):
        if d[a] > 0.0:
            t = wp.min(t, (hi[a] - o[a]) * inv_d[a])
        elif d[a] < 0.0:
            t = wp.min(t, (lo[a] - o[a]) * inv_d[a])
    return t


@wp.func
def floor_int(x: float, lo: int, hi: int) -> int:
    """⌊x⌋ clamped to [lo, hi], clamped as a float first: converting a float outside the int range is
    undefined (x86 gives INT_MIN where CUDA saturates), so an unclamped huge bound would differ by device."""
    return int(wp.floor(wp.clamp(x, float(lo), float(hi))))


@wp.func
def ceil_int(x: float, lo: int, hi: int) -> int:
    """⌈x⌉ clamped to [lo, hi], clamped as a float first (see :func:`floor_int`)."""
    return int(wp.ceil(wp.clamp(x, float(lo), float(hi))))


#: Work items walk the image in BLOCK × BLOCK pixel blocks: neighbouring rays read neighbouring voxels, so a
#: CPU thread (and a CUDA warp) keeps its voxels in cache; a row-major walk evicts them between rows.
BLOCK = 8


def work_items(width: int, height: int) -> int:
    """Number of work items covering a ``width`` × ``height`` image in whole blocks."""
    return -(-width // BLOCK) * -(-height // BLOCK) * BLOCK * BLOCK


@wp.func
def block_pixel(cam: CameraParams, item: int) -> int:
    """Pixel index (row-major) of work item ``item``, or −1 for items past the image edge."""
    blocks_x = (cam.width + BLOCK - 1) // BLOCK
    b = item // (BLOCK * BLOCK)
    w = item % (BLOCK * BLOCK)
    px = (b % blocks_x) * BLOCK + w % BLOCK
    py = (b // blocks_x) * BLOCK + w // BLOCK
    pid = py * cam.width + px
    if px >= cam.width or py >= cam.height:
        pid = -1
    return pid


@wp.func
def pixel_ray(cam: CameraParams, mp: MarchParams, pid: int):
    """Camera ray of pixel ``pid`` and the step offset in [0, 1) for this frame.

    Without jitter the ray passes through the pixel centre and samples sit at segment midpoints.
    With jitter, the sub-pixel position and the step offset come from a counter-based stream seeded
    by (seed, frame, pixel), so every device gives the same image and frames are independent.
    """
    px = pid % cam.width
    py = pid // cam.width
    jx = float(0.5)
    jy = float(0.5)
    js = float(0.5)
    if mp.jitter != 0:
        rng = wp.rand_init(mp.seed * 1000003 + mp.frame * 7919 + 17, pid)
        jx = wp.randf(rng)
        jy = wp.randf(rng)
        js = wp.randf(rng)
    o, d = generate_ray(cam, float(px) + jx, float(py) + jy)
    return o, d, js


@wp.struct
class Ray:
    """One pixel's ray and its sample lattice, from :func:`ray_prologue` (ray parameters in field units).

    Segment k of the lattice is [t0 + k·dt, min(t0 + (k+1)·dt, t1)]; its sample sits at t0 + (k + js)·dt, the
    last, shortened one's at t1 − (1 − js)·seg. Segments ``first`` ≤ k < ``end`` meet the rendered range
    [ta, tb] and are drawn; those outside [``regular``, ``special``) are shortened or cut by the range.
    """

    o: wp.vec3
    d: wp.vec3
    js: float  # step offset in [0, 1)
    dt: float
    t0: float  # lattice entry T0 and exit T1
    t1: float
    ta: float  # rendered range: ta = t0 and tb = t1 without a clip
    tb: float
    nfull: int  # segments of full length
    first: int
    end: int
    head: int  # the first drawn segment when ta cuts it, else −1
    tail: int  # the last drawn segment when tb cuts it, else past every segment
    special: int  # min(nfull, tail): from here on a segment is shortened or cut
    regular: int  # the first segment neither shortened nor cut: first, or first + 1 where ta cuts first


@wp.func
def ray_prologue(cam: CameraParams, mp: MarchParams, pid: int, lo: wp.vec3, hi: wp.vec3) -> Ray:
    """Pixel ``pid``'s camera ray (:func:`pixel_ray`), its entry and exit of the data box ``lo``–``hi``
    and of the lattice and clip boxes (:func:`ray_span`), and the lattice segments that meet the clipped range.

    Without a clip (``mp.clip == 0``) every segment of [T0, T1] is drawn, as the integrators always have.
    Nothing is drawn where ``ta ≥ tb`` (``first == end``).
    """
    r = Ray()
    o, d, js = pixel_ray(cam, mp, pid)
    span = ray_span(o, d, lo, hi, mp)
    if d[0] == 0.0 and d[1] == 0.0 and d[2] == 0.0:  # no ray: a pixel outside a fisheye's circle
        span = wp.vec4(0.0)
    r.o = o
    r.d = d
    r.js = js
    r.dt = mp.step
    r.t0 = span[0]
    r.t1 = span[1]
    r.ta = span[2]
    r.tb = span[3]
    r.first = 0
    r.end = 0
    r.nfull = 0
    r.head = -1
    r.tail = 0
    if r.tb > r.ta:  # then T0 ≤ ta < tb ≤ T1: the counts below are finite
        nseg = int(wp.ceil((r.t1 - r.t0) / r.dt))
        r.nfull = int((r.t1 - r.t0) / r.dt)
        r.end = nseg
        r.tail = nseg
        if mp.clip != 0:
            # The same float expression gives one box's tb and its neighbour's ta, so floor and ceil of it
            # hand a segment the split plane cuts to both boxes and no segment to neither.
            r.first = floor_int((r.ta - r.t0) / r.dt, 0, nseg)
            r.end = ceil_int((r.tb - r.t0) / r.dt, r.first, nseg)
            if r.ta > r.t0:
                r.head = r.first
            if r.tb < r.t1:
                r.tail = r.end - 1
    r.special = wp.min(r.nfull, r.tail)
    r.regular = r.first
    if r.head >= 0:
        r.regular = wp.min(r.first + 1, r.special)  # ≤ special, so that special − regular ≥ 0
    return r


@wp.func
def segment(r: Ray, k: int):
    """Lattice segment ``k`` of ray ``r``: ``(t, length, exact)``, its sample's ray parameter, the length
    drawn, and whether that length is not the full step (α then needs the exact exp, not the step LUT).

    The last segment ends at T1, shortened; a segment the clip range cuts keeps its own sample and is
    shortened to its overlap with [ta, tb], so the two boxes' α = 1 − e^{−σa} and 1 − e^{−σ(dt−a)} composite
    to the whole segment's. The compiler inlines this function (and :func:`ray_prologue`) into each kernel.
    A full segment inside the range costs one unsigned compare, k − regular < special − regular, as the
    inline ``k < nfull`` it replaced did: two signed compares (``k < special and k != head``) made the
    nearest-neighbour DVR kernel 2–4 % slower (benchmarks/bench_prologue.py).
    """
    t = r.t0 + (float(k) + r.js) * r.dt
    seg = r.dt
    exact = False
    if wp.uint32(k - r.regular) >= wp.uint32(r.special - r.regular):
        s = r.t0 + float(k) * r.dt
        e = r.t0 + float(k + 1) * r.dt
        if k >= r.nfull:  # the last segment ends at the exit, shortened
            seg = r.t1 - s
            t = r.t1 - (1.0 - r.js) * seg
            e = r.t1
        if k == r.head or k == r.tail:  # cut by the clip range
            seg = wp.max(wp.min(e, r.tb) - wp.max(s, r.ta), 0.0)
        exact = True
    return t, seg, exact


@wp.func
def segment_t(r: Ray, k: int) -> float:
    """The ray parameter of segment ``k``'s sample alone: :func:`segment`'s ``t``, to the bit (the same
    float expressions), for walks that place samples apart from drawing them.

    The clip range only shortens segments, never moves their samples, so this needs no clip test: the SPH
    particle walk (:mod:`.sph_stochastic`) finds the samples inside each particle's chord with it, in its
    innermost loop, where the length :func:`segment` also works out would be wasted.
    """
    t = r.t0 + (float(k) + r.js) * r.dt
    if k >= r.nfull:  # the last segment ends at the exit, shortened; its sample sits in its own length
        s = r.t0 + float(k) * r.dt
        t = r.t1 - (1.0 - r.js) * (r.t1 - s)
    return t

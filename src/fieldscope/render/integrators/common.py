"""Device pieces every integrator shares: march settings, ray–box clipping, per-pixel random streams."""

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

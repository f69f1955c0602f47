"""Phase-space sheet images (Kaehler 2018; Abel, Hahn & Kaehler 2012): tetrahedra rasterised tile by tile.

Every tetrahedron a pixel's ray crosses gives an *entry event* (+ρ at depth t_in) and an *exit event*
(−ρ at t_out); between events the density along the ray is the running sum of their values, so the ray's
integral is exact, however many streams overlap. One rasteriser (:func:`sheet_raster_kernel`) walks the
work list of a frame — (tile, block) pairs from :mod:`.psea_plan` — and hands each (pixel, event pair) to
one of four actions:

``column``
    the exact column density Σ ρ × chord (PSI-style additive projection);
``kbuffer``
    Kaehler's single pass: each event goes into the pixel's k-buffer of the k nearest events by 64-bit
    atomic minimum (depth bits high, ±ρ bits low); an event pushed out of it goes to the pixel's depth
    slices (:func:`evict`), which keep its exact share of the optical depth; :func:`kbuffer_resolve_kernel`
    composites the k events, then the slices;
``count`` and ``fill``
    the exact reference (``psea-exact``): count every pixel's events, then write them all into per-pixel
    lists, which :func:`exact_resolve_kernel` sorts and composites exactly.

The depth slices (Kaehler's viewport-aligned voxelization grid with logarithmic depth spacing) are laid
out per pixel over the ray's span [z_in, z_out] through the data's bounding box, logarithmic in the distance
from a virtual eye :data:`SLICE_ORIGIN` × (z_out − z_in) in front of z_in (:func:`slice_coord`): finest
where the ray enters the data, whose structure hides the rest. Each slice s = [z_s, z_{s+1}] keeps

* D_s = Σ v of its events, the step in running density across the slice. Running densities add and
  cancel these, so each pair of slices keeps its sum D_s + D_{s+1} in double precision, exact along the ray,
  and only the split between the two in single (a rounding that cannot travel past the pair; none at all
  when one of the two holds no event);
* P_s = Σ v (z_{s+1} − z), the integral over the slice of the density its events add: with D_s the grid
  carries the exact optical depth of every evicted event, for any k and slice count;
* the depth cells (1/255 of the slice) of its nearest and farthest event, 8 bits each.

A pair of slices is 24 bytes: the double D of the pair, then four words (the first slice's D, both P, both
slices' marks), so an event's slice is read and written in at most two cache lines.

Before its first event and after its last the slice's density is exactly the running density (before and
after D_s): only the span between them is drawn at the mean density P_s leaves for it. A slice holding one
or two events is then drawn exactly (to a cell), and a caustic thinner than its slice at its depth and width
instead of spread over the slice — the error of the plain slices (Kaehler 2018) where caustics crowd.

A tetrahedron is clipped by its four face planes, in a periodic box by the box (the plan draws the
periodic images of blocks that cross its faces) and, with a clip range (:mod:`fieldscope.render.clip`), by
the clip box: its events then lie inside the box, so the partial images of adjacent boxes composite to the
whole (their column densities add; the exact reference's intervals split where the boxes meet). The depth
slices span the whole data's box, so adjacent clip boxes share their layout.

On the CPU each work unit is one whole tile, so no two threads touch a pixel and Warp's CPU atomics (plain
read–modify–writes) are safe; on CUDA the units are (tile, block) pairs spread over many threads and the
atomics are real.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import math

import warp as wp

from ...device import KERNEL_OPTIONS, kernel_factory, product
from ...fields.tetra import (
    BLOCK,
    SheetData,
    cube_particle,
    cube_tet,
    periodic_near,
    sheet_corner,
    sheet_cubes,
    tet_density,
)
from ..camera import EQUIRECT, FISHEYE, CameraParams, generate_ray, image_plane, to_pixel
from ..transfer import TransferParams, segment_emission
from .common import MarchParams, block_pixel, ceil_int, floor_int, ray_box

#: Offset of the sampled ray from the pixel centre, in pixels (an irrational-looking fraction).
RAY_NUDGE = 0.000731
#: Image tiles are TILE × TILE pixels.
TILE = 64
#: An empty k-buffer slot (larger than every event key).
EMPTY = wp.constant(wp.int64(0x7FFFFFFFFFFFFFFF))
ACTIONS = ("column", "kbuffer", "count", "fill")
#: The depth slices are logarithmic in the distance from a virtual eye this fraction of the ray's span
#: through the data in front of where it enters (→ ∞: even spacing; → 0: ever finer at the entry). Measured
#: on the Arepo z = 0 box and the Zel'dovich sheets (benchmarks/bench_psea.py --options): 0.1–0.3 draw best,
#: with the default transfer function and the opaque one alike; even spacing has 1.5× the error, 1 has 1.2×.
SLICE_ORIGIN = 0.2
#: ln(1 + 1 / SLICE_ORIGIN): the log-coordinate of the ray's exit.
SLICE_LOG = wp.constant(math.log1p(1.0 / SLICE_ORIGIN))
#: Depth cells per slice of the nearest and farthest event marks (8 bits each).
CELLS = wp.constant(255)


@wp.struct
class WorkList:
    """One frame's rasterisation work: block instances, (tile, instance) pairs by tile, and work units."""

    inst_block: wp.array(dtype=int)
    inst_stride: wp.array(dtype=int)  # level of detail: the block's cubes span stride³ cells
    inst_shift: wp.array(dtype=wp.vec3)  # periodic image offset
    pair_inst: wp.array(dtype=int)
    pair_tile: wp.array(dtype=int)
    unit_start: wp.array(dtype=int)  # a unit is a range of pairs ...
    unit_end: wp.array(dtype=int)
    split: int  # ... worked on by `split` threads (1 on the CPU, whose units are whole tiles)
    blocks: int  # blocks per side
    tiles_x: int
    # Clip range (fieldscope.render.clip): with clip = 1 only the part of each ray inside [clip_lo, clip_hi]
    # is drawn; clip = 0: whole rays.
    clip: int
    clip_lo: wp.vec3
    clip_hi: wp.vec3


@wp.struct
class EventTargets:
    """Where events go: one action's buffers (the others are empty)."""

    column: wp.array(dtype=wp.float32)
    slots: wp.array(dtype=wp.int64)  # k per pixel, sorted, EMPTY-filled
    k: int
    # Per pixel and pair of slices (s, s + 1): D_s + D_{s+1}, the Σ v of their evicted events (double:
    # running densities add and cancel these); and four words (pair_word): D_s, P_s, P_{s+1} (Σ v (z_{s+1} −
    # z) each) and both slices' nearest and farthest events' depth cells (marks: the same memory as p_sum).
    d_sum: wp.array(dtype=wp.float64)
    p_sum: wp.array(dtype=wp.float32)
    marks: wp.array(dtype=wp.uint32)
    slices: int
    # Per pixel: the slices' layout, (z_in, 1 / (SLICE_ORIGIN (z_out − z_in))) (slice_range_kernel).
    ranges: wp.array(dtype=wp.vec2)
    # Fisheye and equirect views: each pixel's sampled ray (origin, direction), made once a frame
    # (ray_table_kernel) instead of by trigonometry at every (tetrahedron, pixel) test; empty otherwise.
    ray_o: wp.array(dtype=wp.vec3)
    ray_d: wp.array(dtype=wp.vec3)
    count: wp.array(dtype=wp.int32)  # events per pixel (count) or the next free list entry (fill)
    events: wp.array(dtype=wp.int64)
    streams: int  # 1: every tetrahedron counts 1 (stream count) instead of ρ


@wp.func
def face_plane(cam: CameraParams, a: wp.vec3, b: wp.vec3, c: wp.vec3, e: wp.vec3) -> wp.vec4:
    """Face (a, b, c) of a tetrahedron whose fourth vertex is ``e``, in camera terms: with n the outward
    normal, (n·forward, n·right, n·up, n·(a − eye)). A ray through image-plane point (u, v) then meets the
    plane where :func:`tet_interval` says, with two multiply–adds per face and pixel."""
    n = wp.cross(b - a, c - a)
    if wp.dot(n, e - a) > 0.0:
        n = -n
    return wp.vec4(wp.dot(n, cam.forward), wp.dot(n, cam.right), wp.dot(n, cam.up), wp.dot(n, a - cam.eye))


@wp.func
def clip_face(cam: CameraParams, f: wp.vec4, u: float, v: float, t_in: float, t_out: float):
    """Clip [t_in, t_out] by one face. Orthographic rays start at eye + u right + v up and run along forward;
    perspective rays start at the eye along forward + u right + v up (t then in units of that vector)."""
    den = f[0]
    num = f[3] - f[1] * u - f[2] * v
    if cam.ortho == 0:
        den = f[0] + f[1] * u + f[2] * v
        num = f[3]
    return half_space(den, num, t_in, t_out)


@wp.func
def half_space(den: float, num: float, t_in: float, t_out: float):
    """[t_in, t_out] cut to the ray's part inside a face's half-space, den t ≤ num (den the face normal's
    component along the ray)."""
    if den < 0.0:
        t_in = wp.max(t_in, num / den)
    elif den > 0.0:
        t_out = wp.min(t_out, num / den)
    elif num < 0.0:
        t_out = -1.0e30  # parallel and outside
    return t_in, t_out


@wp.func
def tet_interval(cam: CameraParams, f0: wp.vec4, f1: wp.vec4, f2: wp.vec4, f3: wp.vec4, u: float, v: float):
    """Entry and exit (t ≥ 0, see :func:`clip_face`) of the ray through (u, v) in the tetrahedron whose faces
    are f0…f3; empty if entry ≥ exit."""
    t_in = float(0.0)
    t_out = float(1.0e30)
    t_in, t_out = clip_face(cam, f0, u, v, t_in, t_out)
    t_in, t_out = clip_face(cam, f1, u, v, t_in, t_out)
    t_in, t_out = clip_face(cam, f2, u, v, t_in, t_out)
    t_in, t_out = clip_face(cam, f3, u, v, t_in, t_out)
    return t_in, t_out


@wp.func
def edge_cut(p: wp.vec3, q: wp.vec3, y: float, lo: float, hi: float):
    """Widen [lo, hi] by where segment p–q of the projected tetrahedron crosses image row ``y``.

    A line meets the convex hull of four points where it meets the six segments between them, so the six
    cuts bound the pixels of a row the tetrahedron covers (for perspective views too: projection keeps
    straight lines)."""
    if (p[1] - y) * (q[1] - y) <= 0.0 and p[1] != q[1]:
        x = p[0] + (y - p[1]) * (q[0] - p[0]) / (q[1] - p[1])
        lo = wp.min(lo, x)
        hi = wp.max(hi, x)
    return lo, hi


@wp.func
def event_key(t: float, v: float) -> wp.int64:
    """64-bit key of an event: the bits of its (positive) depth high, the bits of its value ±ρ low.

    Positive IEEE floats order like their bit patterns, so keys order by depth.
    """
    return (wp.int64(wp.cast(t, wp.int32)) << wp.int64(32)) | (wp.int64(wp.cast(v, wp.int32)) & wp.int64(0xFFFFFFFF))


@wp.func
def key_depth(key: wp.int64) -> float:
    return wp.cast(wp.int32(key >> wp.int64(32)), wp.float32)


@wp.func
def key_value(key: wp.int64) -> float:
    return wp.cast(wp.int32(key & wp.int64(0xFFFFFFFF)), wp.float32)


@wp.func
def kbuffer_insert(slots: wp.array(dtype=wp.int64), base: int, k: int, key: wp.int64) -> wp.int64:
    """Insert ``key`` into the sorted k slots from ``base``; returns the key pushed out (EMPTY if none).

    Each atomic minimum leaves the smaller key in the slot and carries the larger one on, so the slots keep
    the k smallest keys in order under any interleaving of concurrent insertions.
    """
    carry = key
    i = int(0)
    if slots[base + k - 1] <= key:
        # Slots only ever decrease: a key not below the last one now can never be among the k nearest.
        i = k
    while i < k:
        old = wp.atomic_min(slots, base + i, carry)
        if old == EMPTY:
            carry = EMPTY
            i = k
        else:
            carry = wp.max(old, carry)
            i = i + 1
    return carry


@wp.func
def slice_coord(tg: EventTargets, pid: int, z: float) -> float:
    """Continuous slice coordinate u ∈ [0, N] of depth ``z`` on pixel ``pid``'s ray: slice ⌊u⌋, at fraction
    u − ⌊u⌋ through it. u = N ln(1 + (z − z_in) / L) / ln(1 + 1 / SLICE_ORIGIN), L = SLICE_ORIGIN (z_out −
    z_in): logarithmic depth slices (Kaehler 2018) seen from a virtual eye L in front of the ray's entry."""
    r = tg.ranges[pid]
    return float(tg.slices) * wp.log(1.0 + wp.max(z - r[0], 0.0) * r[1]) / SLICE_LOG


@wp.func
def slice_depth(tg: EventTargets, pid: int, u: float) -> wp.float64:
    """Depth at slice coordinate ``u`` (the inverse of :func:`slice_coord`); slice s spans
    [slice_depth(s), slice_depth(s + 1)]."""
    r = tg.ranges[pid]
    x = wp.exp(wp.float64(SLICE_LOG) * wp.float64(u) / wp.float64(tg.slices)) - wp.float64(1.0)
    return wp.float64(r[0]) + x / wp.float64(r[1])


@wp.func
def slice_index(tg: EventTargets, u: float) -> int:
    return floor_int(u, 0, tg.slices - 1)


@wp.func
def depth_cell(u: float, s: int) -> int:
    """Which of slice ``s``'s CELLS depth cells coordinate ``u`` falls in (clamped to the slice)."""
    return floor_int((u - float(s)) * float(CELLS), 0, CELLS - 1)


@wp.func
def pair_word(tg: EventTargets, pid: int, s: int, word: int) -> int:
    """Where word ``word`` of slice ``s``'s pair is in ``p_sum``: 0 the first slice's D, 1 + s % 2 slice
    ``s``'s P, 3 both slices' marks."""
    return (pid * ((tg.slices + 1) // 2) + s // 2) * 4 + word


@wp.func
def p_index(tg: EventTargets, pid: int, s: int) -> int:
    return pair_word(tg, pid, s, 1 + s % 2)


@wp.func
def mark_index(tg: EventTargets, pid: int, s: int) -> int:
    return pair_word(tg, pid, s, 3)


@wp.func
def mark(tg: EventTargets, pid: int, s: int, near: int, far: int):
    """Widen slice ``s``'s marks to cover depth cells ``near``…``far``.

    A slice's 16 bits of the word it shares with its neighbour hold CELLS − nearest (high byte) and
    farthest + 1 (low byte): both only grow, and zero memory is "no event". Two fields of a shared word
    take a compare-and-swap loop (never contended on the CPU, whose work units are whole tiles).
    """
    i = mark_index(tg, pid, s)
    shift = wp.uint32(16 * (s % 2))
    old = tg.marks[i]
    done = bool(False)
    while not done:
        lane = (old >> shift) & wp.uint32(0xFFFF)
        high = wp.max(int(lane >> wp.uint32(8)), CELLS - near)
        low = wp.max(int(lane & wp.uint32(0xFF)), far + 1)
        new = (old & ~(wp.uint32(0xFFFF) << shift)) | (wp.uint32(high * 256 + low) << shift)
        if new == old:
            done = True
        else:
            seen = wp.atomic_cas(tg.marks, i, old, new)
            if seen == old:
                done = True
            else:
                old = seen


@wp.func
def marked(tg: EventTargets, pid: int, s: int) -> wp.vec2i:
    """Slice ``s``'s nearest and farthest marked depth cells (nearest > farthest: none)."""
    lane = (tg.marks[mark_index(tg, pid, s)] >> wp.uint32(16 * (s % 2))) & wp.uint32(0xFFFF)
    return wp.vec2i(CELLS - int(lane >> wp.uint32(8)), int(lane & wp.uint32(0xFF)) - 1)


@wp.func
def slice_step(tg: EventTargets, pid: int, s: int) -> wp.float64:
    """D_s, the step in running density across slice ``s``: the pair's double sum, split by the first
    slice's single-precision D only when both slices hold events (both splits read the same words, so the
    pair's two steps add to its sum)."""
    pair = tg.d_sum[pid * ((tg.slices + 1) // 2) + s // 2]
    lanes = tg.marks[mark_index(tg, pid, s)]
    first = wp.float64(0.0)
    if (lanes & wp.uint32(0xFF0000)) == wp.uint32(0):  # the second slice's farthest mark: no event
        first = pair
    elif (lanes & wp.uint32(0xFF)) != wp.uint32(0):
        first = wp.float64(tg.p_sum[pair_word(tg, pid, s, 0)])
    if s % 2 == 0:
        return first
    return pair - first


@wp.func
def add_event(tg: EventTargets, pid: int, z: float, u: float, v: float):
    """Add one event at depth ``z`` (slice coordinate ``u``) to its depth slice: D_s += v, P_s += v (z_{s+1} −
    z) (its exact share of the optical depth), and mark its depth cell."""
    s = slice_index(tg, u)
    wp.atomic_add(tg.d_sum, pid * ((tg.slices + 1) // 2) + s // 2, wp.float64(v))
    if s % 2 == 0:
        wp.atomic_add(tg.p_sum, pair_word(tg, pid, s, 0), v)
    moment = wp.float64(v) * (slice_depth(tg, pid, float(s + 1)) - wp.float64(z))
    wp.atomic_add(tg.p_sum, p_index(tg, pid, s), float(moment))
    c = depth_cell(u, s)
    mark(tg, pid, s, c, c)


@wp.func
def evict(tg: EventTargets, pid: int, key: wp.int64):
    """Add an event pushed out of the k-buffer to the pixel's depth slices."""
    z = key_depth(key)
    add_event(tg, pid, z, slice_coord(tg, pid, z), key_value(key))


@wp.func
def evict_chord(tg: EventTargets, pid: int, z0: float, z1: float, v: float):
    """Add a whole chord [z0, z1] of density ``v`` behind the k-buffer to the depth slices. In one slice its
    events add nothing to D_s and v (z1 − z0) to P_s: no double-precision add, and the cancelling pair of
    float additions is not rounded twice."""
    u0 = slice_coord(tg, pid, z0)
    u1 = slice_coord(tg, pid, z1)
    s = slice_index(tg, u0)
    if s == slice_index(tg, u1):
        wp.atomic_add(tg.p_sum, p_index(tg, pid, s), v * (z1 - z0))
        mark(tg, pid, s, depth_cell(u0, s), depth_cell(u1, s))
    else:
        add_event(tg, pid, z0, u0, v)
        add_event(tg, pid, z1, u1, -v)


@wp.func
def record(tg: EventTargets, act: int, pid: int, t_in: float, t_out: float, v: float):
    """Hand pixel ``pid``'s chord [t_in, t_out] of density ``v`` to action ``act`` (:data:`ACTIONS`; a
    constant in each kernel, so the other branches compile away)."""
    if act == 0:
        wp.atomic_add(tg.column, pid, v * (t_out - t_in))
    elif act == 1:
        key = event_key(t_in, v)
        if tg.slots[pid * tg.k + tg.k - 1] <= key:
            # Behind the k nearest (slots only decrease): so is the exit, later still.
            evict_chord(tg, pid, t_in, t_out, v)
        else:
            out = kbuffer_insert(tg.slots, pid * tg.k, tg.k, key)
            if out != EMPTY:
                evict(tg, pid, out)
            out = kbuffer_insert(tg.slots, pid * tg.k, tg.k, event_key(t_out, -v))
            if out != EMPTY:
                evict(tg, pid, out)
    elif act == 2:
        wp.atomic_add(tg.count, pid, 2)
    else:
        e = wp.atomic_add(tg.count, pid, 2)
        tg.events[e] = event_key(t_in, v)
        tg.events[e + 1] = event_key(t_out, -v)


@wp.func
def cut_by_boxes(o: wp.vec3, d: wp.vec3, s: SheetData, w: WorkList, in_box: bool, in_clip: bool, t_in: float,
                 t_out: float):  # fmt: skip
    """Clip a chord of ray o + t d by the periodic box (unless the tetrahedron is ``in_box``) and the clip box
    (unless ``in_clip``): the clip box's faces cut chords where the adjacent box's cut the same ray, so a sum
    of the boxes' chords, or their events composited, is the whole."""
    if not in_box:
        b_in, b_out = ray_box(o, d, s.lo, s.hi)
        t_in = wp.max(t_in, b_in)
        t_out = wp.min(t_out, b_out)
    if not in_clip:
        b_in, b_out = ray_box(o, d, w.clip_lo, w.clip_hi)
        t_in = wp.max(t_in, b_in)
        t_out = wp.min(t_out, b_out)
    return t_in, t_out


@wp.func
def world_plane(a: wp.vec3, b: wp.vec3, c: wp.vec3, e: wp.vec3) -> wp.vec4:
    """Face (a, b, c) of a tetrahedron whose fourth vertex is ``e``: its outward normal n and n·a."""
    n = wp.cross(b - a, c - a)
    if wp.dot(n, e - a) > 0.0:
        n = -n
    return wp.vec4(n[0], n[1], n[2], wp.dot(n, a))


@wp.func
def cut_by_plane(f: wp.vec4, o: wp.vec3, d: wp.vec3, t_in: float, t_out: float):
    """Clip [t_in, t_out] of ray o + t d to the inside of plane ``f`` (:func:`world_plane`)."""
    n = wp.vec3(f[0], f[1], f[2])
    return half_space(wp.dot(n, d), f[3] - wp.dot(n, o), t_in, t_out)


@wp.func
def wrap_angle(x: float) -> float:
    """``x`` (radians) wrapped into [−π, π)."""
    return x - 2.0 * wp.pi * wp.floor((x + wp.pi) / (2.0 * wp.pi))


@wp.func
def sector_point(cx: float, cy: float, r: float, phi: float, rect: wp.vec4) -> wp.vec4:
    """Widen pixel rectangle ``rect`` (x_min, x_max, y_min, y_max) by the fisheye image point at radius ``r``
    pixels and angle ``phi`` from the image's right, counter-clockwise."""
    x = cx + r * wp.cos(phi)
    y = cy - r * wp.sin(phi)
    return wp.vec4(wp.min(rect[0], x), wp.max(rect[1], x), wp.min(rect[2], y), wp.max(rect[3], y))


@wp.func
def view_axes(cam: CameraParams):
    """The axis angles are measured about and the azimuth's zero and quarter: equirect: up, azimuth the
    longitude from forward towards right; fisheye and perspective: the view, azimuth from right towards up."""
    if cam.kind == EQUIRECT:
        return cam.up, cam.forward, cam.right
    return cam.forward, cam.right, cam.up


@wp.func
def polar(axis: wp.vec3, q: wp.vec3) -> float:
    """The angle between ``q`` and the unit ``axis`` (exact near 0 and π, where acos is not)."""
    return wp.atan2(wp.length(wp.cross(q, axis)), wp.dot(q, axis))


@wp.func
def sector_pixels(cam: CameraParams, theta0: float, theta1: float, phi: float, spread: float) -> wp.vec4:
    """Pixel rectangle (x_min, x_max, y_min, y_max; x_min > x_max: none) holding the directions at polar
    angles [``theta0``, ``theta1``] about :func:`view_axes`' axis with azimuths within ``spread`` of ``phi``
    (``theta0`` ≤ 0, ``theta1`` ≥ π or ``spread`` ≥ π/2: every azimuth). Equirect: latitudes and longitudes
    (every longitude where a cap crosses the seam behind the eye); fisheye and perspective: the bounding box of
    the annular sector at image radii r(θ) = θ R / (fov / 2), or tan θ in pixels per unit image plane, taken
    exactly."""
    W = float(cam.width)
    H = float(cam.height)
    every = theta0 <= 0.0 or theta1 >= wp.pi or spread >= 0.5 * wp.pi
    if cam.kind == EQUIRECT:
        y0 = theta0 / wp.pi * H - cam.offset[1]
        y1 = theta1 / wp.pi * H - cam.offset[1]
        if every or phi - spread < -wp.pi or phi + spread > wp.pi:
            return wp.vec4(-1.0e9, 1.0e9, y0, y1)
        x0 = (phi - spread) / wp.pi * 0.5 * W + 0.5 * W - cam.offset[0]
        x1 = (phi + spread) / wp.pi * 0.5 * W + 0.5 * W - cam.offset[0]
        return wp.vec4(x0, x1, y0, y1)
    top = cam.half_h
    per_unit = 0.5 * wp.min(W, H) / cam.half_h
    cx = 0.5 * W - cam.offset[0]
    if cam.kind != FISHEYE:
        top = 0.5 * wp.pi
        per_unit = 0.5 * H / cam.half_h
        cx = cx - cam.shift * per_unit
    cy = 0.5 * H - cam.offset[1]
    if theta0 >= top:  # wholly outside the field of view (or behind the perspective eye)
        return wp.vec4(1.0, 0.0, 1.0, 0.0)
    r1 = wp.min(theta1, top)
    r0 = theta0
    if cam.kind == FISHEYE:
        r1 = r1 * per_unit
        r0 = r0 * per_unit
    elif r1 >= top:
        r1 = 1.0e9  # reaching the eye's plane: unbounded on the image
        r0 = wp.tan(wp.max(r0, 0.0)) * per_unit
    else:
        r1 = wp.tan(r1) * per_unit
        r0 = wp.tan(wp.max(r0, 0.0)) * per_unit
    if every:  # about the view's axis (ahead or behind): a disc
        return wp.vec4(cx - r1, cx + r1, cy - r1, cy + r1)
    rect = wp.vec4(1.0e30, -1.0e30, 1.0e30, -1.0e30)
    rect = sector_point(cx, cy, r0, phi - spread, rect)
    rect = sector_point(cx, cy, r0, phi + spread, rect)
    rect = sector_point(cx, cy, r1, phi - spread, rect)
    rect = sector_point(cx, cy, r1, phi + spread, rect)
    for quarter in range(4):  # the sector's outer arc bulges past its corners where it crosses an axis
        axis = float(quarter) * 0.5 * wp.pi
        if wp.abs(wrap_angle(axis - phi)) <= spread:
            rect = sector_point(cx, cy, r1, axis, rect)
    return rect


@wp.func
def sphere_pixels(cam: CameraParams, centre: wp.vec3, radius: float) -> wp.vec4:
    """Pixel rectangle (:func:`sector_pixels`) holding every ray of a perspective, fisheye or equirect camera
    meeting the ball (``centre``, ``radius``): the cap of directions within α = asin(radius / distance) of its
    centre's. A ball holding the eye (or an ODS eye's circle) spans the whole image."""
    q = centre - cam.eye
    dist = wp.length(q)
    reach = radius * 1.0001 + wp.abs(cam.ods)  # the ODS origins lie within |ods| of the eye
    if dist <= reach:
        return wp.vec4(-1.0e9, 1.0e9, -1.0e9, 1.0e9)
    alpha = wp.asin(reach / dist)
    axis, e1, e2 = view_axes(cam)
    theta = polar(axis, q)
    spread = wp.asin(wp.min(wp.sin(alpha) / wp.max(wp.sin(theta), 1.0e-30), 1.0))
    return sector_pixels(cam, theta - alpha, theta + alpha, wp.atan2(wp.dot(q, e2), wp.dot(q, e1)), spread)


@wp.func
def arc_polar(axis: wp.vec3, p: wp.vec3, q: wp.vec3, lo: float, hi: float) -> wp.vec2:
    """[``lo``, ``hi``] widened by the polar angles about ``axis`` of the great-circle arc from direction ``p``
    to ``q`` (unit vectors less than π apart): its ends, and the circle's points nearest and farthest from the
    axis where they lie on the arc."""
    n = wp.cross(p, q)
    if wp.length_sq(n) < 1.0e-24:
        return wp.vec2(lo, hi)
    n = wp.normalize(n)
    near = axis - n * wp.dot(axis, n)
    if wp.length_sq(near) < 1.0e-24:  # the circle lies square to the axis: every point at π/2
        return wp.vec2(lo, hi)
    near = wp.normalize(near)
    if wp.dot(wp.cross(p, near), n) >= 0.0 and wp.dot(wp.cross(near, q), n) >= 0.0:
        lo = wp.min(lo, polar(axis, near))
    if wp.dot(wp.cross(p, -near), n) >= 0.0 and wp.dot(wp.cross(-near, q), n) >= 0.0:
        hi = wp.max(hi, polar(axis, -near))
    return wp.vec2(lo, hi)


@wp.func
def sees_along(o: wp.vec3, d: wp.vec3, g0: wp.vec4, g1: wp.vec4, g2: wp.vec4, g3: wp.vec4) -> bool:
    """Whether the ray o + t d (t ≥ 0) meets the tetrahedron of faces ``g0``–``g3`` (:func:`world_plane`)."""
    t_in, t_out = cut_by_plane(g0, o, d, 0.0, 1.0e30)
    t_in, t_out = cut_by_plane(g1, o, d, t_in, t_out)
    t_in, t_out = cut_by_plane(g2, o, d, t_in, t_out)
    t_in, t_out = cut_by_plane(g3, o, d, t_in, t_out)
    return t_out >= t_in


@wp.func
def hull_add(axis: wp.vec3, e1: wp.vec3, e2: wp.vec3, phi0: float, p: wp.vec3, h: wp.vec4) -> wp.vec4:
    """Hull bounds ``h`` (polar angles lo, hi about ``axis``; azimuths lo, hi relative to ``phi0``) widened by
    the unit direction ``p``."""
    t = polar(axis, p)
    da = wrap_angle(wp.atan2(wp.dot(p, e2), wp.dot(p, e1)) - phi0)
    return wp.vec4(wp.min(h[0], t), wp.max(h[1], t), wp.min(h[2], da), wp.max(h[3], da))


@wp.func
def hull_rect(cam: CameraParams, h: wp.vec4, phi0: float, ahead: bool, behind: bool) -> wp.vec4:
    """Pixel rectangle (:func:`sector_pixels`) of hull bounds ``h`` (:func:`hull_add`, the arcs' polar
    angles included), the view's axis ``ahead`` or ``behind`` inside the hull or not; the whole image where a
    hull wider than a quarter turn in azimuth may hold a pole the rays along the axis missed."""
    if h[3] - h[2] > 0.5 * wp.pi:
        return wp.vec4(-1.0e9, 1.0e9, -1.0e9, 1.0e9)
    theta0 = h[0]
    theta1 = h[1]
    if ahead:
        theta0 = 0.0
    if behind:
        theta1 = wp.pi
    slack = 1.0e-5  # for the float32 angles: the exact per-pixel test decides
    return sector_pixels(cam, theta0 - slack, theta1 + slack, phi0 + 0.5 * (h[2] + h[3]), 0.5 * (h[3] - h[2]) + slack)


@wp.func
def plane_gap(g: wp.vec4, p: wp.vec3) -> float:
    """Signed distance of ``p`` from face plane ``g`` (:func:`world_plane`): > 0 outside."""
    n = wp.vec3(g[0], g[1], g[2])
    return (wp.dot(n, p) - g[3]) / wp.length(n)


@wp.func
def rect_meet(r: wp.vec4, q: wp.vec4) -> wp.vec4:
    """The intersection of pixel rectangles ``r`` and ``q``."""
    return wp.vec4(wp.max(r[0], q[0]), wp.min(r[1], q[1]), wp.max(r[2], q[2]), wp.min(r[3], q[3]))


@wp.func
def tet_pixels(cam: CameraParams, a: wp.vec3, b: wp.vec3, c: wp.vec3, d: wp.vec3, g0: wp.vec4, g1: wp.vec4,
               g2: wp.vec4, g3: wp.vec4, radius: float) -> wp.vec4:  # fmt: skip
    """Pixel rectangle holding every ray of a perspective, fisheye or equirect camera meeting the tetrahedron
    (a, b, c, d) with faces ``g0``–``g3`` (``radius``: its bounding ball's): from an eye outside it, the
    directions it covers are the spherical hull of its vertices' (the segments' images are great-circle
    arcs), whose polar angles about the view's axis are bounded by its six arcs' (:func:`arc_polar`; 0 or π
    where the axis's ray meets it) and whose azimuths, the arcs being monotone in azimuth, by its vertices'
    (:func:`hull_rect`). Far tighter than its bounding ball's cap for the sheet's needles and slivers; an eye
    within 10⁻³ of its size of it or an ODS eye (rays from a circle) gets the whole image (the caller meets
    it with the ball's cap)."""
    e = cam.eye
    gap = wp.max(wp.max(plane_gap(g0, e), plane_gap(g1, e)), wp.max(plane_gap(g2, e), plane_gap(g3, e)))
    if cam.ods != 0.0 or not (gap > 1.0e-3 * radius):
        return wp.vec4(-1.0e9, 1.0e9, -1.0e9, 1.0e9)
    axis, e1, e2 = view_axes(cam)
    pa = wp.normalize(a - e)
    pb = wp.normalize(b - e)
    pc = wp.normalize(c - e)
    pd = wp.normalize(d - e)
    phi0 = wp.atan2(wp.dot(pa, e2), wp.dot(pa, e1))
    h = hull_add(axis, e1, e2, phi0, pa, wp.vec4(1.0e30, -1.0e30, 0.0, 0.0))
    h = hull_add(axis, e1, e2, phi0, pb, h)
    h = hull_add(axis, e1, e2, phi0, pc, h)
    h = hull_add(axis, e1, e2, phi0, pd, h)
    span = arc_polar(axis, pa, pb, h[0], h[1])
    span = arc_polar(axis, pa, pc, span[0], span[1])
    span = arc_polar(axis, pa, pd, span[0], span[1])
    span = arc_polar(axis, pb, pc, span[0], span[1])
    span = arc_polar(axis, pb, pd, span[0], span[1])
    span = arc_polar(axis, pc, pd, span[0], span[1])
    ahead = sees_along(e, axis, g0, g1, g2, g3)
    behind = sees_along(e, -axis, g0, g1, g2, g3)
    return hull_rect(cam, wp.vec4(span[0], span[1], h[2], h[3]), phi0, ahead, behind)


@wp.func
def box_corner(lo: wp.vec3, hi: wp.vec3, k: int) -> wp.vec3:
    """Corner ``k`` (bits x, y, z: 0 low, 1 high) of the box ``lo``–``hi``."""
    x = lo[0]
    y = lo[1]
    z = lo[2]
    if k & 1:
        x = hi[0]
    if k & 2:
        y = hi[1]
    if k & 4:
        z = hi[2]
    return wp.vec3(x, y, z)


@wp.func
def box_pixels(cam: CameraParams, lo: wp.vec3, hi: wp.vec3) -> wp.vec4:
    """Pixel rectangle (:func:`sector_pixels`) holding every ray of a perspective, fisheye or equirect camera
    meeting the box ``lo``–``hi``: the spherical hull of its corners' directions, bounded as
    :func:`tet_pixels` bounds a tetrahedron's (polar angles over the 28 arcs between corners, which hold the
    hull's edges; azimuths over the corners), within its bounding ball's cap (alone for an eye within 10⁻³
    of its size of the box or an ODS eye)."""
    radius = 0.5 * wp.length(hi - lo)
    ball = sphere_pixels(cam, 0.5 * (lo + hi), radius)
    e = cam.eye
    if cam.ods != 0.0 or not (wp.length(e - wp.min(wp.max(e, lo), hi)) > 1.0e-3 * radius):
        return ball
    axis, e1, e2 = view_axes(cam)
    p0 = wp.normalize(lo - e)
    phi0 = wp.atan2(wp.dot(p0, e2), wp.dot(p0, e1))
    h = wp.vec4(1.0e30, -1.0e30, 0.0, 0.0)
    for i in range(8):
        pi = wp.normalize(box_corner(lo, hi, i) - e)
        h = hull_add(axis, e1, e2, phi0, pi, h)
        for j in range(i + 1, 8):
            span = arc_polar(axis, pi, wp.normalize(box_corner(lo, hi, j) - e), h[0], h[1])
            h = wp.vec4(span[0], span[1], h[2], h[3])
    t_in, t_out = ray_box(e, axis, lo, hi)
    ahead = t_out >= wp.max(t_in, 0.0)
    t_in, t_out = ray_box(e, -axis, lo, hi)
    behind = t_out >= wp.max(t_in, 0.0)
    return rect_meet(hull_rect(cam, h, phi0, ahead, behind), ball)


@wp.func
def box_cuts(s: SheetData, w: WorkList, a: wp.vec3, b: wp.vec3, c: wp.vec3, d: wp.vec3):
    """Which boxes the tetrahedron (a, b, c, d) needs its chords cut by: ``(outside, in_box, in_clip)``.
    Only images of tetrahedra that cross the periodic box's faces need clipping by the box; likewise only
    tetrahedra crossing the clip box's faces are clipped per pixel, and one that at most touches it from
    outside has no chord inside (``outside``)."""
    t_lo = wp.min(wp.min(a, b), wp.min(c, d))
    t_hi = wp.max(wp.max(a, b), wp.max(c, d))
    in_box = s.periodic == 0 or (wp.min(t_lo - s.lo) >= 0.0 and wp.max(t_hi - s.hi) <= 0.0)
    outside = False
    in_clip = True
    if w.clip != 0:
        outside = wp.max(t_lo - w.clip_hi) >= 0.0 or wp.max(w.clip_lo - t_hi) >= 0.0
        in_clip = wp.min(t_lo - w.clip_lo) >= 0.0 and wp.max(t_hi - w.clip_hi) <= 0.0
    return outside, in_box, in_clip


@wp.func
def sphere_tet(cam: CameraParams, s: SheetData, w: WorkList, tg: EventTargets, act: int, a: wp.vec3, b: wp.vec3,
               c: wp.vec3, d: wp.vec3, v: float, tx0: int, tx1: int, ty0: int, ty1: int):  # fmt: skip
    """One tetrahedron's chords through tile [tx0, tx1] × [ty0, ty1] of a fisheye or equirect view, or of a
    perspective one it reaches behind the eye of: its pixels are bounded by its bounding ball's cap
    (:func:`sphere_pixels`, a cheap first test against the tile), then by the hull of its directions
    (:func:`tet_pixels`; projections that bend lines have no scan-line edges), and each pixel's ray, from the
    view's ray table or :func:`generate_ray`, is cut by its four faces in world space."""
    centre = (a + b + c + d) * 0.25
    radius = wp.max(wp.max(wp.length(a - centre), wp.length(b - centre)), wp.max(wp.length(c - centre),
                    wp.length(d - centre)))  # fmt: skip
    rect = sphere_pixels(cam, centre, radius)  # cheap: most tetrahedra of a block miss most of its tiles
    x0 = floor_int(rect[0] - 0.5, tx0, tx1 + 1)
    x1 = ceil_int(rect[1] - 0.5, tx0 - 1, tx1)
    y0 = floor_int(rect[2] - 0.5, ty0, ty1 + 1)
    y1 = ceil_int(rect[3] - 0.5, ty0 - 1, ty1)
    if x0 > x1 or y0 > y1:
        return
    g0 = world_plane(a, b, c, d)
    g1 = world_plane(a, b, d, c)
    g2 = world_plane(a, c, d, b)
    g3 = world_plane(b, c, d, a)
    rect = rect_meet(tet_pixels(cam, a, b, c, d, g0, g1, g2, g3, radius), rect)
    x0 = floor_int(rect[0] - 0.5, tx0, tx1 + 1)
    x1 = ceil_int(rect[1] - 0.5, tx0 - 1, tx1)
    y0 = floor_int(rect[2] - 0.5, ty0, ty1 + 1)
    y1 = ceil_int(rect[3] - 0.5, ty0 - 1, ty1)
    if x0 > x1 or y0 > y1:
        return
    outside, in_box, in_clip = box_cuts(s, w, a, b, c, d)
    if outside:
        return
    table = cam.kind >= FISHEYE
    for py in range(y0, y1 + 1):
        yc = float(py) + 0.5 + 0.5 * RAY_NUDGE
        for px in range(x0, x1 + 1):
            o = wp.vec3(0.0)
            dd = wp.vec3(0.0)
            if table:
                o = tg.ray_o[py * cam.width + px]
                dd = tg.ray_d[py * cam.width + px]
            else:
                o, dd = generate_ray(cam, float(px) + 0.5 + RAY_NUDGE, yc)
            if wp.length_sq(dd) > 0.0:
                t_in, t_out = cut_by_plane(g0, o, dd, 0.0, 1.0e30)
                t_in, t_out = cut_by_plane(g1, o, dd, t_in, t_out)
                t_in, t_out = cut_by_plane(g2, o, dd, t_in, t_out)
                t_in, t_out = cut_by_plane(g3, o, dd, t_in, t_out)
                if t_out > t_in:
                    t_in, t_out = cut_by_boxes(o, dd, s, w, in_box, in_clip, t_in, t_out)
                if t_out > t_in:
                    record(tg, act, py * cam.width + px, t_in, t_out, v)


@kernel_factory(variants=lambda: [()])
def ray_table_kernel() -> wp.Kernel:
    """Kernel ``(offset, cam, origins, directions)``: each pixel's sampled ray (the rasteriser's nudged one)."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def ray_table(
        offset: int, cam: CameraParams, origins: wp.array(dtype=wp.vec3), directions: wp.array(dtype=wp.vec3)
    ):
        pid = wp.tid() + offset
        x = float(pid % cam.width) + 0.5 + RAY_NUDGE
        o, d = generate_ray(cam, x, float(pid // cam.width) + 0.5 + 0.5 * RAY_NUDGE)
        origins[pid] = o
        directions[pid] = d

    return ray_table


@kernel_factory(variants=lambda: [()])
def box_pixels_kernel() -> wp.Kernel:
    """Kernel ``(cam, lo, hi, rects)``: :func:`box_pixels` of each box (the blocks' culling)."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def box_pixels_of(cam: CameraParams, lo: wp.array(dtype=wp.vec3), hi: wp.array(dtype=wp.vec3),
                      rects: wp.array(dtype=wp.vec4)):  # fmt: skip
        i = wp.tid()
        rects[i] = box_pixels(cam, lo[i], hi[i])

    return box_pixels_of


@kernel_factory(variants=product(ACTIONS))
def sheet_raster_kernel(action: str) -> wp.Kernel:
    """Kernel ``(offset, cam, sheet, work, targets)``: every event of the work list's tetrahedra to ``action``."""
    act = ACTIONS.index(action)

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def sheet_raster(offset: int, cam: CameraParams, s: SheetData, w: WorkList, tg: EventTargets):
        item = wp.tid() + offset
        unit = item // w.split
        lane = item % w.split
        m = sheet_cubes(s)
        nb = w.blocks
        for p in range(w.unit_start[unit], w.unit_end[unit]):
            inst = w.pair_inst[p]
            tile = w.pair_tile[p]
            tx0 = (tile % w.tiles_x) * TILE
            ty0 = (tile // w.tiles_x) * TILE
            tx1 = wp.min(tx0 + TILE, cam.width) - 1
            ty1 = wp.min(ty0 + TILE, cam.height) - 1
            block = w.inst_block[inst]
            stride = w.inst_stride[inst]
            shift = w.inst_shift[inst]
            c0 = wp.vec3i(block // (nb * nb) * BLOCK, (block // nb) % nb * BLOCK, block % nb * BLOCK)
            ci = wp.min(BLOCK, m - c0[0]) // stride
            cj = wp.min(BLOCK, m - c0[1]) // stride
            ck = wp.min(BLOCK, m - c0[2]) // stride
            frame = s.positions[cube_particle(s, c0, wp.vec3i(0))]
            mass = s.mass * float(stride * stride * stride)
            for t in range(lane, 6 * ci * cj * ck, w.split):
                local = t // 6
                cube = c0 + stride * wp.vec3i(local // (cj * ck), (local // ck) % cj, local % ck)
                a, b, c, d = cube_tet(s, cube, stride, t % 6, frame)
                a = a + shift
                b = b + shift
                c = c + shift
                d = d + shift
                if cam.kind >= FISHEYE:
                    v = float(1.0)
                    if tg.streams == 0:
                        v = tet_density(s, mass, a, b, c, d)
                    sphere_tet(cam, s, w, tg, wp.static(act), a, b, c, d, v, tx0, tx1, ty0, ty1)
                    continue
                pa = to_pixel(cam, a)
                pb = to_pixel(cam, b)
                pc = to_pixel(cam, c)
                pd = to_pixel(cam, d)
                behind = cam.ortho == 0 and wp.min(wp.min(pa[2], pb[2]), wp.min(pc[2], pd[2])) <= 0.0
                if behind:
                    # Reaching behind the eye's plane: its projection is unbounded, its rays are not.
                    if wp.max(wp.max(pa[2], pb[2]), wp.max(pc[2], pd[2])) > 0.0:
                        v = float(1.0)
                        if tg.streams == 0:
                            v = tet_density(s, mass, a, b, c, d)
                        sphere_tet(cam, s, w, tg, wp.static(act), a, b, c, d, v, tx0, tx1, ty0, ty1)
                    continue
                # A vertex just in front of a perspective eye projects far outside the image: the bounds are
                # clamped to the tile as floats, so no device converts an out-of-range float to int.
                x0 = floor_int(wp.min(wp.min(pa[0], pb[0]), wp.min(pc[0], pd[0])) - 0.5, tx0, tx1 + 1)
                x1 = ceil_int(wp.max(wp.max(pa[0], pb[0]), wp.max(pc[0], pd[0])) - 0.5, tx0 - 1, tx1)
                y0 = floor_int(wp.min(wp.min(pa[1], pb[1]), wp.min(pc[1], pd[1])) - 0.5, ty0, ty1 + 1)
                y1 = ceil_int(wp.max(wp.max(pa[1], pb[1]), wp.max(pc[1], pd[1])) - 0.5, ty0 - 1, ty1)
                if x0 > x1 or y0 > y1:  # not in this tile
                    continue
                v = float(1.0)
                if tg.streams == 0:
                    v = tet_density(s, mass, a, b, c, d)
                f0 = face_plane(cam, a, b, c, d)
                f1 = face_plane(cam, a, b, d, c)
                f2 = face_plane(cam, a, c, d, b)
                f3 = face_plane(cam, b, c, d, a)
                outside, in_box, in_clip = box_cuts(s, w, a, b, c, d)
                if outside:
                    continue
                for py in range(y0, y1 + 1):
                    # A hair off the pixel centre: an undeformed lattice seen along an axis would put
                    # pixel-centre rays exactly on shared diagonal faces (counted twice or not at all).
                    yc = float(py) + 0.5 + 0.5 * RAY_NUDGE
                    lo_x = float(1.0e30)
                    hi_x = float(-1.0e30)
                    lo_x, hi_x = edge_cut(pa, pb, yc, lo_x, hi_x)
                    lo_x, hi_x = edge_cut(pa, pc, yc, lo_x, hi_x)
                    lo_x, hi_x = edge_cut(pa, pd, yc, lo_x, hi_x)
                    lo_x, hi_x = edge_cut(pb, pc, yc, lo_x, hi_x)
                    lo_x, hi_x = edge_cut(pb, pd, yc, lo_x, hi_x)
                    lo_x, hi_x = edge_cut(pc, pd, yc, lo_x, hi_x)
                    # One pixel of slack each side: the exact test below decides.
                    r0 = ceil_int(lo_x - 0.5 - RAY_NUDGE, x0 + 1, x1 + 2) - 1
                    r1 = floor_int(hi_x - 0.5 - RAY_NUDGE, x0 - 2, x1 - 1) + 1
                    for px in range(r0, r1 + 1):
                        uv = image_plane(cam, float(px) + 0.5 + RAY_NUDGE, yc)
                        pu = uv[0]
                        pv = uv[1]
                        t_in, t_out = tet_interval(cam, f0, f1, f2, f3, pu, pv)
                        if t_out > t_in:
                            scale = float(1.0)  # ray parameter -> distance along the ray
                            if cam.ortho == 0:
                                scale = wp.length(cam.forward + cam.right * pu + cam.up * pv)
                            t_in = t_in * scale
                            t_out = t_out * scale
                            if not (in_box and in_clip):
                                o, dd = generate_ray(cam, float(px) + 0.5 + RAY_NUDGE, yc)
                                t_in, t_out = cut_by_boxes(o, dd, s, w, in_box, in_clip, t_in, t_out)
                        if t_out > t_in:
                            record(tg, wp.static(act), py * cam.width + px, t_in, t_out, v)

    return sheet_raster


@wp.func
def composite(tf: TransferParams, rho: float, dz: float, colour: wp.vec3, trans: float):
    """Front-to-back over an interval of constant density: α = 1 − exp(−σ(ρ) Δz), exact."""
    if dz > 0.0:
        e = segment_emission(tf, rho, dz, True)
        colour = colour + trans * wp.vec3(e[0], e[1], e[2])
        trans = trans * (1.0 - e[3])
    return colour, trans


@wp.func
def composite_events(tf: TransferParams, events: wp.array(dtype=wp.int64), base: int, n: int, min_trans: float):
    """Composite the ``n`` sorted events from ``events[base]`` front to back, each interval at the running
    density Σ ±ρ (kept in double precision: entries and exits cancel exactly). Returns the colour, the
    transmittance, the running density and the depth of the last event."""
    colour = wp.vec3(0.0)
    trans = float(1.0)
    rho = wp.float64(0.0)
    z_prev = float(0.0)
    i = int(0)
    while i < n and trans >= min_trans:
        key = events[base + i]
        z = key_depth(key)
        if i > 0:
            colour, trans = composite(tf, float(rho), z - z_prev, colour, trans)
        rho = rho + wp.float64(key_value(key))
        z_prev = z
        i = i + 1
    return colour, trans, rho, z_prev


@kernel_factory(variants=lambda: [()])
def slice_range_kernel() -> wp.Kernel:
    """Kernel ``(offset, cam, lo, hi, z_near, z_far, targets)``: each pixel's slice layout from its ray's
    span through the box ``lo``–``hi`` (the data's bounds, which hold every tetrahedron) within the view's
    depth range [z_near, z_far]."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def slice_range(offset: int, cam: CameraParams, lo: wp.vec3, hi: wp.vec3, z_near: float, z_far: float,
                    tg: EventTargets):  # fmt: skip
        pid = wp.tid() + offset
        # The ray the rasteriser samples (its depths are distances along it, from the eye or image plane).
        x = float(pid % cam.width) + 0.5 + RAY_NUDGE
        o, d = generate_ray(cam, x, float(pid // cam.width) + 0.5 + 0.5 * RAY_NUDGE)
        t0, t1 = ray_box(o, d, lo, hi)
        z0 = wp.max(t0, z_near)
        z1 = wp.min(t1 * (1.0 + 1.0e-5), z_far)  # the depths' float32 rounding stays inside
        if z1 <= z0:  # a ray missing the data: no events, any layout
            z0 = z_near
            z1 = z_far
        tg.ranges[pid] = wp.vec2(z0, 1.0 / (SLICE_ORIGIN * (z1 - z0)))

    return slice_range


@kernel_factory(variants=lambda: [()])
def kbuffer_resolve_kernel() -> wp.Kernel:
    """Kernel ``(offset, cam, targets, tf, march, accum)``: composite each pixel's k events, then its slices."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def kbuffer_resolve(
        offset: int,
        cam: CameraParams,
        tg: EventTargets,
        tf: TransferParams,
        mp: MarchParams,
        accum: wp.array(dtype=wp.vec4),
    ):
        pid = block_pixel(cam, wp.tid() + offset)
        if pid < 0:
            return
        base = pid * tg.k
        n = int(0)
        while n < tg.k and tg.slots[base + n] != EMPTY:
            n = n + 1
        colour, trans, rho, z_prev = composite_events(tf, tg.slots, base, n, mp.min_transmittance)
        if n == tg.k:  # fewer than k events: none was evicted
            # The k-buffer is full: the rest of the ray is in the slices, from the one holding the k-th event
            # (every evicted event lies behind it). The running density holds from zp up to the next slice's
            # nearest event: the slices no event reached, and the part of a slice before its nearest event,
            # join one interval, drawn exactly at once.
            zp = wp.float64(z_prev)
            s = slice_index(tg, slice_coord(tg, pid, z_prev))
            # Slice s starts at z_s = z_in − L + g_s with g_s = L e^{c s}, c = SLICE_LOG / N (slice_depth): each
            # slice's g is the one before's times e^c, so the walk takes no exponential per slice.
            step = SLICE_LOG / float(tg.slices)
            grow = wp.exp(wp.float64(step))
            origin = wp.float64(tg.ranges[pid][0]) - wp.float64(1.0) / wp.float64(tg.ranges[pid][1])
            g = slice_depth(tg, pid, float(s)) - origin
            grow2 = grow * grow
            while s < tg.slices and trans >= mp.min_transmittance:
                if s % 2 == 0 and s + 1 < tg.slices and tg.marks[mark_index(tg, pid, s)] == wp.uint32(0):
                    # Neither slice of the pair holds an event (every event marks its slice): one load for both.
                    g = g * grow2
                    s = s + 2
                    continue
                d = slice_step(tg, pid, s)
                moment = wp.float64(tg.p_sum[p_index(tg, pid, s)])
                if d != wp.float64(0.0) or moment != wp.float64(0.0):
                    z_s = origin + g
                    z_hi = origin + g * grow
                    z_lo = wp.max(z_s, zp)  # P_s integrates from here (zp: the k-th event, in the first slice)
                    # The span from the nearest event's cell to the farthest's: before it the density is the
                    # running one, after it the running one + D_s, so the rest of P_s lies within. Cell j
                    # starts at z_s + g_s (e^{c j / CELLS} − 1) (float32: ~1e-5 of a slice).
                    c = marked(tg, pid, s)
                    near = wp.float64(wp.exp(step * float(c[0]) / float(CELLS)) - 1.0)
                    far = wp.float64(wp.exp(step * float(c[1] + 1) / float(CELLS)) - 1.0)
                    a = wp.max(z_s + g * near, z_lo)
                    b = wp.min(z_s + g * far, z_hi)
                    if b <= a:  # a span lost to rounding: the slice at its mean density
                        a = z_lo
                        b = z_hi
                    colour, trans = composite(tf, float(rho), float(a - zp), colour, trans)
                    dz = b - a
                    if dz > wp.float64(0.0):
                        excess = moment - d * (z_hi - b)
                        colour, trans = composite(tf, float(rho + excess / dz), float(dz), colour, trans)
                    rho = rho + d
                    zp = b
                g = g * grow
                s = s + 1
            if s == tg.slices:
                colour, trans = composite(tf, float(rho), float(origin + g - zp), colour, trans)
        accum[pid] = accum[pid] + wp.vec4(colour[0], colour[1], colour[2], 1.0 - trans)

    return kbuffer_resolve


@wp.func
def sift_down(a: wp.array(dtype=wp.int64), base: int, root: int, n: int):
    r = root
    while 2 * r + 1 < n:
        child = 2 * r + 1
        if child + 1 < n and a[base + child + 1] > a[base + child]:
            child = child + 1
        if a[base + r] < a[base + child]:
            tmp = a[base + r]
            a[base + r] = a[base + child]
            a[base + child] = tmp
            r = child
        else:
            r = n


@wp.func
def heap_sort(a: wp.array(dtype=wp.int64), base: int, n: int):
    """Sort a[base : base + n] in place (heap sort: O(n log n) and no scratch memory)."""
    start = n // 2 - 1
    while start >= 0:
        sift_down(a, base, start, n)
        start = start - 1
    end = n - 1
    while end > 0:
        tmp = a[base]
        a[base] = a[base + end]
        a[base + end] = tmp
        sift_down(a, base, 0, end)
        end = end - 1


@kernel_factory(variants=lambda: [()])
def exact_resolve_kernel() -> wp.Kernel:
    """Kernel ``(offset, first, start, counts, events, tf, march, accum)``: sort and composite every event of
    pixels ``first + item`` (row-major), whose lists begin at ``start``."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def exact_resolve(
        offset: int,
        first: int,
        start: wp.array(dtype=wp.int32),
        counts: wp.array(dtype=wp.int32),
        events: wp.array(dtype=wp.int64),
        tf: TransferParams,
        mp: MarchParams,
        accum: wp.array(dtype=wp.vec4),
    ):
        pid = first + wp.tid() + offset
        base = start[pid]
        n = counts[pid]
        heap_sort(events, base, n)
        colour, trans, rho, z_prev = composite_events(tf, events, base, n, mp.min_transmittance)
        accum[pid] = accum[pid] + wp.vec4(colour[0], colour[1], colour[2], 1.0 - trans)

    return exact_resolve


@kernel_factory(variants=lambda: [()])
def block_bounds_kernel() -> wp.Kernel:
    """Kernel ``(offset, sheet, blocks, lo, hi)``: the bounding box of every block's tetrahedra, each block
    in the frame of its first particle (so a block crossing a periodic box face stays in one piece); an empty
    box (lo > hi) for a block a sheet held in blocks does not hold."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def block_bounds(offset: int, s: SheetData, nb: int, lo: wp.array(dtype=wp.vec3), hi: wp.array(dtype=wp.vec3)):
        block = wp.tid() + offset
        if s.blocked != 0:
            if s.slots[block] < 0:
                lo[block] = wp.vec3(1.0e30)
                hi[block] = wp.vec3(-1.0e30)
                return
        m = sheet_cubes(s)
        c0 = wp.vec3i(block // (nb * nb) * BLOCK, (block // nb) % nb * BLOCK, block % nb * BLOCK)
        ci = wp.min(BLOCK, m - c0[0])
        cj = wp.min(BLOCK, m - c0[1])
        ck = wp.min(BLOCK, m - c0[2])
        frame = s.positions[cube_particle(s, c0, wp.vec3i(0))]
        b_lo = wp.vec3(1.0e30)
        b_hi = wp.vec3(-1.0e30)
        for local in range(ci * cj * ck):
            cube = c0 + wp.vec3i(local // (cj * ck), (local // ck) % cj, local % ck)
            origin = periodic_near(s, s.positions[cube_particle(s, cube, wp.vec3i(0))], frame)
            for c in range(8):
                p = periodic_near(s, s.positions[sheet_corner(s, cube, 1, c)], origin)
                b_lo = wp.min(b_lo, p)
                b_hi = wp.max(b_hi, p)
        lo[block] = b_lo
        hi[block] = b_hi

    return block_bounds

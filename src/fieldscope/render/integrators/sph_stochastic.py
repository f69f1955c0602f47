"""Stochastic SPH volume rendering (Piochowiak, Rapp & Dachsbacher, CGF 2020, doi 10.1111/cgf.14121).

At each ray-marching step the exact sum adds every particle whose support reaches the sample (this walk with
p ≡ 1, what the ``exact`` renderer draws). Here only a random subset is summed, each drawn particle weighted
by the inverse of its probability of being drawn, so the estimate of the field is unbiased while the work
falls with the sampling probability (their Eq. 4–6)

    p(x) = p_min + (p_max − p_min) · p_t(x) · p_i(x),     p_t = 1 − (1 − T(x₀, x))²,

p_t from the transmittance T accumulated from the eye (samples that will barely show are subsampled) and
p_i the per-cell data importance (:mod:`fieldscope.sph.importance`: 0 where empty, 1 at phase
interfaces and free surfaces, the normalised entropy of the attribute histogram elsewhere).

**Drawing the subset.** Particles sit in dense per-level cell tables (:class:`~fieldscope.sph.cellgrid.
CellTable`), counting-sorted by cell and shuffled within each cell once, with rows along the view's main
axis, so the cells i0..i1 of one row are a contiguous run of N particles. From each such run the
estimator takes every (1/p)-th particle from a uniformly random start u ∈ [0, 1/p) (systematic
sampling): every particle is drawn with probability exactly p, the number drawn is ⌊pN⌋ or ⌈pN⌉ with
mean pN (the randomised rounding of n = p·|P|), and the draws are spread evenly over the row's cells
(stratified per cell to within one particle). Each drawn particle carries the weight 1/p = N / E[n],
which makes the sum unbiased even where pN < 1 and most rows draw nothing; rounding n down
(``rounding="floor"``, kept as the naive baseline the tests refute) drops those rows and is biased low.
One hashed start per piece, rotated by the golden ratio from row to row, serves all its rows.

**Walking the ray**: samples at segment midpoints, grouped in chunks of :data:`CHUNK`; for each level, the
chunk is cut into pieces of :data:`PIECE` cells, the rows of cells within reach of a piece are sampled once,
and each drawn particle adds its kernel to the piece's samples inside its chord. A piece's draw serves its
samples (each sample's estimate stays unbiased); p_t uses T at the chunk's start (T only falls along a ray, so
p is never lower than the per-sample formula gives), p_i the largest importance of the cells the piece
crosses.

**Normalised fields** (Shepard, ``normalise``; the default for multi-phase images) are estimated as the
ratio of the subsampled sums, A = Σ a_j W / Σ w_j W over the drawn particles: where the attribute is
constant, which is where p_i sends p towards p_min, any one drawn particle gives the exact value. A sample
that no drawn particle reaches (a hole) takes, with importance sampling of one-level data, its cell's
typical value from the importance pass (the mean attribute of a one-phase, near-constant neighbourhood);
otherwise — uniform sampling has no per-cell preprocessing, and several levels' cells do not each see
every particle — the last estimate along the ray inside the particles (between reached samples, or in a
cell holding particles), and 0 beyond them.

**Multi-phase** data (their §5): each phase k has its own field A_k (the sum over its particles,
normalised by all particles' weights) and transfer function; the phases' extinctions add and their
colours mix in proportion, α = 1 − e^{−Σ τ_k}, C = Σ c_k τ_k / Σ τ_k · α.

**Clip range** (:mod:`fieldscope.render.clip`): segments are laid from where the ray enters the lattice
box, as without a clip, and only those meeting the clip range are walked, each shortened to its part
inside (with the exact α = 1 − e^{−σ·length}) but sampled where the whole ray samples it, so the images
of adjacent boxes composite front to back to the whole's. With p ≡ 1 a sample sums the same particles in
the same order (rows in table order) whatever its chunk, so the composite equals the whole to float
rounding; sampled images composited so agree in distribution only (p_t restarts at T = 1 in each box).
Given the rays' state where they enter the box (a :class:`~fieldscope.render.clip.Carry`: colour,
transmittance, the last estimate, and T at the start of the chunk the box in front was drawing), the walk
goes on from it instead, on the whole ray's chunks (a chunk the box cuts is drawn whole, its samples
composited by the box they lie in), and leaves the state the ray goes on with: boxes drawn so in turn,
front to back, give the one-box image itself (the MPI ranks' stochastic render,
:mod:`fieldscope.distributed.run`).

Random numbers are a counter-based hash of (seed, frame, pixel, the chunk's first sample, level, piece of
the chunk), identical on every device and whichever box draws the chunk, independent across frames
(progressive refinement averages frames). With p ≡ 1
(``sampling="none"``) every particle is drawn with weight 1: the exact image (the ``exact`` renderer's,
which the tests check against a plain numpy renderer; it replaced a hash-grid walk that measured slower,
benchmarks/bench_sph_exact.py). The field estimate is unbiased (the normalised ratio and hole filling are
consistent, not unbiased); the image is not quite (E[e^{−τ̂}] ≥ e^{−τ}, Jensen), so its error against the
exact image levels off rather than vanishing as frames accumulate.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import functools

import warp as wp

from ...device import KERNEL_OPTIONS, kernel_factory
from ...fields import SAMPLERS
from ...sph.cellgrid import MAX_LEVELS, CellData, cell_box, cell_index, near_slot
from ...sph.importance import MAX_PHASES
from ...sph.kernels import DEVICE_KERNELS
from ..camera import CameraParams
from ..clip import CARRY_CHUNK, CARRY_LAST, CARRY_LIGHT, CARRY_ROWS
from ..transfer import PhaseTransfers, phase_emission
from .common import MarchParams, Ray, block_pixel, ray_prologue, segment, segment_t

#: Samples accumulated per chunk of a ray (p_t is refreshed once per chunk).
CHUNK = 16
#: Piece length in cells: a piece's rows reach one support beyond it on each side, so longer pieces
#: visit fewer rows (and candidates) per sample; 4 cells (one chunk on dense data) measured fastest for
#: sampled and unsampled frames alike (1.9 s against 3.4 s for 1-cell pieces, exact bubble 1 M at 256²).
PIECE = 4.0
Chunk = wp.types.vector(length=CHUNK, dtype=wp.float32)
PhaseChunk = wp.types.vector(length=CHUNK * MAX_PHASES, dtype=wp.float32)

#: ``sampling`` modes: the paper's importance + view probability, constant p = p_max (their equal-time
#: baseline), and no sampling (p ≡ 1, the exact sum).
SAMPLING = {"importance": 0, "uniform": 1, "none": 2}
ROUNDING = {"random": 0, "floor": 1}


@wp.struct
class StochasticParams:
    p_min: float
    p_max: float
    sampling: int  # SAMPLING
    rounding: int  # ROUNDING


@wp.func
def view_ratio(trans: float) -> float:
    """p_t = 1 − (1 − T)² of transmittance T (Piochowiak et al. 2020, Eq. 5)."""
    o = 1.0 - trans
    return 1.0 - o * o


@wp.func
def sampling_probability(sp: StochasticParams, trans: float, importance: float) -> float:
    """p = p_min + (p_max − p_min) · p_t · p_i (Eq. 4), p_max for uniform sampling, 1 for none."""
    p = float(1.0)
    if sp.sampling == 0:
        p = sp.p_min + (sp.p_max - sp.p_min) * view_ratio(trans) * importance
    elif sp.sampling == 1:
        p = sp.p_max
    return p


@wp.func
def hash_mix(h: wp.uint32, v: wp.uint32) -> wp.uint32:
    """One round of a PCG-style output hash (O'Neill 2014) over h ⊕ v: a counter-based random stream."""
    x = (h ^ v) * wp.uint32(747796405) + wp.uint32(1442695041)
    x = ((x >> ((x >> wp.uint32(28)) + wp.uint32(4))) ^ x) * wp.uint32(277803737)
    return (x >> wp.uint32(22)) ^ x


@wp.func
def uniform01(h: wp.uint32) -> float:
    """A float in [0, 1) from the top 24 bits of ``h``."""
    return float(h >> wp.uint32(8)) * (1.0 / 16777216.0)


@wp.func
def stream_key(seed: int, frame: int, item: int) -> wp.uint32:
    return hash_mix(hash_mix(hash_mix(wp.uint32(0x7F4A7C15), wp.uint32(seed)), wp.uint32(frame)), wp.uint32(item))


@wp.func
def row_draws(n: int, p: float, rounding: int, u: float) -> wp.vec3:
    """Systematic draws from a run of ``n`` particles with probability ``p``: (first position, stride,
    weight); weight 0 = nothing drawn. ``u`` ∈ [0, 1) places the first draw."""
    out = wp.vec3(0.0, 0.0, 0.0)
    if n > 0 and p > 0.0:
        if p >= 1.0:
            out = wp.vec3(0.0, 1.0, 1.0)
        elif rounding == 0:
            stride = 1.0 / p
            out = wp.vec3(u * stride, stride, stride)
        else:
            m = wp.floor(p * float(n))
            if m >= 1.0:
                stride = float(n) / m
                out = wp.vec3(u * stride, stride, stride)
    return out


@wp.func
def optical_depth(alpha: float) -> float:
    """τ = −ln(1 − α), never below α (where 1 − α rounds to 1 in float32)."""
    return wp.max(-wp.log(1.0 - wp.min(alpha, 0.9999999)), alpha)


@wp.func
def typical_value(c: CellData, typical: wp.array(dtype=wp.vec2), x: wp.vec3) -> wp.vec2:
    """(phase, mean attribute) of the neighbourhood of the cell holding ``x`` on the finest level that has
    particles near (phase −1: none near on any level, −2: several phases)."""
    out = wp.vec2(-1.0, 0.0)
    for level in range(c.levels):
        ci = cell_index(c, level, x)
        if ci >= 0 and out[0] == -1.0:
            slot = near_slot(c.near_bits, c.near_rank, ci)
            if slot >= 0:
                out = typical[slot]
    return out


@wp.func
def holds_particles(c: CellData, x: wp.vec3) -> bool:
    """Whether the cell holding ``x`` has particles, on some level."""
    found = bool(False)
    for level in range(c.levels):
        ci = cell_index(c, level, x)
        if ci >= 0:
            if c.starts[ci + 1] > c.starts[ci]:
                found = True
    return found


def _sph_keys():
    return [(key,) for key in SAMPLERS if key[0] == "sph"]


@functools.cache
def _draw_piece(name: str):
    """The draw of one piece of a ray on one level, for the SPH kernel ``name`` (a closure over its W).

    The one source of the estimator: the DVR kernel calls it for every piece, and :func:`estimate_kernel`
    calls it for a one-sample piece at each point (the unbiasedness oracle draws exactly as images do).
    """
    w_kernel = DEVICE_KERNELS[name]

    @wp.func
    def draw_piece(
        c: CellData,
        level: int,
        r: Ray,
        u: float,
        p: float,
        rounding: int,
        piece: float,
        piece_end: float,
        sa: float,
        sb: float,
        k: int,
        kend: int,
        acc_in: PhaseChunk,
        norm_in: Chunk,
    ):
        """Add the particles drawn from the rows within reach of the piece [piece, piece_end) of ray ``r``
        (samples k..kend−1 of its lattice, the chunk whose samples span sa..sb) into ``acc`` (per sample and
        phase) and ``norm``; ``u`` ∈ [0, 1) is the piece's hashed start. Returns (acc, norm, kernel
        evaluations)."""
        acc = acc_in
        norm = norm_in
        count = int(0)
        multi = c.phases > 1
        reach = c.reach[level]
        o = r.o
        d = r.d
        pa = o + d * piece
        pb = o + d * wp.min(piece_end, sb)
        box = cell_box(c, level, wp.min(pa, pb) - wp.vec3(reach), wp.max(pa, pb) + wp.vec3(reach))
        i0 = int(box[0])
        i1 = int(box[3])
        n = c.dims[level]
        for kz in range(int(box[2]), int(box[5]) + 1):
            for ky in range(int(box[1]), int(box[4]) + 1):
                row = c.base[level] + (kz * n[1] + ky) * n[0]
                first = c.starts[row + i0]
                total = c.starts[row + i1 + 1] - first
                # One hashed start per piece, rotated by the golden ratio from row to row:
                # each row's start is still uniform on [0, 1) (unbiased), at a fraction of the cost.
                u = u + 0.6180339887
                u = u - wp.floor(u)
                dr = row_draws(total, p, rounding, u)
                pos = dr[0]
                weight = dr[2]
                if weight == 0.0:
                    pos = float(total)
                while pos < float(total):
                    j = first + int(pos)
                    pos = pos + dr[1]
                    q = c.p[j]
                    rel = wp.vec3(q[0], q[1], q[2]) - o
                    tc = wp.dot(rel, d)
                    ih = q[3]
                    b2 = (wp.dot(rel, rel) - tc * tc) * ih * ih
                    if b2 < 1.0:
                        chord = wp.sqrt(1.0 - b2) / ih
                        first_t = wp.max(wp.max(piece, tc - chord), sa)
                        # The first sample at or past first_t (at most one early: the loop skips it).
                        kk = wp.max(int(wp.floor((first_t - r.t0) / r.dt - r.js)), k)
                        aj = q[4] * weight
                        wj = q[5] * weight
                        slot = int(0)
                        if multi:
                            slot = int(q[6])
                        while kk < kend:
                            t = segment_t(r, kk)
                            if t >= piece_end or t > tc + chord:
                                kk = kend
                            else:
                                if t >= piece:
                                    z = (t - tc) * ih
                                    q2 = b2 + z * z
                                    if q2 < 1.0:
                                        wk = w_kernel(wp.sqrt(q2)) * ih * ih * ih
                                        count += 1
                                        ai = (kk - k) * MAX_PHASES + slot
                                        acc[ai] = acc[ai] + aj * wk
                                        norm[kk - k] = norm[kk - k] + wj * wk
                                kk += 1
        return acc, norm, count

    return draw_piece


@wp.func
def piece_start(key: wp.uint32, draw: wp.uint32) -> float:
    """The hashed start u ∈ [0, 1) of the ``draw``-th piece of a ray's stream ``key``."""
    return uniform01(hash_mix(key, draw))


@kernel_factory(variants=_sph_keys)
def stochastic_dvr_kernel(key: tuple) -> wp.Kernel:
    """Kernel ``(offset, cam, cells, transfers, importance, typical, sp, evals, march, accum)`` adding one stochastic
    DVR frame into ``accum`` and each pixel's kernel evaluations into ``evals``.

    The kernel is one function on purpose: the chunk's sums live in registers across its pieces."""
    draw_piece = _draw_piece(key[1])

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def stochastic_dvr(
        offset: int,
        cam: CameraParams,
        c: CellData,
        pt: PhaseTransfers,
        importance: wp.array(dtype=wp.float32),
        typical: wp.array(dtype=wp.vec2),
        sp: StochasticParams,
        evals: wp.array(dtype=wp.int32),
        carry: wp.array(dtype=wp.vec4),
        carried: int,
        mp: MarchParams,
        accum: wp.array(dtype=wp.vec4),
    ):
        pid = block_pixel(cam, wp.tid() + offset)
        if pid < 0:
            return
        # The ray, its lattice and the segments r.first ≤ k < r.end that meet the clip range (all of them
        # without a clip; none where the ray misses the data).
        r = ray_prologue(cam, mp, pid, c.lo, c.hi)
        colour = wp.vec3(0.0)
        trans = float(1.0)
        count = int(0)
        key = stream_key(mp.seed, mp.frame, pid)
        multi = c.phases > 1
        last = wp.vec4(0.0)
        seen = bool(False)
        t_chunk = float(1.0)  # the transmittance p_t takes for the chunk being drawn: T at its start
        k_chunk = int(-1)  # the first sample of the chunk t_chunk is of (carried: the box in front's last)
        k = r.first
        whole = r.end  # where the chunks end: the clip's end, or (carried) the whole ray's
        if carried != 0:
            # The state of the ray where it enters the clip box, from the boxes in front (CARRY_* rows),
            # and chunks on the whole ray's lattice, drawn whole where the box cuts them (the samples on
            # either side of the cut are composited by the box they lie in).
            light = carry[CARRY_ROWS * pid + CARRY_LIGHT]
            colour = wp.vec3(light[0], light[1], light[2])
            trans = light[3]
            last = carry[CARRY_ROWS * pid + CARRY_LAST]
            state = carry[CARRY_ROWS * pid + CARRY_CHUNK]
            t_chunk = state[0]
            seen = state[1] != 0.0
            k_chunk = int(state[2])
            k = r.first - r.first % CHUNK
            if r.tb > r.ta:
                whole = int(wp.ceil((r.t1 - r.t0) / r.dt))
        if r.end > r.first:
            while k < r.end:
                kend = wp.min(k + CHUNK, whole)
                if k != k_chunk:  # a chunk this box starts (else the box in front started it, at t_chunk)
                    t_chunk = trans
                    k_chunk = k
                # The chunk's pieces cover its samples, sa = the first's ray parameter to sb = the last's.
                sa = segment_t(r, k)
                sb = segment_t(r, kend - 1)
                acc = PhaseChunk()
                norm = Chunk()
                subsampled = bool(False)  # whether a piece of this chunk drew a subset (holes are possible)
                p_chunk = float(1.0)  # the lowest p of its pieces
                for level in range(c.levels):
                    piece = sa
                    # Each piece's start is keyed on the chunk, the level and the piece, as the whole ray
                    # draws them: the same draws whichever box draws the chunk.
                    chunk_key = hash_mix(key, wp.uint32(k * MAX_LEVELS + level))
                    draw = wp.uint32(0)
                    while piece <= sb:
                        piece_end = piece + PIECE * c.cell[level]
                        # The piece's importance is the largest of the cells it crosses (one lookup per
                        # cell length), so a piece reaching an interface samples it fully.
                        imp = float(0.0)
                        if sp.sampling == 0:  # only importance sampling has (and reads) per-cell importance
                            pa = r.o + r.d * piece
                            pb = r.o + r.d * wp.min(piece_end, sb)
                            for m in range(int(PIECE) + 1):
                                ci = cell_index(c, level, wp.lerp(pa, pb, float(m) / PIECE))
                                if ci >= 0:
                                    slot = near_slot(c.near_bits, c.near_rank, ci)
                                    if slot >= 0:
                                        imp = wp.max(imp, importance[slot])
                        p = sampling_probability(sp, t_chunk, imp)
                        if p < 1.0:
                            subsampled = True
                        p_chunk = wp.min(p_chunk, p)
                        draw = draw + wp.uint32(1)
                        u = piece_start(chunk_key, draw)
                        acc, norm, n_eval = draw_piece(
                            c, level, r, u, p, sp.rounding, piece, piece_end, sa, sb, k, kend, acc, norm,
                        )  # fmt: skip
                        count += n_eval
                        piece = piece_end
                reached = int(-1)  # the chunk's last sample that a drawn particle reaches
                if c.shepard != 0 and subsampled:
                    kk = kend - 1
                    while kk >= k:
                        if norm[kk - k] > 0.0:
                            reached = kk
                            kk = k
                        kk -= 1
                    if not seen and reached >= 0:
                        # Before the ray's first reached sample, holes take the value of the first one.
                        kk = k
                        while kk <= reached:
                            nk = norm[kk - k]
                            if nk > 0.0:
                                ai = (kk - k) * MAX_PHASES
                                last = wp.vec4(acc[ai], acc[ai + 1], acc[ai + 2], acc[ai + 3]) / nk
                                seen = True
                                kk = reached
                            kk += 1
                # Composite the chunk's samples in the box front to back.
                kk = wp.max(k, r.first)
                while kk < wp.min(kend, r.end):
                    t, seg, exact = segment(r, kk)
                    nk = norm[kk - k]
                    vals = wp.vec4(
                        acc[(kk - k) * MAX_PHASES],
                        acc[(kk - k) * MAX_PHASES + 1],
                        acc[(kk - k) * MAX_PHASES + 2],
                        acc[(kk - k) * MAX_PHASES + 3],
                    )
                    if c.shepard != 0:
                        if nk > 0.0:
                            vals = vals / nk
                            last = vals
                        elif subsampled:
                            # No drawn particle reaches this sample (a hole).
                            x = r.o + r.d * t
                            if sp.sampling == 0 and c.levels == 1:
                                # Importance sampling knows each cell's neighbourhood, which holds every
                                # particle that could reach x when there is one level: where it holds one
                                # phase of near-constant values, the field is their mean, in a cell holding
                                # particles, or in an empty one next to them while p ≤ ½ (a hole there is
                                # then likelier a missed draw than the particles' edge); else, between
                                # reached samples, the last estimate along the ray; else 0.
                                ty = typical_value(c, typical, x)
                                if ty[0] >= 0.0 and (p_chunk <= 0.5 or holds_particles(c, x)):
                                    vals = wp.vec4(0.0)
                                    if multi:
                                        vals[int(ty[0])] = ty[1]
                                    else:
                                        vals[0] = ty[1]
                                elif ty[0] != -1.0 and seen and kk < reached:
                                    vals = last
                            elif seen and (kk < reached or holds_particles(c, x)):
                                # Uniform sampling has no per-cell knowledge (nor one level's cells, with
                                # several): between reached samples, or in a cell holding particles, the
                                # last estimate along the ray.
                                vals = last
                    e = wp.vec4()
                    if not multi:
                        e = phase_emission(pt, 0, vals[0], seg, exact)
                    else:
                        # Phases mix only where more than one is present: elsewhere e is that phase's.
                        rgb = wp.vec3(0.0)
                        tau = float(0.0)
                        present = int(0)
                        for ph in range(MAX_PHASES):  # unrolled (a constant range)
                            ek = wp.vec4()
                            if ph < c.phases and (vals[ph] != 0.0 or pt.clear[ph] == 0):
                                ek = phase_emission(pt, ph, vals[ph], seg, exact)
                            if ek[3] > 0.0:
                                if present == 0:
                                    e = ek
                                else:
                                    if present == 1:
                                        tau = optical_depth(e[3])
                                        rgb = wp.vec3(e[0], e[1], e[2]) * (tau / e[3])
                                    tk = optical_depth(ek[3])
                                    rgb = rgb + wp.vec3(ek[0], ek[1], ek[2]) * (tk / ek[3])
                                    tau = tau + tk
                                present += 1
                        if present > 1:
                            a = 1.0 - wp.exp(-tau)
                            rgb = rgb * (a / tau)
                            e = wp.vec4(rgb[0], rgb[1], rgb[2], a)
                    colour = colour + wp.vec3(e[0], e[1], e[2]) * trans
                    trans = trans * (1.0 - e[3])
                    kk += 1
                    if trans < mp.min_transmittance:
                        kk = kend
                k = kend
                if trans < mp.min_transmittance:
                    k = r.end
        if carried != 0:  # what the ray takes on into the boxes behind
            carry[CARRY_ROWS * pid + CARRY_LIGHT] = wp.vec4(colour[0], colour[1], colour[2], trans)
            carry[CARRY_ROWS * pid + CARRY_LAST] = last
            flag = float(0.0)
            if seen:
                flag = 1.0
            carry[CARRY_ROWS * pid + CARRY_CHUNK] = wp.vec4(t_chunk, flag, float(k_chunk), 0.0)
        accum[pid] = accum[pid] + wp.vec4(colour[0], colour[1], colour[2], 1.0 - trans)
        evals[pid] = evals[pid] + count

    return stochastic_dvr


@kernel_factory(variants=_sph_keys)
def estimate_kernel(key: tuple) -> wp.Kernel:
    """Kernel ``(offset, cells, p, rounding, seed, seeds, points, out)``: the stochastic estimate of the
    field at each point for ``seeds`` independent seeds (item = point · seeds + seed index), drawn with
    constant probability ``p`` by the renderer's own draw (:func:`_draw_piece`, one sample at the point on a
    ray along the table's rows): its unbiasedness oracle."""
    draw_piece = _draw_piece(key[1])

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def estimate(
        offset: int,
        c: CellData,
        p: float,
        rounding: int,
        seed: int,
        seeds: int,
        points: wp.array(dtype=wp.vec3),
        out: wp.array(dtype=wp.float32),
    ):
        item = wp.tid() + offset
        x = points[item // seeds]
        key = stream_key(seed, item % seeds, item // seeds)
        d = wp.vec3(0.0)
        d[c.perm[0]] = 1.0
        # A one-sample chunk: the one segment of a ray from x − d/16, its midpoint at t = 1/16 exactly
        # (dt = 2⁻¹⁰), on x (a short ray: the impact parameter b² = |r|² − t_c² cancels less).
        ts = float(0.0625)
        r = Ray()
        r.d = d
        r.o = x - d * ts
        r.dt = float(0.0009765625)
        r.js = 0.5
        r.t0 = ts - 0.5 * r.dt
        r.t1 = r.t0 + r.dt
        r.nfull = 1
        r.end = 1
        acc = PhaseChunk()
        norm = Chunk()
        draw = wp.uint32(0)
        for level in range(c.levels):
            draw = draw + wp.uint32(1)
            end = ts + PIECE * c.cell[level]
            acc, norm, n_eval = draw_piece(
                c, level, r, piece_start(key, draw), p, rounding, ts, end, ts, ts, 0, 1, acc, norm,
            )  # fmt: skip
        value = acc[0]
        if c.shepard != 0 and norm[0] > 0.0:
            value = value / norm[0]
        out[item] = value

    return estimate


def estimate(field, points, p: float, seeds: int, device: str, rounding: str = "random", seed: int = 0):
    """The stochastic estimate of ``field`` at ``points`` (N, 3) for ``seeds`` independent draws with
    constant probability ``p``: an (N, seeds) float64 array (unnormalised unless the field's data is)."""
    import numpy as np

    from ... import device as devices
    from ...sph.cellgrid import cell_data

    cells = cell_data(field, device)
    pts = wp.array(np.ascontiguousarray(points, dtype=np.float32), dtype=wp.vec3, device=device)
    out = wp.zeros(len(points) * seeds, dtype=wp.float32, device=device)
    kernel = estimate_kernel(field.sampler_key(None))
    devices.launch(kernel, len(points) * seeds, [cells, float(p), ROUNDING[rounding], seed, seeds, pts, out], device)
    return out.numpy().astype(np.float64).reshape(len(points), seeds)

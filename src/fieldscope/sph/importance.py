"""Per-cell data importance p_i of the stochastic renderer (Piochowiak, Rapp & Dachsbacher 2020, §4.2).

For each cell of a :class:`~fieldscope.sph.cellgrid.CellTable` level, the particles of its
3 × 3 × 3 neighbourhood P are binned by their attribute value into a normalised histogram h of
:data:`NBINS` bins over the transfer function's axis (linear or log10, per phase), and

    H = −Σ_b h(b) log₂ h(b),    H̄ = 2^H / N_bins ∈ [1/N_bins, 1],

the "number of distinct values present" as a fraction of the bins. p_i = 0 where P is empty, 1 where P
holds particles of different phases (an interface must never be subsampled), H̄ otherwise: one value
(a homogeneous liquid) gives 1/N_bins, values spread evenly over every bin give 1. fieldscope also
gives p_i = 1 where P holds particles *and* empty cells: a free surface is an interface with the void,
where the field falls to zero within one support and a subset of the few particles reaching a sample
misplaces the surface (the tables carry empty cells around the particles so the surface cells exist).
Binning on the transfer function's axis makes "different" mean "drawn differently"; the importance is
recomputed when the range changes (milliseconds: one pass over 27 cells' particles per cell).
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations.

import time

import warp as wp

from .. import device as devices
from .. import progress
from ..device import KERNEL_OPTIONS, kernel_factory
from .cellgrid import CellData

#: Histogram bins. The paper leaves N_bins open; it sets the cost of a homogeneous region (1/N_bins of
#: an interface's). 64 bins: the normalised estimate of a near-constant field is near-exact from a few
#: particles (:mod:`fieldscope.render.integrators.sph_stochastic`), so the budget goes to interfaces and
#: gradients (equal-time RMSE on the bubble: 0.4–0.5× uniform sampling's with 64 bins, about 0.6× with 16).
NBINS = 64
Hist = wp.types.vector(length=NBINS, dtype=wp.float32)

#: A neighbourhood has a typical value (what a sample no drawn particle reaches is given, see
#: :mod:`fieldscope.render.integrators.sph_stochastic`) when its importance is at most this many bins.
TYPICAL_BINS = 2

#: Most phases drawn with their own transfer function.
MAX_PHASES = 4


@wp.struct
class PhaseAxes:
    """Per phase: the value axis of its transfer function, u = x·scale + bias ∈ [0, 1] (x = v or log10 v)."""

    scale: wp.vec4
    bias: wp.vec4
    log: wp.vec4i


@wp.func
def axis_position(ax: PhaseAxes, phase: int, v: float) -> float:
    x = v
    if ax.log[phase] != 0:
        x = wp.log10(wp.max(v, 1.0e-30))
    return wp.clamp(x * ax.scale[phase] + ax.bias[phase], 0.0, 1.0)


@kernel_factory(variants=lambda: [()])
def importance_kernel() -> wp.Kernel:
    """Kernel ``(offset, cells, level, axes, near, first, out, typical)`` writing the importance of level
    ``level``'s cells listed in ``near`` and their typical value, at their slots ``first`` + their place in
    ``near`` (:func:`~fieldscope.sph.cellgrid.near_slot`)."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def importance(
        offset: int,
        c: CellData,
        level: int,
        ax: PhaseAxes,
        near: wp.array(dtype=wp.int32),
        first: int,
        out: wp.array(dtype=wp.float32),
        typical: wp.array(dtype=wp.vec2),
    ):
        base = c.base[level]
        cid = near[wp.tid() + offset] - base
        slot = first + wp.tid() + offset
        n = c.dims[level]
        i = cid % n[0]
        j = (cid // n[0]) % n[1]
        k = cid // (n[0] * n[1])
        hist = Hist()
        count = int(0)
        total = float(0.0)
        empty = int(0)  # neighbour cells without particles (or beyond the table)
        ph_lo = int(1 << 30)
        ph_hi = int(-1)
        for kk in range(k - 1, k + 2):
            for jj in range(j - 1, j + 2):
                for ii in range(i - 1, i + 2):
                    first = int(0)
                    last = int(0)
                    if ii >= 0 and jj >= 0 and kk >= 0 and ii < n[0] and jj < n[1] and kk < n[2]:
                        cell = base + (kk * n[1] + jj) * n[0] + ii
                        first = c.starts[cell]
                        last = c.starts[cell + 1]
                    if last == first:
                        empty += 1
                    for q in range(first, last):
                        r = c.p[q]
                        ph = int(r[6])
                        ph_lo = wp.min(ph_lo, ph)
                        ph_hi = wp.max(ph_hi, ph)
                        axis = int(0)
                        if c.phases > 1:
                            axis = ph
                        b = wp.min(int(axis_position(ax, axis, r[7]) * float(NBINS)), NBINS - 1)
                        hist[b] = hist[b] + 1.0
                        total = total + r[7]
                        count += 1
        p = float(0.0)
        spread = float(0.0)  # 2^H / N_bins of the histogram
        if count > 0:
            h = float(0.0)
            inv = 1.0 / float(count)
            for b in range(NBINS):
                f = hist[b] * inv
                if f > 0.0:
                    h = h - f * wp.log2(f)
            spread = wp.min(wp.pow(2.0, h) / float(NBINS), 1.0)
            p = spread
            if ph_hi != ph_lo or empty > 0:
                p = 1.0
        out[slot] = p
        # (phase, mean A) of a one-phase neighbourhood whose values fill at most TYPICAL_BINS bins' worth of
        # entropy (near constant on the transfer function's axis); phase −1 = no particles, −2 = no typical
        # value (several phases, or values that vary).
        kind = float(-1.0)
        mean = float(0.0)
        if count > 0:
            kind = float(ph_lo)
            mean = total / float(count)
            if ph_hi != ph_lo or spread > float(TYPICAL_BINS) / float(NBINS):
                kind = -2.0
        typical[slot] = wp.vec2(kind, mean)

    return importance


def phase_axes(transfers) -> PhaseAxes:
    """The :class:`PhaseAxes` of one transfer function per phase (resolved: with a range)."""
    if len(transfers) > MAX_PHASES:
        raise ValueError(f"at most {MAX_PHASES} phases")
    scale, bias, log = [1.0] * MAX_PHASES, [0.0] * MAX_PHASES, [0] * MAX_PHASES
    for k, tf in enumerate(transfers):
        lo, hi = tf.axis()
        scale[k] = 1.0 / (hi - lo)
        bias[k] = -lo * scale[k]
        log[k] = 1 if tf.scale == "log" else 0
    ax = PhaseAxes()
    ax.scale, ax.bias, ax.log = wp.vec4(*scale), wp.vec4(*bias), wp.vec4i(*log)
    return ax


@progress.staged("importance")
def compute(table, cells: CellData, transfers, device: str) -> tuple[wp.array, wp.array, float]:
    """The importance of the cells of ``table`` with a particle in their neighbourhood, their typical values
    (phase, mean attribute) over it, and the seconds taken. Both arrays are indexed by the cells' slots
    (:func:`~fieldscope.sph.cellgrid.near_slot`); every other cell has importance 0 and no typical
    value (phase −1), and holds no entry: 12 bytes a cell of the table less, most of its memory.

    ``transfers`` holds one resolved transfer function per phase index of the particles (or one for all).
    """
    ax = phase_axes(transfers)
    out = wp.zeros(table.near_count, dtype=wp.float32, device=device)
    typical = wp.empty(table.near_count, dtype=wp.vec2, device=device)
    near = table.near_on(device)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for level in range(table.levels):
        inputs = [cells, level, ax, near[level], int(table.near_first[level]), out, typical]
        devices.launch(importance_kernel(), len(table.near[level]), inputs, device)
    wp.synchronize_device(device)
    return out, typical, time.perf_counter() - t0

"""SPH smoothing kernels: 3-D normalised, written once for the host (numpy) and the device (Warp).

Every kernel is expressed on its **support radius** H: W(r, H) = σ w(r/H) / H³ with w = 0 for r ≥ H and
∫ W dV = 1. Codes differ in what they store as "smoothing length" h, so a reader converts its h to H with
the code's convention (:data:`SUPPORT`): Gadget and Arepo store H itself; Phantom, Splash, sarracen, PySPH and
ChaNGa/Gasoline use H = 2h for the cubic spline; SWIFT stores h with H = γ_K h (γ_K from Dehnen & Aly 2012,
Table 1, as SWIFT's kernel_hydro.h uses).

Kernels (Dehnen & Aly 2012, MNRAS 425, 1068; Monaghan 1985 for the B-splines; Wendland 1995):

* ``cubic`` (M4), ``quartic`` (M5), ``quintic`` (M6) B-splines;
* ``wendland_c2``, ``wendland_c4``, ``wendland_c6``.

Projections need the kernel's line integral F(b) = ∫ w(√(b² + z²)) dz through impact parameter b (in units
of H), so that a particle's column density is m F(b/H) σ / H². :func:`column_table` tabulates σF for the device;
the projection's other tables (:func:`area_table`, :func:`depth_table`, :func:`lattice_sum_table`) derive from it.
"""

from __future__ import annotations

import functools
import hashlib
import math
from pathlib import Path

import numpy as np
import warp as wp

from .. import progress
from ..cache import cache_dir, stored_array
from ..errors import InvalidParameterError

#: This module's source, hashed: a stored table of an older version of the kernels is never read.
_SOURCE = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]


def table_dir() -> Path:
    """Where kernel tables are kept between processes (:func:`fieldscope.cache.cache_dir`)."""
    return cache_dir("tables")


def stored(build):
    """Keep a table in memory and on disk (:func:`fieldscope.cache.stored_array`), one ``.npy`` per
    arguments and version of this module.

    The tables are the same every time but cost 0.05–0.3 s each to build, and every command (a process)
    would build them again: a projection's whole command spent 0.4 s on them.
    """

    @functools.cache
    @functools.wraps(build)
    def table(*args, **kwargs):
        key = "-".join([build.__name__, *map(str, args), *(f"{k}={v}" for k, v in sorted(kwargs.items())), _SOURCE])

        def built() -> np.ndarray:
            with progress.stage("kernel tables", what=build.__name__):
                return build(*args, **kwargs)

        return stored_array("tables", key, np.float32, built)

    return table


def _pos(x):
    return np.maximum(x, 0.0)


def _cubic(q):
    return np.where(q < 0.5, 1 - 6 * q**2 + 6 * q**3, 2 * _pos(1 - q) ** 3)


def _quartic(q):
    return _pos(1 - q) ** 4 - 5 * _pos(0.6 - q) ** 4 + 10 * _pos(0.2 - q) ** 4


def _quintic(q):
    return _pos(1 - q) ** 5 - 6 * _pos(2 / 3 - q) ** 5 + 15 * _pos(1 / 3 - q) ** 5


def _wendland_c2(q):
    return _pos(1 - q) ** 4 * (1 + 4 * q)


def _wendland_c4(q):
    return _pos(1 - q) ** 6 * (1 + 6 * q + 35 / 3 * q**2)


def _wendland_c6(q):
    return _pos(1 - q) ** 8 * (1 + 8 * q + 25 * q**2 + 32 * q**3)


#: name -> (w(q) on the host, 3-D normalisation σ, SWIFT's γ_K = H / h)
KERNELS = {
    "cubic": (_cubic, 8 / math.pi, 1.825742),
    "quartic": (_quartic, 2.5**7 / (20 * math.pi), 2.018932),
    "quintic": (_quintic, 3.0**8 / (120 * math.pi), 2.195775),
    "wendland_c2": (_wendland_c2, 21 / (2 * math.pi), 1.936492),
    "wendland_c4": (_wendland_c4, 495 / (32 * math.pi), 2.207940),
    "wendland_c6": (_wendland_c6, 1365 / (64 * math.pi), 2.449490),
}

#: Support conventions: what each code's smoothing length means, as H / h for its default kernel.
SUPPORT = {
    "gadget": 1.0,  # Gadget-2/3/4, Arepo: h is the support radius
    "phantom": 2.0,  # Phantom, Splash, sarracen: support 2h
    "pysph": 2.0,  # PySPH CubicSpline: radius_scale 2
    "changa": 2.0,  # ChaNGa / Gasoline TIPSY hsmooth: support 2h
}


#: Phantom's support radius in units of its smoothing length h, by kernel (``radkern`` of Phantom's
#: ``kernel_*.f90``): the dump stores h, and the kernel reaches H = radkern h.
PHANTOM_RADKERN = {
    "cubic": 2.0,
    "quartic": 2.5,
    "quintic": 3.0,
    "wendland_c2": 2.0,
    "wendland_c4": 2.0,
    "wendland_c6": 2.0,
}


def check_kernel(name: str) -> str:
    if name not in KERNELS:
        raise InvalidParameterError(f"unknown SPH kernel '{name}' (available: {', '.join(KERNELS)})")
    return name


def swift_support(kernel: str) -> float:
    """SWIFT's H / h for ``kernel``."""
    return KERNELS[check_kernel(kernel)][2]


def phantom_support(kernel: str) -> float:
    """Phantom's H / h for ``kernel`` (:data:`PHANTOM_RADKERN`)."""
    return PHANTOM_RADKERN[check_kernel(kernel)]


def w(kernel: str, q) -> np.ndarray:
    """Normalised kernel σ w(q) (float64): W(r, H) = w(kernel, r / H) / H³."""
    fn, sigma, _ = KERNELS[check_kernel(kernel)]
    q = np.asarray(q, dtype=np.float64)
    return np.where(q < 1.0, sigma * fn(np.minimum(q, 1.0)), 0.0)


def line_integral(kernel: str, b) -> np.ndarray:
    """σ F(b): the normalised kernel integrated along a line at impact parameter ``b`` (units of H).

    Gauss–Legendre quadrature in z between the points where r = √(b² + z²) crosses the kernels'
    breakpoints, so each piece is a polynomial-like smooth integrand (float64, ~1e-12 relative).
    """
    b = np.atleast_1d(np.asarray(b, dtype=np.float64))
    breaks = np.array([0.0, 0.2, 1 / 3, 0.5, 0.6, 2 / 3, 1.0])
    x, wts = np.polynomial.legendre.leggauss(64)
    out = np.zeros_like(b)
    for i, bi in enumerate(b):
        if bi >= 1.0:
            continue
        zs = np.sqrt(np.maximum(breaks[breaks > bi] ** 2 - bi * bi, 0.0))
        edges = np.unique(np.concatenate([[0.0], zs]))
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            z = lo + 0.5 * (x + 1.0) * (hi - lo)
            out[i] += np.sum(w(kernel, np.sqrt(bi * bi + z * z)) * wts) * 0.5 * (hi - lo)
    return 2.0 * out


@stored
def column_table(kernel: str, n: int = 2048) -> np.ndarray:
    """σF and its 2-D Laplacian tabulated against b², shape (2, n) float32: entry i is at b = √(i / (n − 1)).

    Interpolating in b² saves a square root per pixel (F is even in b, so smooth in b²). The Laplacian
    ∇²F = F'' + F'/b (units of H⁻²) corrects a pixel-centre sample to the pixel's average:
    ⟨F⟩ = F + (Δ²/24) ∇²F + O(Δ⁴) for a square pixel of side Δ.
    """
    t = np.linspace(0.0, 1.0, n)  # t = b²: F(b) = g(t), and ∇²F = 4 g' + 4 t g'' is regular at b = 0
    g = line_integral(kernel, np.sqrt(t))
    d1 = np.gradient(g, t, edge_order=2)
    lap = 4.0 * d1 + 4.0 * t * np.gradient(d1, t, edge_order=2)
    return np.stack([g, lap]).astype(np.float32)


def _lattice_profiles(kernel: str, lo: float, hi: float, nr: int, nd: int):
    """For each support r = lo + i (hi − lo) / (nr − 1) (lattice spacings): r and the projected kernel's σF
    and ∇²σF (:func:`column_table`) at the unit lattice's points around centre offsets δx, δy =
    a / (2 (nd − 1)) ∈ [0, ½], shape (nd, nd, points, points) each."""
    tab = column_table(kernel).astype(np.float64)
    t = np.linspace(0.0, 1.0, tab.shape[1])
    d = np.linspace(0.0, 0.5, nd)
    i = np.arange(-int(np.ceil(hi)) - 1, int(np.ceil(hi)) + 2)
    for r in np.linspace(lo, hi, nr):
        x2 = ((i[None, :] - d[:, None]) / r) ** 2
        q2 = np.minimum(x2[:, None, :, None] + x2[None, :, None, :], 1.0)
        yield r, np.interp(q2, t, tab[0]), np.interp(q2, t, tab[1])


@stored
def lattice_sum_table(kernel: str, lo: float, hi: float, nr: int = 65, nd: int = 9) -> np.ndarray:
    """Riemann sums of the projected kernel on a unit lattice, shape (2, nr, nd, nd) float32.

    Entry [0, i, a, b] is Σ_lattice σF(|(m − δx, n − δy)| / r) / r² for r = lo + i (hi − lo) / (nr − 1)
    and centre offsets δx = a / (2 (nd − 1)), δy likewise in [0, ½] (the sum is even in each offset and
    1-periodic); entry [1] the same sum of the Laplacian (:func:`column_table`). A particle sampled at
    cell centres, divided by its sum, deposits its mass exactly (the sum differs from 1 by ~1e-3 at r = 3).
    """
    out = np.zeros((2, nr, nd, nd))
    for a, (r, f, lap) in enumerate(_lattice_profiles(kernel, lo, hi, nr, nd)):
        out[0, a] = f.sum(axis=(2, 3)) / r**2
        out[1, a] = lap.sum(axis=(2, 3)) / r**2
    return out.astype(np.float32)


@stored
def spline_sum_table(kernel: str, lo: float, hi: float, nr: int = 65, nd: int = 9) -> np.ndarray:
    """Sums of a particle's B-spline coefficients on a unit lattice, shape (1, nr, nd, nd) float32.

    Entry [0, i, a, b] is Σ_lattice max(σF − ∇²σF / (8 r²), 0) / r² at the supports and offsets of
    :func:`lattice_sum_table`: the coefficients a particle of support r spacings deposits on a coarse
    level of a pyramid (:mod:`fieldscope.sph.pyramid`), whose quadratic B-spline then reproduces σF to
    O(r⁻⁴). Dividing by the sum makes the spline hold the particle's mass exactly.
    """
    out = np.zeros((1, nr, nd, nd))
    for a, (r, f, lap) in enumerate(_lattice_profiles(kernel, lo, hi, nr, nd)):
        out[0, a] = np.maximum(f - lap / (8.0 * r * r), 0.0).sum(axis=(2, 3)) / r**2
    return out.astype(np.float32)


@stored
def area_table(kernel: str, n: int = 257) -> np.ndarray:
    """The projected kernel's cumulative area integral A(x, y) = ∫_{-1}^{x} ∫_{-1}^{y} σF(√(x'² + y'²)) dy' dx'.

    Tabulated on an n × n lattice over [-1, 1]² (units of H, float32, indexed ``[y, x]``), normalised so
    A(1, 1) = 1. The mass fraction of a particle in an axis-aligned rectangle is A's four-corner difference,
    and differences telescope: a particle's fractions over any tiling of its support sum to exactly 1.
    Built by midpoint quadrature on an 8× finer lattice (~1e-6).
    """
    fine = 8 * (n - 1)
    g = -1.0 + (np.arange(fine) + 0.5) * (2.0 / fine)
    col = column_table(kernel)[0].astype(np.float64)
    f = np.interp(np.minimum(g[:, None] ** 2 + g[None, :] ** 2, 1.0), np.linspace(0.0, 1.0, len(col)), col)
    cells = f.reshape(n - 1, 8, n - 1, 8).sum(axis=(1, 3))
    a = np.zeros((n, n))
    a[1:, 1:] = np.cumsum(np.cumsum(cells, axis=0), axis=1)
    return (a / a[-1, -1]).astype(np.float32)


@stored
def depth_table(kernel: str, n: int = 257) -> np.ndarray:
    """The partial line integral G(b, ζ) = ∫_{-1}^{ζ} σw(√(b² + z²)) dz on an n × n lattice over
    b ∈ [0, 1] (rows) and ζ ∈ [-1, 1] (columns), in units of H (float32).

    G(b, 1) = σF(b); a line that enters the support at depth ζ₀ and leaves at ζ₁ collects G(b, ζ₁) − G(b, ζ₀).
    Periodic projections use it for the parts of particles a box face cuts.
    """
    fine = 64 * (n - 1)
    z = -1.0 + (np.arange(fine) + 0.5) * (2.0 / fine)
    b = np.linspace(0.0, 1.0, n)
    f = w(kernel, np.hypot(b[:, None], z[None, :])) * (2.0 / fine)
    g = np.zeros((n, n))
    g[:, 1:] = np.cumsum(f.reshape(n, n - 1, 64).sum(axis=2), axis=1)
    return g.astype(np.float32)


@stored
def kernel_table(kernel: str, n: int = 2048) -> np.ndarray:
    """σw and its 3-D Laplacian tabulated against q², shape (2, n) float32: entry i is at q = √(i / (n − 1)).

    ∇²w = w'' + 2w'/q = 6 g' + 4 t g'' with g(t) = w(√t) (units of H⁻²) turns a voxel-centre sample into the
    voxel's average: ⟨w⟩ = w + (Δ²/24) ∇²w + O(Δ⁴) for a cube of side Δ.
    """
    t = np.linspace(0.0, 1.0, n)
    g = w(kernel, np.sqrt(t))
    d1 = np.gradient(g, t, edge_order=2)
    lap = 6.0 * d1 + 4.0 * t * np.gradient(d1, t, edge_order=2)
    return np.stack([g, lap]).astype(np.float32)


@stored
def volume_table(kernel: str, n: int = 65) -> np.ndarray:
    """The kernel's cumulative volume integral V(x, y, z) = ∫_{-1}^{x}∫_{-1}^{y}∫_{-1}^{z} σw dz' dy' dx'.

    Tabulated on an n³ lattice over [-1, 1]³ (units of H, float32, indexed ``[z, y, x]``), normalised so
    V(1, 1, 1) = 1: a particle's mass fraction in a box is V's eight-corner difference, and the fractions over
    any tiling of its support telescope to exactly 1. Built by midpoint quadrature on a 4× finer lattice
    (n odd, so the octants mirror each other).
    """
    half = 2 * (n - 1)  # fine points on [0, 1]; the octants mirror each other
    g = (np.arange(half) + 0.5) / half
    x2 = (g * g).astype(np.float32)
    q2 = np.minimum(x2[:, None, None] + x2[None, :, None] + x2[None, None, :], 1.0)
    tab = kernel_table(kernel)[0]
    octant = np.interp(q2, np.linspace(0.0, 1.0, len(tab)), tab).reshape(n // 2, 4, n // 2, 4, n // 2, 4)
    octant = octant.sum(axis=(1, 3, 5), dtype=np.float64)
    cells = np.concatenate([octant[::-1], octant], axis=0)
    cells = np.concatenate([cells[:, ::-1], cells], axis=1)
    cells = np.concatenate([cells[:, :, ::-1], cells], axis=2)
    v = np.zeros((n, n, n))
    v[1:, 1:, 1:] = cells.cumsum(0).cumsum(1).cumsum(2)
    return (v / v[-1, -1, -1]).astype(np.float32)


# ----------------------------------------------------------------------------------------------- device
@wp.func
def w_cubic(q: float) -> float:
    """σ w(q) of the M4 cubic spline (support q < 1)."""
    r = float(0.0)
    if q < 0.5:
        r = 1.0 - 6.0 * q * q + 6.0 * q * q * q
    elif q < 1.0:
        t = 1.0 - q
        r = 2.0 * t * t * t
    return r * 2.5464790894703255  # 8 / π


@wp.func
def w_quartic(q: float) -> float:
    """σ w(q) of the M5 quartic spline."""
    r = float(0.0)
    if q < 1.0:
        t = 1.0 - q
        r = t * t * t * t
        if q < 0.6:
            t = 0.6 - q
            r = r - 5.0 * t * t * t * t
            if q < 0.2:
                t = 0.2 - q
                r = r + 10.0 * t * t * t * t
    return r * 9.71404681957369  # 2.5⁷ / (20 π)


@wp.func
def w_quintic(q: float) -> float:
    """σ w(q) of the M6 quintic spline."""
    r = float(0.0)
    if q < 1.0:
        t = 1.0 - q
        r = t * t * t * t * t
        if q < 2.0 / 3.0:
            t = 2.0 / 3.0 - q
            r = r - 6.0 * t * t * t * t * t
            if q < 1.0 / 3.0:
                t = 1.0 / 3.0 - q
                r = r + 15.0 * t * t * t * t * t
    return r * 17.403593027098758  # 3⁸ / (120 π)


@wp.func
def w_wendland_c2(q: float) -> float:
    """σ w(q) of the Wendland C2 kernel."""
    r = float(0.0)
    if q < 1.0:
        t = 1.0 - q
        t2 = t * t
        r = t2 * t2 * (1.0 + 4.0 * q)
    return r * 3.3422538049298023  # 21 / (2 π)


@wp.func
def w_wendland_c4(q: float) -> float:
    """σ w(q) of the Wendland C4 kernel."""
    r = float(0.0)
    if q < 1.0:
        t = 1.0 - q
        t2 = t * t
        r = t2 * t2 * t2 * (1.0 + 6.0 * q + 35.0 / 3.0 * q * q)
    return r * 4.923856051905513  # 495 / (32 π)


@wp.func
def w_wendland_c6(q: float) -> float:
    """σ w(q) of the Wendland C6 kernel."""
    r = float(0.0)
    if q < 1.0:
        t = 1.0 - q
        t2 = t * t
        t4 = t2 * t2
        r = t4 * t4 * (1.0 + 8.0 * q + 25.0 * q * q + 32.0 * q * q * q)
    return r * 6.78895304126366  # 1365 / (64 π)


#: name -> device function σ w(q), for the integrators' kernel factories
DEVICE_KERNELS = {
    "cubic": w_cubic,
    "quartic": w_quartic,
    "quintic": w_quintic,
    "wendland_c2": w_wendland_c2,
    "wendland_c4": w_wendland_c4,
    "wendland_c6": w_wendland_c6,
}

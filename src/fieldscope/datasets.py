"""Deterministic built-in demo data, so every command works with no file at all.

SPH demos (support radii from the 48 nearest neighbours, densities by summation):

* ``sph_clumps`` — Plummer spheres (Plummer 1911) of log-uniform scale radii in a uniform background, in
  the unit cube: clustered like a cosmological or star-forming region, with supports spanning decades;
  ``n`` sets the particle count (1e4 … 1e7), ``seed`` the realisation.
* ``bubble`` — a gas bubble (phase 1, 1/100 the density) rising in a liquid (phase 0) in a unit cube,
  particles on a jittered lattice: the two-phase set of the stochastic renderer.

Grid demos:

* ``marschner_lobb`` — the Marschner & Lobb (1994) test signal on [−1, 1]³, the classic probe of
  reconstruction filters: ρ = (1 − sin(πz/2) + α(1 + cos(2π f_M cos(πr/2)))) / (2(1 + α)),
  r = √(x² + y²), f_M = 6, α = 0.25.
* ``shells`` — nested spherical shells modulated in angle, a test of depth ordering and opacity.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import InvalidParameterError
from .fields.grid import GridField
from .models import one_line


def _axes(n: int, lo: float = -1.0, hi: float = 1.0):
    c = lo + (np.arange(n) + 0.5) * (hi - lo) / n
    return np.meshgrid(c, c, c, indexing="ij")


def marschner_lobb(n: int = 128, f_m: float = 6.0, alpha: float = 0.25) -> GridField:
    """Marschner–Lobb signal sampled at the centres of ``n``³ voxels spanning [−1, 1]³."""
    x, y, z = _axes(n)
    r = np.sqrt(x * x + y * y)
    rho = (1 - np.sin(np.pi * z / 2) + alpha * (1 + np.cos(2 * np.pi * f_m * np.cos(np.pi * r / 2)))) / (
        2 * (1 + alpha)
    )
    return GridField(
        rho.astype(np.float32),
        spacing=(2.0 / n,) * 3,
        origin=(-1.0, -1.0, -1.0),
        name="density",
        source="demo:marschner_lobb",
        meta={"demo": "marschner_lobb"},
    )


def shells(n: int = 128) -> GridField:
    """Three nested shells (radii 0.3, 0.55, 0.8), denser inwards, the outer two opened by windows."""
    x, y, z = _axes(n)
    r = np.sqrt(x * x + y * y + z * z)
    theta = np.arccos(np.clip(z / np.maximum(r, 1e-9), -1, 1))
    phi = np.arctan2(y, x)
    v = np.zeros_like(r)
    for radius, amp, lobes in ((0.3, 1.0, 0), (0.55, 0.7, 3), (0.8, 0.45, 4)):
        window = 1.0 if lobes == 0 else np.clip(1.5 * np.cos(lobes * phi) * np.sin(theta) + 0.5, 0, 1)
        v += amp * window * np.exp(-0.5 * ((r - radius) / 0.04) ** 2)
    return GridField(
        v.astype(np.float32),
        spacing=(2.0 / n,) * 3,
        origin=(-1.0, -1.0, -1.0),
        name="density",
        source="demo:shells",
        meta={"demo": "shells"},
    )


def clump_positions(n: int = 100_000, clumps: int = 16, background: float = 0.3, seed: int = 0):
    """The positions of :func:`sph_clumps`, without its neighbour search (benchmarks write them to files of
    10⁷ particles, where the search would cost minutes).

    Returns
    -------
    positions : numpy.ndarray
        (n, 3) float64 in [0, 1]³: ``n − ⌊n background⌋`` particles in Plummer spheres, the rest uniform.
    centres : numpy.ndarray
        (clumps, 3) the spheres' centres.
    scales : numpy.ndarray
        (clumps,) their Plummer radii a.
    """
    rng = np.random.default_rng(seed)
    nb = int(n * background)
    centres = rng.uniform(0.2, 0.8, (clumps, 3))
    scales = np.exp(rng.uniform(np.log(0.005), np.log(0.05), clumps))
    weights = rng.uniform(0.5, 1.5, clumps)
    owner = rng.choice(clumps, size=n - nb, p=weights / weights.sum())
    u = rng.uniform(1e-3, 0.999, n - nb)  # Plummer radii: r = a (u^(-2/3) − 1)^(-1/2), cut at 1e3 u
    r = scales[owner] / np.sqrt(u ** (-2.0 / 3.0) - 1.0)
    direction = rng.normal(size=(n - nb, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    inner = centres[owner] + direction * np.minimum(r, 0.25)[:, None]
    return np.clip(np.concatenate([inner, rng.uniform(0, 1, (nb, 3))]), 0.0, 1.0), centres, scales


def sph_clumps(n: int = 100_000, clumps: int = 16, background: float = 0.3, seed: int = 0):
    """Plummer clumps in a uniform background: ``n`` particles of equal mass (total 1) in [0, 1]³."""
    from .fields.sph import SphField

    pos, centres, scales = clump_positions(n, clumps, background, seed)
    # A temperature that falls into the clumps (hot diffuse gas, cold cores), for colouring by attribute.
    d = np.full(n, np.inf)
    for c, a in zip(centres, scales, strict=True):
        d = np.minimum(d, np.linalg.norm(pos - c, axis=1) / a)
    temperature = 1e4 * (1.0 + 100.0 * d / (1.0 + d))
    return SphField(
        pos,
        None,
        np.full(n, 1.0 / n),
        attributes={"temperature": temperature},
        kernel="wendland_c2",
        units={"temperature": "K"},
        source="demo:sph_clumps",
        meta={"demo": "sph_clumps", "n": n},
    )


def bubble(n: int = 64_000, radius: float = 0.2, contrast: float = 0.01, seed: int = 0):
    """A spherical gas bubble (phase 1) in liquid (phase 0): jittered lattice of about ``n`` particles."""
    from .fields.sph import SphField

    rng = np.random.default_rng(seed)
    side = max(4, round(n ** (1 / 3)))
    spacing = 1.0 / side
    c = (np.arange(side) + 0.5) * spacing
    pos = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1).reshape(-1, 3)
    pos += rng.uniform(-0.15, 0.15, pos.shape) * spacing
    centre = np.array([0.5, 0.5, 0.35])
    gas = np.linalg.norm(pos - centre, axis=1) < radius
    rho = np.where(gas, contrast, 1.0)
    masses = rho * spacing**3
    return SphField(
        pos,
        np.full(len(pos), 2.0 * spacing),
        masses,
        densities=rho,
        phase=gas.astype(np.int32),
        attributes={"phase": gas.astype(np.float32)},
        kernel="wendland_c2",
        source="demo:bubble",
        meta={"demo": "bubble", "phase_names": {0: "liquid", 1: "gas"}, "phase_transfers": BUBBLE_TRANSFERS},
    )


def voronoi_cloud(n: int = 100_000, clumps: int = 12, background: float = 0.3, seed: int = 0):
    """Voronoi gas cells in a periodic unit box: ``n`` generators clustered like a Lagrangian mesh.

    Generators are drawn with number density n(x) ∝ background + Σ_k w_k N(x; c_k, s_k) (Gaussian clumps),
    and every cell holds the same mass, so the density is that smooth field, ρ(x_i) ≈ n(x_i), and a cell's
    volume is its estimate 1 / (N n(x_i)) (normalised to fill the box; the tessellation's own volumes scatter
    about it, so ∫ρ over the cells is 1 to the nearest-cell error, 3 % at 10⁵ cells). A temperature falls
    into the clumps.
    """
    from .fields.voronoi import VoronoiField

    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.25, 0.75, (clumps, 3))
    scales = np.exp(rng.uniform(np.log(0.01), np.log(0.06), clumps))
    weights = rng.uniform(0.5, 1.5, clumps)
    weights /= weights.sum()
    nb = int(n * background)
    owner = rng.choice(clumps, size=n - nb, p=weights)
    inner = centres[owner] + rng.normal(size=(n - nb, 3)) * scales[owner, None]
    pos = np.concatenate([np.mod(inner, 1.0), rng.uniform(0, 1, (nb, 3))])

    def number_density(x):
        d2 = np.stack([np.sum((x - c) ** 2, axis=1) for c in centres], axis=1)
        gauss = np.exp(-0.5 * d2 / scales**2) / ((2 * np.pi) ** 1.5 * scales**3)
        return background + (1.0 - background) * gauss @ weights

    nd = number_density(pos)
    volumes = 1.0 / nd
    volumes /= volumes.sum()
    density = (1.0 / n) / volumes
    depth = np.min(np.stack([np.linalg.norm(pos - c, axis=1) / a for c, a in zip(centres, scales, strict=True)]), 0)
    return VoronoiField(
        pos,
        volumes,
        {"density": density, "masses": np.full(n, 1.0 / n), "temperature": 1e4 * (1.0 + 100.0 * depth / (1 + depth))},
        units={"temperature": "K"},
        box=1.0,
        boundary="periodic",
        source="demo:voronoi_cloud",
        meta={"demo": "voronoi_cloud", "n": n},
    )


def sheet(n: int = 64, box: float = 100.0, growth: float = 1.0, gamma: float = 0.21, seed: int = 0):
    """Dark matter as a phase-space sheet: a Zel'dovich-approximation box of n³ particles past shell crossing.

    A Gaussian random field δ(k) with a ΛCDM-like spectrum P(k) ∝ k T(k)² (the BBKS transfer function,
    Bardeen et al. 1986, shape parameter Γ = ``gamma`` h/Mpc; ``box`` in Mpc/h) is drawn on the Lagrangian
    grid, smoothed over two cells; particles move by x = q + D ψ(q) with ψ(k) = i k δ(k) / k² (Zel'dovich
    1970), D scaled so that the rms of δ is ``growth`` — past the first shell crossing (at D λ_max = 1), so
    caustics and multi-stream regions form. Unit mean density; positions wrap into the periodic box.
    """
    from .fields.sheet import SheetField

    rng = np.random.default_rng(seed)
    k1 = 2.0 * np.pi * np.fft.fftfreq(n, d=box / n)
    kz = 2.0 * np.pi * np.fft.rfftfreq(n, d=box / n)
    kx, ky, kzz = np.meshgrid(k1, k1, kz, indexing="ij")
    k2 = kx**2 + ky**2 + kzz**2
    k = np.sqrt(k2)
    q = np.maximum(k, 1e-30) / gamma
    transfer = (
        np.log(1 + 2.34 * q)
        / (2.34 * q)
        * (1 + 3.89 * q + (16.1 * q) ** 2 + (5.46 * q) ** 3 + (6.71 * q) ** 4) ** -0.25
    )
    # Smoothed over two grid cells: the lattice resolves the caustics the field makes.
    amplitude = np.sqrt(k * transfer**2) * np.exp(-0.5 * k2 * (2.0 * box / n) ** 2)
    amplitude[0, 0, 0] = 0.0
    delta_k = np.fft.rfftn(rng.normal(size=(n, n, n))) * amplitude
    delta = np.fft.irfftn(delta_k, s=(n, n, n), axes=(0, 1, 2))
    delta_k *= growth / delta.std()
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(k2 > 0, 1.0 / k2, 0.0)
    psi = [np.fft.irfftn(1j * kk * delta_k * inv, s=(n, n, n), axes=(0, 1, 2)) for kk in (kx, ky, kzz)]
    psi = np.stack(psi, axis=-1)
    g = (np.arange(n) + 0.5) * box / n
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1)
    positions = np.mod(grid + psi, box).reshape(-1, 3)
    return SheetField(
        positions,
        particle_mass=box**3 / n**3,
        box=box,
        units={"length": "Mpc/h", "density": "mean density"},
        source="demo:sheet",
        meta={"demo": "sheet", "n": n},
    )


#: The bubble's per-phase transfer functions (values are each phase's own density): a faint blue liquid
#: whose density falling through one half (the bubble's surface, the container's walls) lights up, and an
#: orange gas.
BUBBLE_TRANSFERS = {
    0: {
        "colors": [(0.0, 0.05, 0.15, 0.45), (0.5, 0.3, 0.65, 1.0), (1.0, 0.1, 0.35, 0.8)],
        "opacity": [(0.0, 0.0), (1.0, 0.03)],
        "gaussians": [(0.5, 0.08, 0.5)],
        "scale": "linear",
        "vmin": 0.0,
        "vmax": 1.0,
    },
    1: {
        "colors": [(0.0, 0.6, 0.2, 0.0), (1.0, 1.0, 0.75, 0.3)],
        "opacity": [(0.0, 0.0), (1.0, 0.4)],
        "scale": "linear",
        "vmin": 0.0,
        "vmax": 0.01,
    },
}


class _Options(BaseModel):
    """A demo's options, bounded so that no request can ask for more than this machine class can hold
    (a session or an explorer message is hostile until checked: ``shells`` with ``n = 1e6`` is 10¹⁸ voxels)."""

    model_config = ConfigDict(extra="forbid")
    seed: int = Field(0, ge=0, lt=2**32)


class _GridOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    n: int = Field(128, ge=2, le=1024)


class _MarschnerLobbOptions(_GridOptions):
    f_m: float = Field(6.0, gt=0, le=1000, allow_inf_nan=False)
    alpha: float = Field(0.25, gt=0, le=100, allow_inf_nan=False)


class _ClumpOptions(_Options):
    n: int = Field(100_000, ge=16, le=20_000_000)
    clumps: int = Field(16, ge=0, le=10_000)
    background: float = Field(0.3, ge=0, le=1e6, allow_inf_nan=False)


class _BubbleOptions(_Options):
    n: int = Field(64_000, ge=64, le=20_000_000)
    radius: float = Field(0.2, gt=0, le=1, allow_inf_nan=False)
    contrast: float = Field(0.01, gt=0, le=1e6, allow_inf_nan=False)


class _CloudOptions(_ClumpOptions):
    n: int = Field(100_000, ge=16, le=4_000_000)
    clumps: int = Field(12, ge=0, le=10_000)


class _SheetOptions(_Options):
    n: int = Field(64, ge=2, le=512)
    box: float = Field(100.0, gt=0, le=1e9, allow_inf_nan=False)
    growth: float = Field(1.0, ge=0, le=1e3, allow_inf_nan=False)
    gamma: float = Field(0.21, gt=0, le=1e3, allow_inf_nan=False)


#: Each demo: its builder and the model that validates its options.
DEMOS = {
    "marschner_lobb": (marschner_lobb, _MarschnerLobbOptions),
    "shells": (shells, _GridOptions),
    "sph_clumps": (sph_clumps, _ClumpOptions),
    "bubble": (bubble, _BubbleOptions),
    "voronoi_cloud": (voronoi_cloud, _CloudOptions),
    "sheet": (sheet, _SheetOptions),
}
DEFAULT_DEMO = "shells"


def demo_options(name: str | None, options: dict) -> dict:
    """``options`` of demo ``name`` checked against its bounds: a one-line :class:`InvalidParameterError`
    naming an unknown demo, an unknown option or a value out of range."""
    name = name or DEFAULT_DEMO
    if name not in DEMOS:
        raise InvalidParameterError(f"unknown demo '{name}' (available: {', '.join(DEMOS)})")
    if not isinstance(options, dict):
        raise InvalidParameterError(f"demo '{name}': options must be an object, not {type(options).__name__}")
    try:
        return DEMOS[name][1].model_validate(options).model_dump(exclude_unset=True)
    except ValidationError as e:
        raise InvalidParameterError(f"demo '{name}' option {one_line(e)}") from None


def load_demo(name: str | None = None, **kwargs):
    """The demo field called ``name`` (default :data:`DEFAULT_DEMO`), its options checked first."""
    options = demo_options(name, kwargs)
    return DEMOS[name or DEFAULT_DEMO][0](**options)

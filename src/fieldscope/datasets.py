"""Deterministic built-in demo data, so every command works with no file at all.

Grid demos:

* ``marschner_lobb`` — the Marschner & Lobb (1994) test signal on [−1, 1]³, the classic probe of
  reconstruction filters: ρ = (1 − sin(πz/2) + α(1 + cos(2π f_M cos(πr/2)))) / (2(1 + α)),
  r = √(x² + y²), f_M = 6, α = 0.25.
* ``shells`` — nested spherical shells modulated in angle, a test of depth ordering and opacity.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidParameterError
from .fields.grid import GridField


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


DEMOS = {"marschner_lobb": marschner_lobb, "shells": shells}
DEFAULT_DEMO = "shells"


def load_demo(name: str | None = None, **kwargs):
    """The demo field called ``name`` (default :data:`DEFAULT_DEMO`)."""
    name = name or DEFAULT_DEMO
    if name not in DEMOS:
        raise InvalidParameterError(f"unknown demo '{name}' (available: {', '.join(DEMOS)})")
    return DEMOS[name](**kwargs)

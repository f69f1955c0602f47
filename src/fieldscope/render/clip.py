"""The clip range: render only the part of every ray inside an axis-aligned box.

A data-parallel render gives each rank one box of the domain; each renders the stretch of every ray inside
its box and the partial images are composited front to back (premultiplied *over* for DVR, a sum for
projections, the maximum for MIP). For the composite to equal the whole image, every box must sample a ray
on the same lattice: segments are laid from where the ray enters the **lattice box** (the whole data's
bounds), never from where it enters the clip box, and a segment the clip box cuts keeps its sample and is
shortened to the part inside (α = 1 − e^{−σ·length} of the two parts composite to the whole segment's).

Where what a ray samples depends on what lies in front of it (the stochastic estimator's view probability
p_t = 1 − (1 − T)²), the boxes are drawn one after another front to back instead, each ray's state carried
from box to box (:class:`Carry`): the image is then the one-box image, not only its distribution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Clip:
    """An axis-aligned clip box, and the box that anchors the sample lattice.

    Attributes
    ----------
    lo, hi
        Corners of the clip box (field length units); each ray is rendered only between its entry into and
        its exit from this box.
    lattice_lo, lattice_hi
        Corners of the box whose ray entry anchors the sample lattice (field length units): the bounds of
        the whole data, the same for every box of a decomposition. ``None``: the field's own bounds (as
        drawn without a clip).
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    lattice_lo: tuple[float, float, float] | None = None
    lattice_hi: tuple[float, float, float] | None = None

    def __post_init__(self):
        from ..errors import InvalidParameterError

        for name in ("lo", "hi", "lattice_lo", "lattice_hi"):
            value = getattr(self, name)
            if value is None:
                continue
            a = np.asarray(value, dtype=np.float64)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise InvalidParameterError(f"clip {name} must be three finite numbers (got {value!r})")
            object.__setattr__(self, name, tuple(float(x) for x in a))
        if (self.lattice_lo is None) != (self.lattice_hi is None):
            raise InvalidParameterError("clip: give both lattice corners or neither")
        if not all(lo <= hi for lo, hi in zip(self.lo, self.hi, strict=True)):
            raise InvalidParameterError(f"clip box lo {self.lo} must not exceed hi {self.hi}")


#: Rows of four floats a :class:`Carry` keeps per pixel: the ray's colour and transmittance (premultiplied,
#: front to back), the last field estimate along it (per phase), and (the transmittance at the start of the
#: last chunk of samples drawn, whether the ray has met an estimate yet, that chunk's first sample, 0).
CARRY_LIGHT, CARRY_LAST, CARRY_CHUNK = 0, 1, 2
CARRY_ROWS = 3


@dataclass
class Carry:
    """The state each pixel's ray brings into the clip box from the boxes in front of it, which a renderer
    that takes one (:attr:`fieldscope.render.renderers.base.Renderer.carries`) starts from and replaces with
    the state the ray leaves the box in: boxes drawn front to back, each from the last one's carry, give
    the one-box image (the last box's is the whole image).

    Attributes
    ----------
    state
        ``(pixels, CARRY_ROWS, 4)`` float32, rows :data:`CARRY_LIGHT`, :data:`CARRY_LAST`,
        :data:`CARRY_CHUNK`; pixels in row-major image order.
    """

    state: np.ndarray

    @classmethod
    def fresh(cls, pixels: int) -> Carry:
        """The state of rays with nothing in front of them: no colour, transmittance 1."""
        state = np.zeros((pixels, CARRY_ROWS, 4), np.float32)
        state[:, CARRY_LIGHT, 3] = 1.0
        state[:, CARRY_CHUNK, 0] = 1.0
        state[:, CARRY_CHUNK, 2] = -1.0  # no chunk drawn
        return cls(state)

"""The clip range: render only the part of every ray inside an axis-aligned box.

A data-parallel render gives each rank one box of the domain; each renders the stretch of every ray inside
its box and the partial images are composited front to back (premultiplied *over* for DVR, a sum for
projections, the maximum for MIP). For the composite to equal the whole image, every box must sample a ray
on the same lattice: segments are laid from where the ray enters the **lattice box** (the whole data's
bounds), never from where it enters the clip box, and a segment the clip box cuts keeps its sample and is
shortened to the part inside (α = 1 − e^{−σ·length} of the two parts composite to the whole segment's).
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

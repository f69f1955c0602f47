"""The interface every field kind implements (grid, SPH, Voronoi, phase-space tetrahedra)."""

from __future__ import annotations

import numpy as np


class Field:
    """A scalar field with bounds, a value distribution and a device-side sampler.

    Subclasses set ``kind``, ``name``, ``units`` and ``bounds`` and implement :meth:`sample_values`
    (the values whose distribution defines the default transfer-function range), and the device
    plumbing used by their integrators.
    """

    kind: str = "field"
    name: str = "value"
    units: str = ""
    #: ``(2, 3)`` array: lower and upper corner in field length units.
    bounds: np.ndarray

    def select(self, field: str | None):
        """Choose the field to draw; a single-field kind accepts its own name and common aliases."""
        from ..errors import FieldNotFoundError

        if field is not None and field.lower() not in (self.name.lower(), "value", "density", "intensity"):
            raise FieldNotFoundError(f"{self.source or self.kind}: no field '{field}' (it holds '{self.name}')")
        return self

    def view_bounds(self) -> np.ndarray:
        """The box an automatic camera frames (the bounds, unless a kind knows better)."""
        return self.bounds

    def sample_values(self) -> np.ndarray:
        """Representative values (all of them, or a deterministic subset) as a flat array."""
        raise NotImplementedError

    def sample_positions(self) -> np.ndarray | None:
        """Positions ``(n, 3)`` of :meth:`sample_values` in field units, where a kind knows them."""
        return None

    def value_range(self) -> tuple[float, float]:
        v = self.sample_values()
        return float(np.min(v)), float(np.max(v))

    def percentiles(self, qs=(1.0, 99.0), positive: bool = False) -> tuple[float, ...]:
        """Percentiles of the value distribution (of the positive values only if ``positive``); remembered,
        since every render resolves its transfer function's range from them."""
        cache = self.__dict__.setdefault("_percentiles", {})
        key = (self.name, tuple(qs), positive)
        if key not in cache:
            v = self.sample_values()
            if positive:
                v = v[v > 0]
            cache[key] = tuple(1.0 for _ in qs) if v.size == 0 else tuple(float(x) for x in np.percentile(v, qs))
        return cache[key]

    def histogram(self, bins: int = 64, log: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Counts and bin edges of the values (log10 of the positive values if ``log``)."""
        v = self.sample_values()
        if log:
            v = np.log10(v[v > 0])
        return np.histogram(v, bins=bins)

    def default_scale(self) -> str | None:
        """The transfer function's value axis when the scene leaves it open (``None``: from the percentiles)."""
        return None

    def default_unit_distance(self) -> float:
        """Length over which TF opacity 1 gives optical depth 1 (field units)."""
        return float(np.linalg.norm(self.bounds[1] - self.bounds[0])) / 64.0

    def default_step(self) -> float:
        """Ray-marching step for quality rendering (field units)."""
        return float(np.linalg.norm(self.bounds[1] - self.bounds[0])) / 512.0

    def device_bytes(self) -> int:
        """Estimate of the device memory the field's upload needs (bytes)."""
        return 0

    def describe(self) -> dict:
        """What ``fieldscope info`` prints."""
        lo, hi = self.value_range()
        return {
            "kind": self.kind,
            "field": self.name,
            "units": self.units,
            "bounds": [list(map(float, self.bounds[0])), list(map(float, self.bounds[1]))],
            "range": [lo, hi],
        }

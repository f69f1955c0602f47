"""The interface every field kind implements (grid, SPH, Voronoi, phase-space sheet), and the sampler registry.

A field is host data plus a **device struct** (a ``@wp.struct``) that device code reads. Shaped after
warp.fem's ``FieldLike``, every kind answers the same questions: its bounds, its value range and histogram
(:class:`Field`), and :meth:`Field.device_arg`, the struct an integrator passes to its kernel, built for a
:class:`DeviceRequest` (what that integrator needs of it).

How an integrator plugs a kind's sampler in
-------------------------------------------
Each kind registers its device functions in :data:`SAMPLERS` under a *sampler key* ``(kind, variant)``
(the variant: the grid's interpolation, the SPH kernel, the Voronoi reconstruction)::

    SAMPLERS[("sph", "cubic")] == (SphData, sample_sph, sph_bounds)
    #         struct type   sample(data, p: vec3) -> float   bounds(data) -> (lo: vec3, hi: vec3)

An integrator is a kernel factory (:func:`fieldscope.device.kernel_factory`) over sampler keys: it looks
the triple up and closes its kernel over the two ``@wp.func`` s, so one kernel source serves every kind and
device, and AOT compilation enumerates the variants from this registry::

    @kernel_factory(variants=lambda: [(key,) for key in SAMPLERS])
    def my_kernel(key):
        data_type, sample, bounds = SAMPLERS[key]

        @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
        def k(offset: int, data: data_type, points: wp.array(dtype=wp.vec3), out: wp.array(dtype=float)):
            i = wp.tid() + offset
            out[i] = sample(data, points[i])

        return k

On the host it launches ``my_kernel(field.sampler_key(request))`` with ``field.device_arg(device, request)``
(:func:`fieldscope.fields.points.sample_points` is exactly this). Integrators that walk a kind's own
structure (the grid's macrocells, the Voronoi cell walk, the sheet's tetrahedra) import that kind's struct
and ``@wp.func`` s directly and take the same :meth:`Field.device_arg`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import progress

#: ``(kind, variant) -> (device struct type, sampler @wp.func, bounds @wp.func)``; filled by each kind's module
#: through :func:`register_samplers` when :mod:`fieldscope.fields` is imported.
SAMPLERS: dict[tuple[str, str], tuple] = {}


def register_samplers(kind: str, entries: dict) -> None:
    """Add a kind's ``variant -> (struct, sampler, bounds)`` entries to :data:`SAMPLERS`."""
    SAMPLERS.update({(kind, variant): entry for variant, entry in entries.items()})


@dataclass(frozen=True)
class DeviceRequest:
    """What an integrator asks of a field's device struct and sampler; each kind reads the parts it has.

    Parameters
    ----------
    interpolation
        Grid: the sampler variant, ``trilinear`` or ``nearest``.
    transfer
        Grid: a :class:`~fieldscope.render.transfer.TransferFunction` under which bricks that it makes fully
        transparent are flagged empty, for empty-space skipping (Levoy 1990); ``None`` flags none.
    shepard
        SPH: divide the interpolant by Σ_j (m_j / ρ_j) W (Shepard normalisation).
    linear
        Voronoi: the limited least-squares gradients of the linear reconstruction (Springel 2010, §3.1);
        ``False`` draws the nearest cell's value.
    """

    interpolation: str = "trilinear"
    transfer: object | None = None
    shepard: bool = False
    linear: bool = False


class Field:
    """A scalar field with bounds, a value distribution and a device-side sampler.

    Subclasses set ``kind``, ``name``, ``units`` and ``bounds`` and implement :meth:`sample_values`
    (the values whose distribution defines the default transfer-function range), :meth:`device_arg` and,
    where the kind has a point sampler, :meth:`sampler_key`.
    """

    kind: str = "field"
    name: str = "value"
    units: str = ""
    #: ``(2, 3)`` array: lower and upper corner in field length units.
    bounds: np.ndarray
    #: ``(2, 3)`` box an automatic camera frames instead of the kind's own choice (the region a region read
    #: asked for), or ``None``.
    framing: np.ndarray | None = None

    def select(self, field: str | None):
        """Choose the field to draw; a single-field kind accepts its own name and common aliases."""
        from ..errors import FieldNotFoundError

        if field is not None and field.lower() not in (self.name.lower(), "value", "density", "intensity"):
            raise FieldNotFoundError(f"{self.source or self.kind}: no field '{field}' (it holds '{self.name}')")
        return self

    def view_bounds(self) -> np.ndarray:
        """The box an automatic camera frames (:attr:`framing`, else the bounds, unless a kind knows better)."""
        return self.bounds if self.framing is None else self.framing

    def fill_bounds(self) -> np.ndarray:
        """The box an automatic orthographic view along a world axis fits to its image (a periodic box,
        where a kind fills one; else :meth:`view_bounds`), in field length units."""
        return self.view_bounds()

    def sample_values(self) -> np.ndarray:
        """Representative values (all of them, or a deterministic subset) as a flat array."""
        raise NotImplementedError

    def prepared(self, stage: str, key, build):
        """What ``build()`` returns, built once per ``key`` and kept on the field; the seconds each build took
        add up under ``stage`` in :attr:`preparation`, and each build runs as that
        :func:`~fieldscope.progress.stage` (a bar in the CLI, a status line in the explorer).

        Per-field preparation (device uploads, projection inputs, cell tables, neighbour grids) goes through
        here, so a render reports what it prepared by name (``--json`` ``prepare``) and a second render of the
        same field pays none of it.
        """
        import time

        cache = self.__dict__.setdefault("_prepared", {})
        if key not in cache:
            t0 = time.perf_counter()
            with progress.stage(stage):
                cache[key] = build()
            seconds = self.preparation.get(stage, 0.0) + time.perf_counter() - t0
            self.preparation[stage] = seconds
        return cache[key]

    def forget(self, predicate) -> None:
        """Drop the prepared entries whose key ``predicate(key)`` accepts (to bound what a field keeps)."""
        cache = self.__dict__.get("_prepared", {})
        for key in [k for k in cache if predicate(k)]:
            del cache[key]

    @property
    def preparation(self) -> dict[str, float]:
        """Seconds of per-field preparation so far, by stage (see :meth:`prepared`)."""
        return self.__dict__.setdefault("_preparation", {})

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

    def sampler_key(self, request: DeviceRequest | None = None) -> tuple[str, str]:
        """The :data:`SAMPLERS` entry that samples this field for ``request`` (``None``: the defaults)."""
        raise NotImplementedError(f"{self.kind} fields have no point sampler")

    def device_arg(self, device: str, request: DeviceRequest | None = None):
        """The device struct of the selected field on ``device`` for ``request`` (``None``: the defaults)."""
        raise NotImplementedError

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

"""SPH particles: positions, support radii, masses, densities, attributes and phases.

The interpolated field is A(x) = Σ_j (m_j / ρ_j) A_j W(|x − x_j|, H_j) (Monaghan 1992), density itself
Σ_j m_j W; Shepard normalisation divides by Σ_j (m_j / ρ_j) W. Smoothing lengths are stored as the
kernel's **support radius** H: readers convert each code's h with its convention
(:mod:`fieldscope.sph.kernels`).

This module holds the field kind: the particles, the fields they carry, their device struct and sampler.
What other parts make of particles lives beside those parts: the checks of the arrays
(:mod:`.particle_checks`), the field-name aliases (:mod:`.aliases`), the stochastic renderer's cell tables
(:mod:`fieldscope.sph.cellgrid`), the projection's inputs
(:mod:`fieldscope.render.integrators.sph_projection_inputs`), the phases' default transfer functions
(:mod:`fieldscope.render.transfer`) and the particles as Voronoi cells or a phase-space sheet
(:mod:`.convert`).
"""

from __future__ import annotations

import functools

import numpy as np
import warp as wp

from ..errors import DataError, FieldNotFoundError
from ..sph.cellgrid import ParticleGrid
from ..sph.kernels import DEVICE_KERNELS, check_kernel
from ..sph.smoothing import usable_support
from .aliases import canonical
from .base import DeviceRequest, Field, register_samplers
from .particle_checks import checked_attributes, checked_particles
from .tetra import lagrangian_order

#: Particles taken at a time by host passes over all of them (bounds their float64 temporaries).
CHUNK = 1 << 20

#: Particles whose summation densities stand for all when a file has no densities: the transfer function's
#: range and the histogram come from them (the 1st–99th percentiles of 10⁵ values are within about 0.1 % in
#: rank of the whole set's), not from a summation at every particle.
DENSITY_SAMPLE = 100_000

#: The default ray step in median supports (:meth:`SphField.default_step`).
STEP_PER_SUPPORT = 0.25


def _support_bounds(positions: np.ndarray, support: np.ndarray) -> np.ndarray:
    """``(2, 3)`` float64 corners of the box holding every particle's support (a piece at a time; the
    positions' box where there are no supports)."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for a in range(0, len(positions), CHUNK):
        h = 0.0 if support is None else support[a : a + CHUNK]
        for k in range(3):  # a column at a time, through one temporary: 3× faster than (n, 3) arrays
            x = positions[a : a + CHUNK, k]
            t = x - h
            lo[k] = min(lo[k], t.min())
            np.add(x, h, out=t)
            hi[k] = max(hi[k], t.max())
    return np.stack([lo, hi])


def density_sample_rows(n: int) -> np.ndarray:
    """The particles (rows, sorted) of ``n`` whose summed densities stand for all in the colour range:
    :data:`DENSITY_SAMPLE` of them, drawn without replacement by a fixed seed."""
    return np.sort(np.random.default_rng(0).choice(n, DENSITY_SAMPLE, replace=False))


@wp.struct
class SphData:
    """Device-side particles, sorted by support level (:mod:`fieldscope.sph.cellgrid`)."""

    x: wp.array(dtype=wp.vec3)
    inv_h: wp.array(dtype=wp.float32)  # 1 / H
    a: wp.array(dtype=wp.float32)  # m_j A_j / ρ_j (m_j for density)
    w: wp.array(dtype=wp.float32)  # m_j / ρ_j, the Shepard weights
    grids: wp.array(dtype=wp.uint64)
    offsets: wp.array(dtype=wp.int32)
    radii: wp.array(dtype=wp.float32)
    levels: int
    shepard: int
    lo: wp.vec3
    hi: wp.vec3
    occupancy: wp.array(dtype=wp.uint8)  # per level, [z, y, x] (:mod:`fieldscope.sph.cellgrid`)
    occupancy_lo: wp.vec3
    occupancy_inv_cell: float
    occupancy_dims: wp.vec3i


@wp.func
def sph_bounds(s: SphData):
    return s.lo, s.hi


@functools.cache
def make_sampler(kernel: str):
    """The device sampler A(x) = Σ_j a_j W(|x − x_j|, H_j) (÷ Σ_j w_j W with Shepard) for ``kernel``."""
    w_kernel = DEVICE_KERNELS[kernel]

    @wp.func
    def sample_sph(s: SphData, p: wp.vec3) -> float:
        acc = float(0.0)
        norm = float(0.0)
        for level in range(s.levels):
            query = wp.hash_grid_query(s.grids[level], p, s.radii[level])
            i = int(0)
            while wp.hash_grid_query_next(query, i):
                j = i + s.offsets[level]
                ih = s.inv_h[j]
                q = wp.length(p - s.x[j]) * ih
                if q < 1.0:
                    wk = w_kernel(q) * ih * ih * ih
                    acc = acc + s.a[j] * wk
                    norm = norm + s.w[j] * wk
        if s.shepard != 0 and norm > 0.0:
            acc = acc / norm
        return acc

    return sample_sph


register_samplers("sph", {k: (SphData, make_sampler(k), sph_bounds) for k in DEVICE_KERNELS})


class PhaseValues(Field):
    """The values of one phase's particles, as a field whose distribution sets that phase's transfer
    function range."""

    def __init__(self, values: np.ndarray, unit_distance: float):
        self.values = np.asarray(values, dtype=np.float64)
        self.unit_distance = unit_distance

    def sample_values(self) -> np.ndarray:
        return self.values

    def default_unit_distance(self) -> float:
        return self.unit_distance


class SphField(Field):
    """A set of SPH particles and the field to draw from them.

    The field at x is the SPH interpolant ``A(x) = Σ_j (m_j / ρ_j) A_j W(|x − x_j|, H_j)`` (Monaghan 1992,
    ARA&A 30, 543); density without densities in the file is the summation ``Σ_j m_j W(|x − x_j|, H_j)``.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Particle positions in the file's length units.
    support : array_like, shape (N,), optional
        Kernel support radii H in the file's length units, already converted from the file's smoothing
        length h; ``None`` (or placeholders enclosing no neighbour) = from the nearest neighbours
        (:mod:`fieldscope.sph.smoothing`).
    masses : array_like, shape (N,)
        Particle masses in the file's mass units.
    attributes : dict of str to array_like, optional
        Per-particle arrays by name, in their own units: (N,) scalars or (N, k) vectors (drawn as their
        magnitude).
    densities : array_like, shape (N,), optional
        SPH densities (mass / length³ in the file's units), or ``None`` when the file has none (computed by
        summation when needed).
    phase : array_like of int, shape (N,), optional
        Material / phase ids.
    kernel : str
        Kernel name (:data:`fieldscope.sph.kernels.KERNELS`).
    field : str
        Name of the field to draw (an attribute, ``density``, ``masses`` or ``smoothing_length``).
    units : dict of str to str, optional
        Units by field name (strings such as ``"1e10 Msun / kpc**3"``); ``self.units`` is then the unit
        of the selected field, as for every field kind.
    length_units : str
        Units of positions and supports (``""`` when unknown).
    box : float or array_like of 3 float, optional
        Periodic box size in the file's length units.
    part : str
        Particle type (``gas``, ``dm``, ``stars``, or a PySPH array name), for messages and ``describe``.
    source : str, optional
        The file the particles came from, for messages.
    meta : dict, optional
        What the reader knows besides (format, cosmology, ``lagrangian`` ID order, ...).
    ids : array_like of int, shape (N,), optional
        Particle IDs, where the file has them: they place dark matter on its Lagrangian grid.
    datasets : dict of str to str, optional
        The file's names of the arrays by role (``positions``, ``support``, ``masses``, ``densities``,
        ``ids``, ``phase``), for the messages of :mod:`fieldscope.fields.particle_checks`.
    check_support : bool
        Test the supports for placeholders (:func:`fieldscope.sph.smoothing.usable_support`); off for one
        rank's share of a snapshot, whose neighbours are partly elsewhere: a share of particles without
        supports then has none (``support`` stays ``None``; its bounds are its positions'), as the dark
        matter a phase-space sheet is made of (:mod:`fieldscope.distributed.sheets`).
    derived : dict of str to str, optional
        How the reader computed the fields the file does not store, by field name (e.g. Phantom's
        ``{"density": "ρ = m (hfact/h)³ (Phantom)"}``), for :meth:`describe` and ``fieldscope info``.

    Raises
    ------
    fieldscope.errors.DataError
        The arrays disagree in length or hold non-finite or non-positive values where they cannot.
    fieldscope.errors.FieldNotFoundError
        ``field`` is not among :meth:`field_names`.
    fieldscope.errors.InvalidParameterError
        ``kernel`` is unknown.
    """

    kind = "sph"

    def __init__(
        self,
        positions,
        support,
        masses,
        attributes=None,
        densities=None,
        phase=None,
        kernel="cubic",
        field="density",
        units=None,
        length_units="",
        box=None,
        part="gas",
        source=None,
        meta=None,
        ids=None,
        datasets=None,
        check_support=True,
        derived=None,
    ):
        positions, support, masses, densities, phase, ids = checked_particles(
            positions, support, masses, densities, phase, ids, source, part, datasets
        )
        n = len(positions)
        meta = dict(meta or {})
        attributes = dict(attributes or {})
        file_support = support
        # A share of a snapshot read by one of several ranks is not judged alone (its neighbours are elsewhere).
        if check_support:
            support, note = usable_support(positions, support)
        else:
            support, note = (None if support is None else np.asarray(support, np.float64)), None
        if note:
            meta["smoothing"] = note
            if file_support is not None:
                attributes["file_support"] = np.asarray(file_support)
        self.positions = positions
        self.support = support
        self.masses = masses
        self.densities = densities
        self.phase = phase
        self.attributes = checked_attributes(attributes, n, source)
        self.kernel = check_kernel(kernel)
        self.field_units = {canonical(k): v for k, v in (units or {}).items()}
        self.length_units = length_units
        self.box = None if box is None else np.broadcast_to(np.asarray(box, dtype=np.float64), (3,)).copy()
        self.part = part
        self.source = source
        self.meta = meta
        self.ids = ids
        self.derived = {canonical(k): v for k, v in (derived or {}).items()}
        self.bounds = _support_bounds(positions, support)
        self.select(field)

    # ------------------------------------------------------------------ fields
    def field_names(self) -> list[str]:
        """Every field this set can draw.

        Returns
        -------
        list of str
            Sorted names: ``density``, ``masses``, ``smoothing_length`` and the attributes (the file's
            fields under their canonical names, and derived ones such as ``temperature``).
        """
        names = {"density", "masses", "smoothing_length", *self.attributes}
        return sorted(names)

    def select(self, field: str | None) -> SphField:
        """Choose the field to draw.

        Parameters
        ----------
        field : str or None
            A name of :meth:`field_names` or a common alias, case-insensitive; ``None`` = density.

        Returns
        -------
        SphField
            This set, with ``name`` and ``units`` those of the field.

        Raises
        ------
        fieldscope.errors.FieldNotFoundError
            No such field.
        """
        name = canonical(field or "density")
        if name not in self.field_names():
            have = ", ".join(self.field_names())
            raise FieldNotFoundError(
                f"{self.source or 'particles'}: no field '{field}' for {self.part} (fields: {have})"
            )
        self.name = name
        self.units = self.field_units.get(name, "")
        return self

    def particle_values(self, name: str | None = None) -> np.ndarray | None:
        """Per-particle values of a field.

        Parameters
        ----------
        name : str, optional
            A name of :meth:`field_names`; ``None`` = the selected field.

        Returns
        -------
        numpy.ndarray or None
            (N,) values in the field's units (vectors as their magnitude; ``smoothing_length`` is the
            support H in length units); ``None`` for density without densities in the file (it is then
            computed by SPH summation, :meth:`summed_densities`).
        """
        name = canonical(name or self.name)
        if name == "density":
            return self.densities
        if name == "masses":
            return self.masses
        if name == "smoothing_length":
            return self.support
        v = self.attributes[name]
        return np.linalg.norm(v, axis=1) if v.ndim == 2 else v

    def sample_values(self) -> np.ndarray:
        """The selected field's values at every particle; for a density the file does not hold, the
        summation at a deterministic sample of :data:`DENSITY_SAMPLE` particles (:meth:`sample_index`), so a
        transfer function's range and histogram cost the same at 10⁶ particles as at 10¹⁰."""
        v = self.particle_values()
        if v is None:  # density from summation, on the device rendering (never another one)
            from .. import device as devices

            return self.sampled_densities(devices.render_device())
        return np.asarray(v, dtype=np.float64)

    def sample_index(self) -> slice | np.ndarray:
        """The particles :meth:`sample_values` stands for: all (a slice), or :data:`DENSITY_SAMPLE` of them
        drawn without replacement by a fixed seed when their densities are summed."""
        n = len(self.positions)
        if self.particle_values() is not None or n <= DENSITY_SAMPLE:
            return slice(None)
        if "_sample_index" not in self.__dict__:
            self._sample_index = density_sample_rows(n)
        return self._sample_index

    def sampled_densities(self, device: str) -> np.ndarray:
        """Summation densities at the particles of :meth:`sample_index` (all of them when already summed)."""
        index = self.sample_index()
        if isinstance(index, slice) or "_summed" in self.__dict__:
            return self.summed_densities(device)[index]

        build = functools.partial(self.summed_densities_at, self.positions[index], device)
        return self.prepared("density sample", ("density sample", device), build)

    def summed_densities_at(self, points: np.ndarray, device: str) -> np.ndarray:
        """The SPH summation ``Σ_j m_j W(|x − x_j|, H_j)`` at ``points`` ((N, 3), field length units) as
        float64, in mass / length³ of the file's units."""
        from .points import sample_points

        return sample_points(("sph", self.kernel), self._mass_struct(device), points, device)

    def particle_field(self, device: str) -> np.ndarray:
        """The selected field's value at every particle, as stored (a density the file lacks: the summation)."""
        v = self.particle_values()
        return self.summed_densities(device) if v is None else np.asarray(v)

    def sample_positions(self) -> np.ndarray:
        return self.positions[self.sample_index()]

    def view_bounds(self) -> np.ndarray:
        """The central 98 % of the particles on each axis, so a few outliers with large supports (halo
        or background particles) do not shrink the object of interest to a dot; the region read, for a region
        read (:attr:`framing`)."""
        if self.framing is not None:
            return self.framing

        def build():
            # A column at a time: the partition copies one column, not every position.
            lo, hi = np.array([np.percentile(self.positions[:, k], [1.0, 99.0]) for k in range(3)]).T
            pad = self.median_support()
            return np.stack([lo - pad, hi + pad]).astype(np.float64)

        return self.prepared("field statistics", ("view bounds",), build)

    def median_support(self) -> float:
        """The median support radius H (computed once: every render's defaults ask for it)."""
        return self.prepared("field statistics", ("median support",), lambda: float(np.median(self.support)))

    def fill_bounds(self) -> np.ndarray:
        """The periodic box ``[0, box]`` of particles that fill one (:attr:`periodic`), else the view
        bounds: a box's image is the box face, edge to edge, as in yt and swiftsimio."""
        return np.stack([np.zeros(3), self.box]) if self.periodic else self.view_bounds()

    def default_unit_distance(self) -> float:
        return self.median_support()

    def default_step(self) -> float:
        """A quarter of the median support: finer structure (dense cores) is resolved by jittered frames
        or the ``exact`` preset, without paying the smallest particles' step everywhere."""
        return STEP_PER_SUPPORT * self.median_support()

    # ------------------------------------------------------------------ device
    def sampler_key(self, request: DeviceRequest | None = None) -> tuple[str, str]:
        """The :data:`fieldscope.fields.SAMPLERS` entry drawing this field (its kernel)."""
        return ("sph", self.kernel)

    def device_bytes(self) -> int:
        return len(self.positions) * 48

    @property
    def periodic(self) -> bool:
        """Whether the particles fill a periodic box: a box size is known and every position lies in
        [0, box]. Files that carry a BoxSize but store a recentred cut-out (coordinates around 0) are not
        wrapped."""
        if self.box is None:
            return False

        def inside() -> bool:
            return bool(np.all(self.positions >= 0.0) and np.all(self.positions <= self.box))

        return self.prepared("field statistics", ("periodic",), inside)

    def spatial_order(self) -> np.ndarray:
        """Particle indices along a 3-D Morton curve (10 bits per axis; computed once): scatters that walk
        particles in this order touch the same cache lines in turn."""
        if "_morton" not in self.__dict__:
            lo, hi = self.bounds
            q = ((self.positions - lo) / np.maximum(hi - lo, 1e-30) * 1023).astype(np.uint64)
            code = np.zeros(len(q), dtype=np.uint64)
            for bit in range(10):
                for axis in range(3):
                    code |= ((q[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
            self.__dict__["_morton"] = np.argsort(code, kind="stable")
        return self.__dict__["_morton"]

    def particle_grid(self, device: str) -> ParticleGrid:
        """The neighbour-search hierarchy on ``device`` (built once)."""
        from .. import device as devices

        devices.init()
        return self.prepared(
            "neighbour grid", ("neighbour grid", device), lambda: ParticleGrid(self.positions, self.support, device)
        )

    def device_arg(self, device: str, request: DeviceRequest | None = None) -> SphData:
        """The device struct of the selected field; ``request.shepard`` normalises the interpolant.

        The interpolation weights m_j / ρ_j use :meth:`weight_densities`. Density without file densities is
        the summation Σ m_j W itself; with them it is their interpolant, which is the same thing when the
        file's supports are used and keeps the file's values when the supports were recomputed.
        """
        request = request or DeviceRequest()
        pg = self.particle_grid(device)
        a, w = self.interpolation_weights(device)
        return self._sph_struct(pg, a[pg.order], w[pg.order], request.shepard, device)

    def interpolation_weights(self, device: str, index=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """(a_j, w_j) = (m_j A_j / ρ_j, m_j / ρ_j) of the particles ``index`` (default all), in that order
        (a_j = m_j for summed density); in float64 a piece at a time, so a caller that takes them in chunks
        holds no float64 copy of every particle."""
        m = self.masses[index]
        rho = np.asarray(self.weight_densities(device)[index], dtype=np.float64)
        if self.name == "density" and not self._file_densities_valid():
            return m, m / rho
        return m * np.asarray(self.particle_values()[index], dtype=np.float64) / rho, m / rho

    # ------------------------------------------------------------------ phases
    def phase_ids(self) -> list[int]:
        """The distinct phase ids.

        Returns
        -------
        list of int
            Sorted; ``[0]`` without phases.
        """
        if "_phase_ids" not in self.__dict__:
            self._phase_ids = [0] if self.phase is None else sorted(int(p) for p in np.unique(self.phase))
        return list(self._phase_ids)

    def phase_index(self) -> np.ndarray:
        """Each particle's position in :meth:`phase_ids` (int32)."""
        if "_phase_index" not in self.__dict__:
            if self.phase is None:
                self._phase_index = np.zeros(len(self.positions), dtype=np.int32)
            else:
                self._phase_index = np.searchsorted(np.asarray(self.phase_ids()), self.phase).astype(np.int32)
        return self._phase_index

    def phase_values(self, k: int) -> PhaseValues:
        """The selected field's values on the particles of one phase, for its transfer function.

        Parameters
        ----------
        k : int
            Position of the phase in :meth:`phase_ids`.

        Returns
        -------
        PhaseValues
            A field whose values (in the field's units) resolve a transfer function's range.
        """
        index = self.phase_index()[self.sample_index()]
        return PhaseValues(self.sample_values()[index == k], self.default_unit_distance())

    def _sph_struct(self, pg: ParticleGrid, a: np.ndarray, w: np.ndarray, shepard: bool, device: str) -> SphData:
        """SphData over ``pg`` with level-ordered per-particle values ``a`` and weights ``w``."""
        s = SphData()
        s.x = pg.points
        s.inv_h = wp.array((1.0 / self.support[pg.order]).astype(np.float32), dtype=wp.float32, device=device)
        s.a = wp.array(a.astype(np.float32), dtype=wp.float32, device=device)
        s.w = wp.array(w.astype(np.float32), dtype=wp.float32, device=device)
        s.grids, s.offsets, s.radii, s.levels = pg.ids, pg.offsets, pg.radii, pg.levels
        s.shepard = 1 if shepard else 0
        s.lo = wp.vec3(*self.bounds[0])
        s.hi = wp.vec3(*self.bounds[1])
        s.occupancy = pg.occupancy
        s.occupancy_lo = wp.vec3(*pg.occupancy_lo)
        s.occupancy_inv_cell = 1.0 / pg.occupancy_cell
        s.occupancy_dims = wp.vec3i(*map(int, pg.occupancy_dims))
        return s

    def _file_densities_valid(self) -> bool:
        return self.densities is not None and bool(np.all(self.densities > 0))

    def weight_densities(self, device: str) -> np.ndarray:
        """ρ_j in the weights m_j / ρ_j: the file's densities when they belong to the supports in use,
        else the summation with the supports in use (self-consistent)."""
        if self._file_densities_valid() and "smoothing" not in self.meta:
            return self.densities  # as stored: callers widen the pieces they use
        return self.summed_densities(device)

    def summed_densities(self, device: str) -> np.ndarray:
        """SPH summation densities ``ρ_i = Σ_j m_j W(|x_i − x_j|, H_j)``, computed once.

        Parameters
        ----------
        device : str
            Warp device to compute on, ``cpu`` or ``cuda:N``.

        Returns
        -------
        numpy.ndarray
            (N,) densities with the supports in use, in mass / length³ of the file's units.
        """
        if "_summed" not in self.__dict__:
            from .points import sample_points

            self._summed = self.prepared(
                "density summation",
                ("density summation", device),
                lambda: sample_points(("sph", self.kernel), self._mass_struct(device), self.positions, device),
            )
        return self._summed

    def _mass_struct(self, device: str) -> SphData:
        """Device struct whose field is density Σ_j m_j W (needs no densities: it computes them)."""
        pg = self.particle_grid(device)
        m = self.masses[pg.order]
        return self._sph_struct(pg, m, m, False, device)

    def describe(self) -> dict:
        fields = {}
        for name in self.field_names():
            v = self.particle_values(name)
            fields[name] = {
                "units": self.field_units.get(name, ""),
                "range": None if v is None else [float(np.min(v)), float(np.max(v))],
                **({"derived": self.derived[name]} if name in self.derived else {}),
                **({"derived": "SPH summation"} if v is None else {}),
            }
        return {
            "kind": "sph",
            "part": self.part,
            "count": len(self.positions),
            "kernel": self.kernel,
            "fields": fields,
            "bounds": [list(map(float, self.bounds[0])), list(map(float, self.bounds[1]))],
            "length_units": self.length_units,
            "box": None if self.box is None else [float(x) for x in self.box],
            "periodic": self.periodic,
            "phases": None if self.phase is None else sorted(int(p) for p in np.unique(self.phase)),
            **({"lattice": self._lattice()} if self.ids is not None and self.part == "dm" else {}),
            **self.meta,
        }

    def _lattice(self) -> str:
        """Whether the IDs put these particles on a Lagrangian lattice (what ``fieldscope info`` and the
        explorer's info say; sorted once)."""
        if "_lattice_note" not in self.__dict__:
            try:
                lagrangian_order(self.ids, self.meta.get("lagrangian", "ijk"))
                n = round(len(self.ids) ** (1.0 / 3.0))
                self._lattice_note = f"{n}³ by particle ID: --renderer psea draws the phase-space sheet"
            except DataError:
                self._lattice_note = "none (the IDs do not form an N³ initial grid)"
        return self._lattice_note

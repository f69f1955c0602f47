"""Dark matter as a phase-space sheet (Abel, Hahn & Kaehler 2012): the field kind over the tetrahedra of
:mod:`.tetra`.

A :class:`SheetField` holds the particles in Lagrangian grid order and answers density (the sum over the
tetrahedra containing a point, each of a sixth of a particle's mass) and ``streams`` (their count). Its
device struct is :class:`~fieldscope.fields.tetra.SheetData`, drawn by
:mod:`fieldscope.render.integrators.psea`; dark-matter particles become a sheet through :mod:`.convert`.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .. import device as devices
from ..errors import DataError
from .base import DeviceRequest, Field
from .tetra import CORNERS, MAX_CONTRAST, SPLIT, SheetData


class SheetField(Field):
    """Dark matter as a phase-space sheet (Abel, Hahn & Kaehler 2012, MNRAS 427, 61).

    The particles are the vertices of their initial Lagrangian grid, six tetrahedra per cube; the density
    at a point is the sum of ``ρ = m / (6 |V|)`` over the tetrahedra containing it (clamped at caustics), the
    ``streams`` field their count.

    Parameters
    ----------
    positions : array_like, shape (n³, 3)
        Particle positions in field length units, in Lagrangian grid order (x slowest,
        ``id − 1 = (i n + j) n + k``).
    particle_mass : float
        Mass of one particle (> 0, in the file's mass units); each tetrahedron carries a sixth of it.
    box : float, optional
        Periodic box side in field length units, the box at [0, box]; ``None`` for an open lattice (n − 1
        cubes per side).
    units : dict of str to str, optional
        ``length`` and ``density`` units.
    source : str, optional
        The file the particles came from, for messages.
    meta : dict, optional
        What the reader knows besides (shown by :meth:`describe`).

    Raises
    ------
    fieldscope.errors.DataError
        The positions are not n³ × 3 (n ≥ 2) or not finite, or the mass is not positive.
    """

    kind = "sheet"

    def __init__(self, positions, particle_mass: float, box: float | None = None, units: dict | None = None,
                 source: str | None = None, meta: dict | None = None):  # fmt: skip
        positions = np.asarray(positions, dtype=np.float64)
        n = round(len(positions) ** (1.0 / 3.0))
        if n < 2 or n**3 != len(positions) or positions.ndim != 2 or positions.shape[1] != 3:
            raise DataError(f"a phase-space sheet needs n³ particles on a Lagrangian grid (got {len(positions)})")
        if not np.all(np.isfinite(positions)):
            raise DataError("dark-matter positions are not all finite")
        if not particle_mass > 0:
            raise DataError(f"particle mass must be positive (got {particle_mass})")
        self.positions, self.n, self.box = positions, n, None if box is None else float(box)
        self.particle_mass = float(particle_mass)
        self.field_units = dict(units or {})
        self.length_units = self.field_units.get("length", "")
        self.name, self.units = "density", self.field_units.get("density", "")
        self.source, self.meta = source, dict(meta or {})
        cubes = n if self.box is not None else n - 1
        self.tet_count = 6 * cubes**3
        spacing = (self.box / n) if self.box is not None else float(np.ptp(positions, axis=0).max()) / (n - 1)
        self.mean_density = self.particle_mass / spacing**3
        if self.box is not None:
            self.bounds = np.array([[0.0] * 3, [self.box] * 3])
        else:
            self.bounds = np.stack([positions.min(axis=0), positions.max(axis=0)])
        self._device: dict = {}

    def select(self, field: str | None):
        """Choose the field to draw.

        Parameters
        ----------
        field : {"density", "streams"} or None
            ``density`` (mass / length³ in the file's units; ``None`` = density) or ``streams``, the number
            of sheet layers (streams) at a point.

        Returns
        -------
        SheetField
            This sheet, with ``name`` and ``units`` those of the field.

        Raises
        ------
        fieldscope.errors.FieldNotFoundError
            Any other name.
        """
        if field not in (None, "density", "streams"):
            from ..errors import FieldNotFoundError

            raise FieldNotFoundError(f"{self.source or 'sheet'}: no field '{field}' (fields: density, streams)")
        self.name = field or "density"
        self.units = "" if self.name == "streams" else self.field_units.get("density", "")
        return self

    def sample_values(self) -> np.ndarray:
        """Density: the densities of up to 2¹⁶ tetrahedra drawn with probability ∝ volume (the values a ray
        meets; by count, the tiny tetrahedra of collapsed haloes would dominate). Streams: the mean stream
        count along 64² lines of sight through the sheet."""
        if self.name == "streams":
            return self._stream_samples()
        rng = np.random.default_rng(0)
        cubes = self.tet_count // 6
        pick = np.sort(rng.choice(cubes, size=min(cubes, 1 << 14), replace=False))
        vertices = self.cube_vertices(pick).reshape(-1, 4, 3)
        volume, rho = self._volumes_and_densities(vertices)
        draw = rng.choice(len(rho), size=min(len(rho), 1 << 16), p=volume / volume.sum())
        return rho[draw]

    def _stream_samples(self) -> np.ndarray:
        # The renderer's own column pass counts the streams; imported here, since the renderer imports the
        # sheet's geometry (:mod:`.tetra`), not this module.
        from ..render.camera import Camera
        from ..render.integrators.psea_plan import column, plan

        cam = Camera(projection="ortho", azimuth=0, elevation=0).framed(self.bounds, 1.0).params(64, 64)
        col = column(self, cam, plan(self, cam, 64, 64, "cpu", lod=False), "cpu", streams=True).numpy()
        return col[col > 0] / float(np.ptp(self.bounds[:, 2]))

    def tet_densities(self) -> np.ndarray:
        """Every tetrahedron's density, computed on the host.

        Returns
        -------
        numpy.ndarray
            (tetrahedra,) float64 densities ``m / (6 |V|)`` in mass / length³, clamped like the device's at
            :data:`MAX_CONTRAST` × the mean density.
        """
        return self._volumes_and_densities(self.vertices)[1]

    def _volumes_and_densities(self, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, b, c, d = (vertices[:, k] for k in range(4))
        volume = np.abs(np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a))) / 6.0
        rho = np.minimum(self.particle_mass / 6.0 / np.maximum(volume, 1e-300), MAX_CONTRAST * self.mean_density)
        return volume, rho

    @property
    def vertices(self) -> np.ndarray:
        """``(tets, 4, 3)`` corners, unwrapped (host; built on first use)."""
        if "_vertices" not in self.__dict__:
            self._vertices = self.cube_vertices(np.arange(self.tet_count // 6)).reshape(-1, 4, 3)
        return self._vertices

    def cube_vertices(self, cubes: np.ndarray) -> np.ndarray:
        """The corners of the tetrahedra of some Lagrangian cubes.

        Parameters
        ----------
        cubes : array_like of int
            Flat cube indices (x slowest) on the grid of n³ cubes (periodic) or (n − 1)³ (open).

        Returns
        -------
        numpy.ndarray
            ``(len(cubes), 6, 4, 3)`` corners in field length units, unwrapped across a periodic box
            relative to each cube's corner 0.
        """
        n = self.n
        m = n if self.box is not None else n - 1
        i, j, k = np.unravel_index(np.asarray(cubes), (m, m, m))
        grid = self.positions.reshape(n, n, n, 3)
        corners = np.stack([grid[(i + o[0]) % n, (j + o[1]) % n, (k + o[2]) % n] for o in CORNERS], axis=1)
        if self.box is not None:
            d = corners - corners[:, :1]
            corners = corners[:, :1] + d - self.box * np.round(d / self.box)
        return corners[:, np.array(SPLIT)]

    def default_scale(self) -> str | None:
        # Collisionless matter spans decades between voids and caustics, even where its percentiles do not.
        return "log" if self.name == "density" else None

    def default_unit_distance(self) -> float:
        return float(np.ptp(self.bounds, axis=0).max()) / 16.0

    def default_step(self) -> float:
        return float(np.ptp(self.bounds, axis=0).max()) / 512.0

    def device_bytes(self) -> int:
        return len(self.positions) * 12

    def device_arg(self, device: str, request: DeviceRequest | None = None) -> SheetData:
        """The device struct: the particles in grid order and the lattice (uploaded once per device; a sheet
        reads nothing of ``request``)."""
        if device not in self._device:
            s = SheetData()
            positions = self.positions.astype(np.float32)
            s.positions = devices.allocate(
                len(positions),
                "the sheet's particles",
                device,
                lambda: wp.array(positions, dtype=wp.vec3, device=device),
            )
            s.n = self.n
            s.periodic = int(self.box is not None)
            s.box = float(self.box or 0.0)
            s.inv_box = 1.0 / self.box if self.box else 0.0
            s.mass = self.particle_mass / 6.0
            s.max_density = float(MAX_CONTRAST * self.mean_density)
            s.lo = wp.vec3(*map(float, self.bounds[0]))
            s.hi = wp.vec3(*map(float, self.bounds[1]))
            self._device[device] = s
        return self._device[device]

    def describe(self) -> dict:
        return {
            "kind": "sheet",
            "particles": len(self.positions),
            "lattice": self.n,
            "tetrahedra": self.tet_count,
            "particle_mass": self.particle_mass,
            "box": self.box,
            "bounds": [list(map(float, self.bounds[0])), list(map(float, self.bounds[1]))],
            "length_units": self.length_units,
            **self.meta,
        }

"""Dark matter as a phase-space sheet (Abel, Hahn & Kaehler 2012): the field kind over the tetrahedra of
:mod:`.tetra`.

A :class:`SheetField` holds the particles in Lagrangian grid order and answers density (the sum over the
tetrahedra containing a point, each of a sixth of a particle's mass) and ``streams`` (their count). Its
device struct is :class:`~fieldscope.fields.tetra.SheetData`, drawn by
:mod:`fieldscope.render.integrators.psea`; dark-matter particles become a sheet through :mod:`.convert`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .. import device as devices
from ..errors import DataError
from .base import DeviceRequest, Field
from .tetra import BLOCK, BLOCK_SIDE, CORNERS, MAX_CONTRAST, SPLIT, SheetData


@dataclass
class HeldBlocks:
    """The Lagrangian blocks of a sheet that one holder (an MPI rank) keeps, and what it knows of the whole.

    Attributes
    ----------
    n : int
        Particles per side of the whole lattice.
    index : numpy.ndarray
        The held blocks (flat, x slowest, on the grid of per_side³ blocks), in the order of their
        particles.
    per_side : int
        Blocks per side of the whole lattice (cubes per side over :data:`~fieldscope.fields.tetra.BLOCK`,
        rounded up).
    bounds : numpy.ndarray
        ``(2, 3)`` bounds of the whole sheet's particles (field length units).
    block_lo, block_hi : numpy.ndarray
        ``(per_side³, 3)`` bounding boxes of every block of the whole sheet, each in the periodic frame of
        its first particle (what :func:`fieldscope.render.integrators.psea_plan.block_bounds` computes).
    sample : numpy.ndarray
        The whole sheet's :meth:`SheetField.sample_values` (its density sample).
    """

    n: int
    index: np.ndarray
    per_side: int
    bounds: np.ndarray
    block_lo: np.ndarray
    block_hi: np.ndarray
    sample: np.ndarray

    @property
    def slots(self) -> np.ndarray:
        """Each block's place among the held ones, −1 where not held."""
        out = np.full(self.per_side**3, -1, np.int64)
        out[self.index] = np.arange(len(self.index))
        return out

    @property
    def held(self) -> np.ndarray:
        """Whether each block of the whole is held."""
        return self.slots >= 0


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
    blocks : HeldBlocks, optional
        Hold only some Lagrangian blocks of the lattice (an MPI rank's, :mod:`fieldscope.distributed.load`):
        ``positions`` are then their particles, BLOCK_SIDE³ a block (:data:`~fieldscope.fields.tetra.BLOCK_SIDE`), and
        the whole sheet's lattice, bounds, block bounds and value sample come with them.

    Raises
    ------
    fieldscope.errors.DataError
        The positions are not n³ × 3 (n ≥ 2) or not finite, or the mass is not positive.
    """

    kind = "sheet"

    def __init__(self, positions, particle_mass: float, box: float | None = None, units: dict | None = None,
                 source: str | None = None, meta: dict | None = None, blocks: HeldBlocks | None = None):  # fmt: skip
        positions = np.asarray(positions, dtype=np.float64)
        n = round(len(positions) ** (1.0 / 3.0)) if blocks is None else blocks.n
        count = n**3 if blocks is None else len(blocks.index) * BLOCK_SIDE**3
        if n < 2 or count != len(positions) or positions.ndim != 2 or positions.shape[1] != 3:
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
        self.blocks = blocks
        if self.box is not None:
            self.bounds = np.array([[0.0] * 3, [self.box] * 3])
        elif blocks is not None:
            self.bounds = np.asarray(blocks.bounds, dtype=np.float64)
        else:
            self.bounds = np.stack([positions.min(axis=0), positions.max(axis=0)])
        spacing = (self.box / n) if self.box is not None else float(np.ptp(self.bounds, axis=0).max()) / (n - 1)
        self.mean_density = self.particle_mass / spacing**3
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
        if self.blocks is not None:
            return self.blocks.sample  # the whole sheet's, drawn by the ranks together
        if self.name == "streams":
            return self._stream_samples()
        return self.density_sample(self.cube_vertices)

    def density_sample(self, cube_vertices) -> np.ndarray:
        """:meth:`sample_values` of the density, the corners of the sampled cubes from ``cube_vertices`` (a
        function like :meth:`cube_vertices`: the ranks holding a sheet in blocks answer it together)."""
        rng = np.random.default_rng(0)
        cubes = self.tet_count // 6
        pick = np.sort(rng.choice(cubes, size=min(cubes, 1 << 14), replace=False))
        vertices = cube_vertices(pick).reshape(-1, 4, 3)
        volume, rho = self._volumes_and_densities(vertices)
        draw = rng.choice(len(rho), size=min(len(rho), 1 << 16), p=volume / volume.sum())
        return rho[draw]

    def keeping(self, index) -> SheetField:
        """This sheet holding only the Lagrangian blocks ``index`` (flat, x slowest): their particles, with the
        whole's lattice, bounds, block bounds and value sample (of the field selected now), so that it draws
        every part of an image those blocks cover as the whole does."""
        from ..render.integrators.psea_plan import block_bounds

        index = np.asarray(index, dtype=np.int64)
        lo, hi, per_side = block_bounds(self, "cpu")
        blocks = HeldBlocks(self.n, index, per_side, self.bounds.copy(), lo, hi, np.asarray(self.sample_values()))
        particles = self._block_particles(index)
        kept = SheetField(particles, self.particle_mass, self.box, self.field_units, self.source, self.meta, blocks)
        return kept.select(self.name)

    def _block_particles(self, index: np.ndarray) -> np.ndarray:
        """The particles of blocks ``index``, BLOCK_SIDE³ a block (x slowest), wrapped on a periodic lattice
        and clamped at an open one's last layer (which no cube reaches past)."""
        n, nb = self.n, -(-(self.n if self.box is not None else self.n - 1) // BLOCK)
        b = np.stack(np.unravel_index(index, (nb,) * 3), axis=1) * BLOCK
        a = np.arange(BLOCK_SIDE)
        ijk = [b[:, axis, None] + a[None, :] for axis in range(3)]
        ijk = [np.mod(x, n) if self.box is not None else np.minimum(x, n - 1) for x in ijk]
        flat = (ijk[0][:, :, None, None] * n + ijk[1][:, None, :, None]) * n + ijk[2][:, None, None, :]
        return self.positions[flat.reshape(-1)]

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
        if self.blocks is None:
            grid = self.positions.reshape(n, n, n, 3)
            corners = np.stack([grid[(i + o[0]) % n, (j + o[1]) % n, (k + o[2]) % n] for o in CORNERS], axis=1)
        else:  # in the held block of each cube, whose last layer is the next block's first
            b = np.stack([i, j, k], axis=1) // BLOCK
            nb = self.blocks.per_side
            slot = self.blocks.slots[(b[:, 0] * nb + b[:, 1]) * nb + b[:, 2]]
            if np.any(slot < 0):
                raise DataError("a sheet held in blocks was asked for a cube of a block it does not hold")
            at = np.stack([i, j, k], axis=1) - b * BLOCK
            held = self.positions.reshape(-1, BLOCK_SIDE, BLOCK_SIDE, BLOCK_SIDE, 3)
            corners = np.stack([held[slot, at[:, 0] + o[0], at[:, 1] + o[1], at[:, 2] + o[2]] for o in CORNERS], axis=1)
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
            s.blocked = int(self.blocks is not None)
            slots = np.zeros(1, np.int32) if self.blocks is None else self.blocks.slots.astype(np.int32)
            s.slots = wp.array(slots, dtype=int, device=device)
            s.nb = 0 if self.blocks is None else self.blocks.per_side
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

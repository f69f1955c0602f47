"""Dark-matter phase-space sheets: particles as the vertices of their initial Lagrangian grid, six tetrahedra per cube.

N-body particles started on an N³ lattice stay the vertices of a mesh that never tears (Abel, Hahn & Kaehler
2012, MNRAS 427, 61). Each Lagrangian cube (corners 0 = (0,0,0), 1 = (1,0,0), 2 = (1,1,0), 3 = (0,1,0),
4 = (0,0,1), 5 = (1,0,1), 6 = (1,1,1), 7 = (0,1,1)) splits into the six tetrahedra of :data:`SPLIT`, a
conforming split (opposite faces are cut alike, so neighbouring cubes share faces). Each tetrahedron carries
a sixth of a particle's mass, so its density is ρ = m / (6 |V|); the density at a point is the sum over the
tetrahedra containing it, and their count is the number of streams. Where the sheet folds a tetrahedron
turns inside out (V changes sign) and at a caustic V → 0: the density is clamped at :data:`MAX_CONTRAST` ×
the mean.

The device keeps only the particle positions in grid order; a kernel builds a tetrahedron's corners from its
cube, unwrapping corners that straddle a periodic box relative to the cube's corner 0 and placing the cube in
the frame of its 8³-cube block (:mod:`fieldscope.render.integrators.psea` groups cubes into blocks for
culling and level of detail: a coarse cube of stride s spans s³ cells and carries s³ times the mass).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .. import device as devices
from ..errors import DataError
from .base import Field

#: The six tetrahedra of a Lagrangian cube, by corner (see the module docstring).
SPLIT = ((0, 1, 3, 4), (1, 3, 4, 7), (1, 4, 5, 7), (1, 2, 5, 7), (1, 2, 3, 7), (2, 5, 6, 7))
#: Corner k of a cube as its (i, j, k) offset.
CORNERS = ((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1))
#: Densities are clamped at this multiple of the mean (caustics, where a tetrahedron's volume vanishes).
MAX_CONTRAST = 1.0e6


@wp.func
def split_corner(t: int, v: int) -> int:
    """Corner of vertex ``v`` of tetrahedron ``t`` in :data:`SPLIT` (packed 3 bits per vertex)."""
    code = int(0)
    if t == 0:
        code = 0 | (1 << 3) | (3 << 6) | (4 << 9)
    elif t == 1:
        code = 1 | (3 << 3) | (4 << 6) | (7 << 9)
    elif t == 2:
        code = 1 | (4 << 3) | (5 << 6) | (7 << 9)
    elif t == 3:
        code = 1 | (2 << 3) | (5 << 6) | (7 << 9)
    elif t == 4:
        code = 1 | (2 << 3) | (3 << 6) | (7 << 9)
    else:
        code = 2 | (5 << 3) | (6 << 6) | (7 << 9)
    return (code >> (3 * v)) & 7


@wp.struct
class SheetData:
    """Device-side sheet: particle positions in Lagrangian order (x slowest) and the lattice it came from."""

    positions: wp.array(dtype=wp.vec3)
    n: int  # particles per side
    periodic: int
    box: float
    inv_box: float
    mass: float  # per tetrahedron
    max_density: float
    lo: wp.vec3
    hi: wp.vec3


@wp.func
def sheet_particle(s: SheetData, i: int, j: int, k: int) -> int:
    """Index of lattice particle (i, j, k), wrapped on a periodic lattice."""
    n = s.n
    if s.periodic != 0:
        i = i % n
        j = j % n
        k = k % n
    return (i * n + j) * n + k


@wp.func
def corner_offset(c: int) -> wp.vec3i:
    return wp.vec3i(int(c == 1 or c == 2 or c == 5 or c == 6), int(c == 2 or c == 3 or c == 6 or c == 7), int(c >= 4))


@wp.func
def periodic_near(s: SheetData, p: wp.vec3, origin: wp.vec3) -> wp.vec3:
    """The periodic image of ``p`` within half a box of ``origin`` (``p`` itself on an open lattice)."""
    if s.periodic != 0:
        d = p - origin
        p = (
            origin
            + d
            - s.box * wp.vec3(wp.round(d[0] * s.inv_box), wp.round(d[1] * s.inv_box), wp.round(d[2] * s.inv_box))
        )
    return p


@wp.func
def sheet_cubes(s: SheetData) -> int:
    """Lagrangian cubes per side: n on a periodic lattice, n − 1 on an open one."""
    m = s.n
    if s.periodic == 0:
        m = s.n - 1
    return m


@wp.func
def sheet_corner(s: SheetData, cube: wp.vec3i, stride: int, c: int) -> int:
    off = corner_offset(c) * stride
    return sheet_particle(s, cube[0] + off[0], cube[1] + off[1], cube[2] + off[2])


@wp.func
def cube_tet(s: SheetData, cube: wp.vec3i, stride: int, t: int, frame: wp.vec3):
    """The four corners of tetrahedron ``t`` (0–5, :data:`SPLIT`) of the cube of side ``stride`` whose
    corner 0 is particle ``cube``, unwrapped around that corner and placed within half a box of ``frame``.

    ``stride`` > 1 is the level of detail of Kaehler 2018: the cube spans stride³ Lagrangian cells.
    """
    origin = periodic_near(s, s.positions[sheet_particle(s, cube[0], cube[1], cube[2])], frame)
    a = periodic_near(s, s.positions[sheet_corner(s, cube, stride, split_corner(t, 0))], origin)
    b = periodic_near(s, s.positions[sheet_corner(s, cube, stride, split_corner(t, 1))], origin)
    c = periodic_near(s, s.positions[sheet_corner(s, cube, stride, split_corner(t, 2))], origin)
    d = periodic_near(s, s.positions[sheet_corner(s, cube, stride, split_corner(t, 3))], origin)
    return a, b, c, d


@wp.func
def tet_density(s: SheetData, mass: float, a: wp.vec3, b: wp.vec3, c: wp.vec3, d: wp.vec3) -> float:
    """ρ = m / |V| of a tetrahedron of mass ``m``, clamped at caustics (|V| → 0)."""
    volume = wp.abs(wp.dot(b - a, wp.cross(c - a, d - a))) / 6.0
    return wp.min(mass / wp.max(volume, 1.0e-30), s.max_density)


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

    def device_data(self, device: str) -> SheetData:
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


#: ID → Lagrangian grid maps: id − base = (i N + j) N + k (x slowest, the N-body IC codes' usual order), or
#: (k N + j) N + i (x fastest).
LAGRANGIAN_ORDERS = ("ijk", "kji")


def lagrangian_order(ids: np.ndarray, order: str = "ijk") -> np.ndarray:
    """The permutation putting particles into grid order (x slowest) from their IDs.

    The IDs must be base, base + 1, …, base + N³ − 1 once each, base their minimum (0 or 1 in practice);
    ``order`` says how an ID encodes (i, j, k): see :data:`LAGRANGIAN_ORDERS`.
    """
    if order not in LAGRANGIAN_ORDERS:
        raise DataError(f"unknown Lagrangian ID order '{order}' (use {' or '.join(LAGRANGIAN_ORDERS)})")
    ids = np.asarray(ids, dtype=np.int64).ravel()
    ids = ids - ids.min()
    n = len(ids)
    side = round(n ** (1.0 / 3.0))
    if order == "kji" and side**3 == n and ids.max() < n:
        k, j, i = np.unravel_index(ids, (side, side, side))
        ids = (i * side + j) * side + k
    grid_order = np.argsort(ids, kind="stable")
    if not np.array_equal(ids[grid_order], np.arange(n)):
        why = "not a cube number" if side**3 != n else f"expected each of base … base + {side}³ − 1 once"
        raise DataError(f"the IDs of {n:,} particles do not map to a Lagrangian grid ({why})")
    return grid_order

"""The tetrahedra of a phase-space sheet: particles as the vertices of their initial Lagrangian grid, six per cube.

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
This module holds that geometry (the split, the device struct and functions, the ID → grid map) and nothing
that renders; the field kind, :class:`~fieldscope.fields.sheet.SheetField`, is in :mod:`.sheet`.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import DataError

#: The six tetrahedra of a Lagrangian cube, by corner (see the module docstring).
SPLIT = ((0, 1, 3, 4), (1, 3, 4, 7), (1, 4, 5, 7), (1, 2, 5, 7), (1, 2, 3, 7), (2, 5, 6, 7))
#: Corner k of a cube as its (i, j, k) offset.
CORNERS = ((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1))
#: Densities are clamped at this multiple of the mean (caustics, where a tetrahedron's volume vanishes).
MAX_CONTRAST = 1.0e6
#: Lagrangian cubes per side of a block: the unit of culling and level of detail of the renderer, and of
#: what a sheet held in blocks keeps (each block's (BLOCK + 1)³ particles, its cubes' corners).
BLOCK = 8
#: Particles per side of a held block.
BLOCK_SIDE = BLOCK + 1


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
    """Device-side sheet: particle positions in Lagrangian order (x slowest) and the lattice it came from;
    or, for a sheet held in blocks, each held block's BLOCK_SIDE³ particles (x slowest) one block
    after another, and each block's place among them (``slots``, −1 where not held)."""

    positions: wp.array(dtype=wp.vec3)
    n: int  # particles per side
    periodic: int
    box: float
    inv_box: float
    mass: float  # per tetrahedron
    max_density: float
    lo: wp.vec3
    hi: wp.vec3
    blocked: int
    slots: wp.array(dtype=int)  # per block, x slowest (one element, unread, for a whole lattice)
    nb: int  # blocks per side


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
def cube_particle(s: SheetData, cube: wp.vec3i, off: wp.vec3i) -> int:
    """Index in ``s.positions`` of the particle ``off`` (each 0 … stride) from corner 0 of ``cube``: on the
    whole lattice, or in the held block holding ``cube`` (whose last layer is the next block's first)."""
    if s.blocked == 0:
        return sheet_particle(s, cube[0] + off[0], cube[1] + off[1], cube[2] + off[2])
    b = wp.vec3i(cube[0] // BLOCK, cube[1] // BLOCK, cube[2] // BLOCK)
    slot = s.slots[(b[0] * s.nb + b[1]) * s.nb + b[2]]
    at = cube - b * BLOCK + off
    return ((slot * BLOCK_SIDE + at[0]) * BLOCK_SIDE + at[1]) * BLOCK_SIDE + at[2]


@wp.func
def sheet_corner(s: SheetData, cube: wp.vec3i, stride: int, c: int) -> int:
    return cube_particle(s, cube, corner_offset(c) * stride)


@wp.func
def cube_tet(s: SheetData, cube: wp.vec3i, stride: int, t: int, frame: wp.vec3):
    """The four corners of tetrahedron ``t`` (0–5, :data:`SPLIT`) of the cube of side ``stride`` whose
    corner 0 is particle ``cube``, unwrapped around that corner and placed within half a box of ``frame``.

    ``stride`` > 1 is the level of detail of Kaehler 2018: the cube spans stride³ Lagrangian cells.
    """
    origin = periodic_near(s, s.positions[cube_particle(s, cube, wp.vec3i(0))], frame)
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

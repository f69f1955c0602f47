"""Voronoi gas cells (Arepo, IllustrisTNG, Auriga): generators, their Delaunay neighbours, three reconstructions.

A moving-mesh code stores one generating point per cell with the cell's mass and density (volume
V = m / ρ) and no smoothing length. The field is piecewise constant: the value of the nearest generator.

The host builds, once per field, the Delaunay tetrahedralisation of the generators (TetGen, else Qhull) and
keeps its vertex adjacency — the Voronoi neighbours — as a CSR list, stored on disk so that another process
reading the same cells skips the build (:mod:`fieldscope.fields.delaunay`). Boundaries follow the run:

* **periodic** boxes (cosmological runs) add the periodic images of the generators within a margin of each
  face, so the cells inside the box are the run's own cells;
* **reflective** boxes (``REFLECTIVE_*`` in the Arepo config, e.g. the Noh test) add mirror images, whose
  bisector planes are the walls: the cells end exactly at the box;
* **cutouts** (a subhalo or zoom region, or a subsample: the cells fill a small part of the box) are
  bounded by the generators' box grown by one typical cell, mirrored like walls. Re-tessellated, a cell
  whose neighbours were left out spreads over their space: the image shows the Voronoi field of the
  generators in the file — a nearest-cell estimate of intensive fields (density, temperature) — and its
  ∫ρ dV is the region's mass as those cells estimate it, not the sum of their masses.

Images carry the index of the cell they copy (:attr:`VoronoiMesh.owner`). On the device:

* ``nearest`` finds the generator nearest a point by a greedy walk over the Delaunay graph from a seed
  (a coarse grid stores the nearest generator of each of its cells): in a Delaunay graph some neighbour of
  a generator that is not the nearest is closer to the point, so the walk ends at the nearest one;
* ``linear`` adds a per-cell gradient to the nearest cell's value, v_i + ∇v_i·(x − s_i) with s_i the cell's
  centre of mass (the file's ``CenterOfMass`` where it has one, else the generator, which Arepo's mesh
  regularisation keeps close to it) — the reconstruction Arepo's own MUSCL–Hancock scheme uses
  (Springel 2010, MNRAS 401, 791, §3.1; expanded about s_i it keeps each cell's mass): least-squares
  gradients over the Delaunay neighbours, limited so the values extrapolated to the face midpoints stay
  within the neighbours' range (and the value clamped to that range anywhere in the cell). It is exact for a
  linear field and needs no tetrahedron location; unlike
  barycentric interpolation on the Delaunay tetrahedra it is discontinuous at faces (by the limiter's
  amount) but it keeps each cell's mean and never over- or undershoots the neighbours;
* the **exact walk** (``render/integrators/voronoi_march.py``) passes from cell to cell through the faces.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .. import progress
from ..errors import DataError, FieldNotFoundError, InvalidParameterError
from . import delaunay
from .aliases import canonical
from .base import DeviceRequest, Field, register_samplers

#: Generators per seed-grid cell (on average): the greedy walk from a seed then takes a step or two.
SEED_OCCUPANCY = 2.0
#: Most seed-grid cells per side.
SEED_MAX_SIDE = 128
#: Width of the band of images beyond each face, in largest cell radii.
IMAGE_MARGIN = 3.0
#: Most greedy-walk or cell-walk steps a ray takes before it gives up (guards degenerate input).
MAX_WALK = 1 << 20


@wp.struct
class VoronoiData:
    """Device-side Voronoi mesh: extended generators (cells plus images), adjacency, per-cell values."""

    points: wp.array(dtype=wp.vec3)  # generators and their images, field units
    centre: wp.array(dtype=wp.vec3)  # where each generator's reconstruction is expanded (its cell's centre)
    owner: wp.array(dtype=wp.int32)  # cell each generator belongs to
    value: wp.array(dtype=wp.float32)  # per cell
    grad: wp.array(dtype=wp.vec3)  # per cell (zero for nearest)
    bounds: wp.array(dtype=wp.vec2)  # per cell: the neighbours' value range the reconstruction stays in
    nbr_start: wp.array(dtype=wp.int32)  # CSR over generators
    nbr: wp.array(dtype=wp.int32)
    seed: wp.array(dtype=wp.int32)  # nearest generator of each seed-grid cell centre
    seed_dims: wp.vec3i
    seed_lo: wp.vec3
    seed_inv: wp.vec3
    lo: wp.vec3  # domain the rays are clipped to
    hi: wp.vec3


@wp.func
def voronoi_bounds(v: VoronoiData):
    return v.lo, v.hi


@wp.func
def voronoi_seed(v: VoronoiData, p: wp.vec3) -> int:
    """A generator near ``p``: the nearest one to the centre of the seed cell holding ``p``."""
    q = wp.cw_mul(p - v.seed_lo, v.seed_inv)
    i = wp.clamp(int(wp.floor(q[0])), 0, v.seed_dims[0] - 1)
    j = wp.clamp(int(wp.floor(q[1])), 0, v.seed_dims[1] - 1)
    k = wp.clamp(int(wp.floor(q[2])), 0, v.seed_dims[2] - 1)
    return v.seed[(i * v.seed_dims[1] + j) * v.seed_dims[2] + k]


@wp.func
def voronoi_locate(v: VoronoiData, p: wp.vec3, start: int) -> int:
    """The generator nearest ``p``, by a greedy walk over the Delaunay graph from ``start``."""
    cur = start
    best_d = wp.length_sq(p - v.points[cur])
    for _ in range(MAX_WALK):
        best = cur
        for k in range(v.nbr_start[cur], v.nbr_start[cur + 1]):
            j = v.nbr[k]
            dj = wp.length_sq(p - v.points[j])
            if dj < best_d:
                best_d = dj
                best = j
        if best == cur:
            break
        cur = best
    return cur


@wp.func
def voronoi_value(v: VoronoiData, c: int, p: wp.vec3) -> float:
    """The reconstruction in generator ``c``'s cell at ``p`` (its value plus its gradient term)."""
    o = v.owner[c]
    b = v.bounds[o]
    return wp.clamp(v.value[o] + wp.dot(v.grad[o], p - v.centre[c]), b[0], b[1])


@wp.func
def sample_voronoi(v: VoronoiData, p: wp.vec3) -> float:
    """Stateless sample (for MIP, projection and slice kernels): seed, walk, reconstruct."""
    c = voronoi_locate(v, p, voronoi_seed(v, p))
    return voronoi_value(v, c, p)


# One sampler for both reconstructions: "nearest" structs carry zero gradients (:meth:`VoronoiMesh.device_data`).
register_samplers(
    "voronoi",
    {"nearest": (VoronoiData, sample_voronoi, voronoi_bounds), "linear": (VoronoiData, sample_voronoi, voronoi_bounds)},
)


def cell_domain(points: np.ndarray, volumes: np.ndarray, box, boundary: str) -> tuple[np.ndarray, np.ndarray]:
    """The box ``(lo, hi)`` the cells fill: ``[0, box]`` for a periodic or reflective box; for a cutout the
    generators' box grown by twice the median cell radius (what bounds the mesh; needs no tessellation)."""
    if boundary in ("periodic", "reflective"):
        if box is None:
            raise InvalidParameterError(f"a {boundary} Voronoi mesh needs a box size")
        return np.zeros(3), np.asarray(box, dtype=np.float64) * np.ones(3)
    radius = (3.0 * np.asarray(volumes, dtype=np.float64) / (4.0 * np.pi)) ** (1.0 / 3.0)
    pad = float(np.median(radius)) * 2.0
    return points.min(axis=0) - pad, points.max(axis=0) + pad


class VoronoiMesh:
    """The host-side mesh: generators with their boundary images, Delaunay adjacency and the seed grid.

    Parameters
    ----------
    points
        ``(n, 3)`` generator positions (field units).
    volumes
        ``(n,)`` cell volumes (m / ρ), which size the image band and the cutout's margin.
    box
        Box side lengths ``(3,)`` with the box at ``[0, box]``, or ``None``.
    boundary
        ``periodic``, ``reflective`` or ``cutout`` (see the module docstring).
    centres
        ``(n, 3)`` cell centres of mass the linear reconstruction expands about (default: the generators).
    domain
        ``(lo, hi)``, the box the cells fill, where it is not the generators' own (:func:`cell_domain`): one
        MPI rank's generators are part of a whole whose walls are the whole's.

    Attributes
    ----------
    built_by : str
        ``tetgen`` or ``qhull`` (which built the adjacency), or ``cache`` (read back from disk:
        :mod:`fieldscope.fields.delaunay`).
    """

    def __init__(
        self, points: np.ndarray, volumes: np.ndarray, box=None, boundary: str = "cutout", centres=None, domain=None
    ):
        points = np.asarray(points, dtype=np.float64)
        n = len(points)
        if n < 5:
            raise DataError(f"a Voronoi mesh needs at least 5 generators (got {n})")
        if not np.all(np.isfinite(points)):
            raise DataError("Voronoi generators have non-finite coordinates")
        radius = (3.0 * np.asarray(volumes, dtype=np.float64) / (4.0 * np.pi)) ** (1.0 / 3.0)
        lo, hi = cell_domain(points, volumes, box, boundary) if domain is None else map(np.asarray, domain)
        ext, owner = points, np.arange(n)
        ext_c = points if centres is None else np.asarray(centres, dtype=np.float64)
        for a in range(3):  # images face by face: edges and corners come from images of images
            # A cell reaches about its radius from its generator: only those near a face get an image.
            reach = np.minimum(IMAGE_MARGIN * radius[owner], 0.5 * (hi[a] - lo[a]))
            near_lo, near_hi = ext[:, a] < lo[a] + reach, ext[:, a] > hi[a] - reach
            images = []
            for x in (ext, ext_c):
                beyond_hi, beyond_lo = x[near_lo].copy(), x[near_hi].copy()
                if boundary == "periodic":
                    beyond_hi[:, a] += hi[a] - lo[a]
                    beyond_lo[:, a] -= hi[a] - lo[a]
                else:  # mirror images: the bisector of a generator and its image is the wall
                    beyond_hi, beyond_lo = beyond_lo, beyond_hi
                    beyond_lo[:, a] = 2.0 * lo[a] - beyond_lo[:, a]
                    beyond_hi[:, a] = 2.0 * hi[a] - beyond_hi[:, a]
                images.append(np.concatenate([x, beyond_hi, beyond_lo]))
            ext, ext_c = images
            if boundary == "periodic":
                owner = np.concatenate([owner, owner[near_lo], owner[near_hi]])
            else:
                owner = np.concatenate([owner, owner[near_hi], owner[near_lo]])
        self.points, self.centres, self.owner = ext, ext_c, owner.astype(np.int32)
        self.count, self.lo, self.hi, self.boundary = n, lo, hi, boundary
        # Seed grid: the nearest generator of each seed-cell centre.
        side = int(np.clip(round((len(ext) / SEED_OCCUPANCY) ** (1.0 / 3.0)), 1, SEED_MAX_SIDE))
        extent = hi - lo
        dims = np.maximum(1, np.round(side * extent / extent.max())).astype(int)
        self.seed_dims, self.seed_lo, self.seed_inv = dims, lo, dims / extent
        # The adjacency and seeds depend on the generators with their images and on the box alone.
        key = delaunay.mesh_key(ext, lo, hi, dims)
        kept = delaunay.load(key)
        if kept is not None and _fits(kept, len(ext), dims):
            self.nbr_start, self.nbr, self.seed = kept["nbr_start"], kept["nbr"], kept["seed"]
            self.built_by = "cache"
        else:
            from scipy.spatial import cKDTree

            self.built_by = delaunay.backend()
            self.nbr_start, self.nbr = delaunay.adjacency(ext, self.built_by)
            axes = [lo[a] + (np.arange(dims[a]) + 0.5) * extent[a] / dims[a] for a in range(3)]
            centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            self.seed = cKDTree(ext).query(centres, workers=-1)[1].astype(np.int32)
            delaunay.save(key, {"nbr_start": self.nbr_start, "nbr": self.nbr, "seed": self.seed})

    def nearest(self, p: np.ndarray) -> np.ndarray:
        """Cell (owner index) of the generator nearest each point of ``p`` (host, for tests and resampling)."""
        from scipy.spatial import cKDTree

        tree = self.__dict__.setdefault("_tree", cKDTree(self.points))
        return self.owner[tree.query(np.asarray(p, dtype=np.float64))[1]]

    def gradients(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Limited least-squares gradients ``(n, 3)`` of per-cell ``values`` (Springel 2010, §3.1) and each
        cell's ``(n, 2)`` neighbour value range, which bounds the reconstruction everywhere in the cell
        (cells at a cutout's edge can be long, and a gradient extrapolated far would overshoot)."""
        v = np.asarray(values, dtype=np.float64)
        n = self.count
        counts = np.diff(self.nbr_start[: n + 1])
        i = np.repeat(np.arange(n), counts)
        j = self.nbr[: self.nbr_start[n]]
        dx = self.points[j] - self.points[i]
        dv = v[self.owner[j]] - v[i]
        w = 1.0 / np.maximum(np.einsum("ij,ij->i", dx, dx), 1e-300)
        a = np.zeros((n, 3, 3))
        b = np.zeros((n, 3))
        np.add.at(a, i, w[:, None, None] * dx[:, :, None] * dx[:, None, :])
        np.add.at(b, i, w[:, None] * dx * dv[:, None])
        a += np.eye(3) * 1e-12 * np.trace(a, axis1=1, axis2=2)[:, None, None]
        g = np.linalg.solve(a, b[..., None])[..., 0]
        # Limiter: the value extrapolated to each face midpoint stays within the neighbours' range.
        vmax = np.maximum(v, _segment_reduce(np.maximum, v[self.owner[j]], i, n, -np.inf))
        vmin = np.minimum(v, _segment_reduce(np.minimum, v[self.owner[j]], i, n, np.inf))
        delta = 0.5 * np.einsum("ij,ij->i", g[i], dx)
        room = np.where(delta > 0, vmax[i] - v[i], vmin[i] - v[i])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(np.abs(delta) > 1e-300 * np.abs(room), room / delta, 1.0)
        psi = _segment_reduce(np.minimum, np.clip(ratio, 0.0, 1.0), i, n, 1.0)
        return g * psi[:, None], np.stack([vmin, vmax], axis=1)

    def device_data(self, values: np.ndarray, linear: bool, device: str) -> VoronoiData:
        """The device struct for per-cell ``values``, with limited gradients if ``linear``."""
        d = VoronoiData()
        d.points = wp.array(self.points.astype(np.float32), dtype=wp.vec3, device=device)
        d.centre = wp.array(self.centres.astype(np.float32), dtype=wp.vec3, device=device)
        d.owner = wp.array(self.owner, dtype=wp.int32, device=device)
        d.value = wp.array(np.asarray(values, dtype=np.float32), dtype=wp.float32, device=device)
        values = np.asarray(values, dtype=np.float64)
        grad, bounds = self.gradients(values) if linear else (np.zeros((self.count, 3)), np.stack([values] * 2, 1))
        d.grad = wp.array(grad.astype(np.float32), dtype=wp.vec3, device=device)
        d.bounds = wp.array(bounds.astype(np.float32), dtype=wp.vec2, device=device)
        d.nbr_start = wp.array(self.nbr_start, dtype=wp.int32, device=device)
        d.nbr = wp.array(self.nbr, dtype=wp.int32, device=device)
        d.seed = wp.array(self.seed, dtype=wp.int32, device=device)
        d.seed_dims = wp.vec3i(*map(int, self.seed_dims))
        d.seed_lo = wp.vec3(*map(float, self.seed_lo))
        d.seed_inv = wp.vec3(*map(float, self.seed_inv))
        d.lo = wp.vec3(*map(float, self.lo))
        d.hi = wp.vec3(*map(float, self.hi))
        return d


def _fits(kept: dict, points: int, dims) -> bool:
    """Whether stored mesh arrays have the names, types and sizes of a mesh of ``points`` generators."""
    arrays = [kept.get(k) for k in ("nbr_start", "nbr", "seed")]
    if any(a is None or a.dtype != np.int32 or a.ndim != 1 for a in arrays):
        return False
    start, nbr, seed = arrays
    return len(start) == points + 1 and start[-1] == len(nbr) and len(seed) == int(np.prod(dims))


def _segment_reduce(op, values: np.ndarray, index: np.ndarray, n: int, initial: float) -> np.ndarray:
    out = np.full(n, initial, dtype=np.float64)
    op.at(out, index, values)
    return out


class VoronoiField(Field):
    """Gas on Voronoi cells (a moving mesh, as Arepo's): each cell holds its generator's values.

    Parameters
    ----------
    positions : array_like, shape (n, 3)
        Cell generators in field length units.
    volumes : array_like, shape (n,)
        Cell volumes (m / ρ) in length units³, positive and finite.
    attributes : dict of str to array_like
        Per-cell fields ``name -> (n,)`` in their own units (``(n, k)`` vector fields are drawn as their
        norm); ``density`` among them.
    field : str, optional
        The field to draw (default ``density``).
    units : dict of str to str, optional
        Units per field name, plus ``length`` (the units of positions and box).
    box : float or array_like of 3 float, optional
        Box side lengths in field length units, the box at [0, box].
    boundary : {"periodic", "reflective", "cutout"}, optional
        How cells at the edge close (:class:`~fieldscope.fields.voronoi.VoronoiMesh`); ``None`` picks
        ``periodic`` when the cells fill the box, else ``cutout``.
    source : str, optional
        The file the cells came from, for messages.
    meta : dict, optional
        What the reader knows besides (shown by :meth:`describe`).
    domain : array_like, optional
        ``(2, 3)`` corners of the box the cells fill, where it is not the generators' own: one MPI rank's
        cells and ghosts, part of a whole whose walls are the whole's (:mod:`fieldscope.distributed.load`).

    Raises
    ------
    fieldscope.errors.DataError
        The generators are not (n, 3), the volumes are not positive and finite, or the field holds NaN/inf.
    fieldscope.errors.FieldNotFoundError
        ``field`` is not among the attributes.
    """

    kind = "voronoi"

    def __init__(
        self,
        positions,
        volumes,
        attributes: dict,
        field: str | None = None,
        units: dict | None = None,
        box=None,
        boundary: str | None = None,
        source: str | None = None,
        meta: dict | None = None,
        domain=None,
    ):
        self.positions = np.asarray(positions, dtype=np.float64)
        self.volumes = np.asarray(volumes, dtype=np.float64)
        n = len(self.positions)
        if self.positions.ndim != 2 or self.positions.shape[1] != 3:
            raise DataError("Voronoi generators must be an (n, 3) array")
        if self.volumes.shape != (n,) or not np.all((self.volumes > 0) & np.isfinite(self.volumes)):
            raise DataError("Voronoi cell volumes must be positive and finite, one per generator (Masses / Density)")
        self.attributes = {k.lower(): np.asarray(v) for k, v in attributes.items() if len(v) == n}
        self.field_units = {k.lower(): u for k, u in (units or {}).items()}
        self.length_units = self.field_units.get("length", "")
        self.box = None if box is None else np.ravel(box).astype(np.float64) * np.ones(3)
        if boundary is None:
            fills = self.box is not None and abs(self.volumes.sum() / np.prod(self.box) - 1.0) < 1e-3
            boundary = "periodic" if fills else "cutout"
        self.boundary = boundary
        self.domain = None if domain is None else np.asarray(domain, dtype=np.float64).reshape(2, 3)
        self.source = source
        self.meta = dict(meta or {})
        self.select(field)

    @property
    def mesh(self) -> VoronoiMesh:
        """The Delaunay adjacency with boundary images (built, or read back from disk, on first use: its seconds
        are the ``mesh`` stage of :attr:`preparation`)."""

        def build():
            centres = self.attributes.get("centerofmass")
            with progress.stage("mesh"):
                return VoronoiMesh(self.positions, self.volumes, self.box, self.boundary, centres, self.domain)

        return self.prepared("mesh", "mesh", build)

    @property
    def bounds(self) -> np.ndarray:
        """The box the cells fill (:func:`cell_domain`: known without building the mesh; or the ``domain``
        given, one MPI rank's part of a whole)."""
        if "_bounds" not in self.__dict__:
            domain = self.domain
            if domain is None:
                domain = np.stack(cell_domain(self.positions, self.volumes, self.box, self.boundary))
            self._bounds = domain
        return self._bounds

    def field_names(self) -> list[str]:
        return sorted(self.attributes)

    def view_bounds(self) -> np.ndarray:
        """The box an automatic camera frames: the whole box for a box; for a cutout the central 98 % of the
        generators on each axis, so the sparse outskirts do not shrink the object to a dot; the region read,
        for a region read (:attr:`framing`)."""
        if self.framing is not None:
            return self.framing
        if self.boundary != "cutout":
            return self.bounds

        def build():
            # A column at a time: the partition copies one column, not every position.
            lo, hi = np.array([np.percentile(self.positions[:, k], [1.0, 99.0]) for k in range(3)]).T
            pad = float(np.median((3.0 * self.volumes / (4.0 * np.pi)) ** (1.0 / 3.0)))
            return np.stack([lo - pad, hi + pad])

        return self.prepared("field statistics", ("view bounds",), build)

    def select(self, field: str | None):
        name = canonical(field or "density")
        if name not in self.attributes:
            have = ", ".join(self.field_names())
            raise FieldNotFoundError(f"{self.source or 'cells'}: no field '{field}' (fields: {have})")
        bad = int(np.count_nonzero(~np.isfinite(self.cell_values(name))))
        if bad:  # a NaN cell would poison every ray through it and the transfer function's range
            raise DataError(f"{self.source or 'cells'}: field '{name}' has {bad} NaN/inf values")
        self.name = name
        self.units = self.field_units.get(name, "")
        return self

    def cell_values(self, name: str | None = None) -> np.ndarray:
        """Per-cell values of a field.

        Parameters
        ----------
        name : str, optional
            A name of :meth:`field_names`; ``None`` = the selected field.

        Returns
        -------
        numpy.ndarray
            (n,) float64 values in the field's units (vectors as their norm).
        """
        v = self.attributes[name or self.name]
        return np.linalg.norm(v, axis=1) if v.ndim == 2 else np.asarray(v, dtype=np.float64)

    def sample_values(self) -> np.ndarray:
        return self.cell_values()

    def sample_positions(self) -> np.ndarray:
        return self.positions

    def default_unit_distance(self) -> float:
        return self._median_spacing() * 4.0

    def default_step(self) -> float:
        return self._median_spacing() * 0.25

    def _median_spacing(self) -> float:
        """The cube root of the median cell volume (once per field: every render's defaults ask for it)."""
        return self.prepared(
            "field statistics", ("median spacing",), lambda: float(np.median(self.volumes) ** (1.0 / 3.0))
        )

    def device_bytes(self) -> int:
        return len(self.positions) * 120

    def sampler_key(self, request: DeviceRequest | None = None) -> tuple[str, str]:
        """The :data:`fieldscope.fields.SAMPLERS` entry: the linear reconstruction if ``request.linear``."""
        return ("voronoi", "linear" if (request or DeviceRequest()).linear else "nearest")

    def device_arg(self, device: str, request: DeviceRequest | None = None) -> VoronoiData:
        """The device struct of the selected field, with limited gradients if ``request.linear`` (uploaded
        once per field, device and reconstruction; the first call builds the mesh)."""
        linear = (request or DeviceRequest()).linear
        mesh = self.mesh
        return self.prepared(
            "cells upload",
            ("cells upload", self.name, device, linear),
            lambda: mesh.device_data(self.cell_values(), linear, device),
        )

    def describe(self) -> dict:
        return {
            "kind": "voronoi",
            "cells": len(self.positions),
            "fields": {k: self._field_summary(k) for k in self.field_names()},
            "bounds": [list(map(float, self.bounds[0])), list(map(float, self.bounds[1]))],
            "length_units": self.length_units,
            "box": None if self.box is None else [float(x) for x in self.box],
            "boundary": self.boundary,
            "volume": float(self.volumes.sum()),
            **self.meta,
        }

    def _field_summary(self, name: str) -> dict:
        """Units and value range of one cell field (``fieldscope info``)."""
        v = self.cell_values(name)
        finite = v[np.isfinite(v)]
        span = [float(finite.min()), float(finite.max())] if finite.size else None
        return {"units": self.field_units.get(name, ""), "range": span}

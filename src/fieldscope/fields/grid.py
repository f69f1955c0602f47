"""Regular grids: cell-centred voxels, nearest and trilinear sampling, macrocell majorants.

Voxel ``(i, j, k)`` of a grid with ``origin`` o and ``spacing`` s is centred at
``o + (i + ½, j + ½, k + ½)·s``; the grid's bounds are ``[o, o + n·s]``. Samples outside the outer
voxel centres clamp to the edge. Values are indexed ``values[x, y, z]`` (the order yt uses), so a
raw file with x fastest, read as a C array of shape (nz, ny, nx), is transposed on load.

Empty-space skipping uses *macrocells*: bricks of ``BRICK``³ voxels with the minimum and maximum of the
values a sample inside the brick can interpolate (the brick plus a one-voxel apron). A brick whose
[min, max] maps to zero opacity under the current transfer function is skipped whole (Levoy 1990,
"Efficient ray tracing of volume data"); because only samples that would add nothing are skipped, the
image equals the unskipped one.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import DataError, InvalidParameterError, ResourceError
from .base import DeviceRequest, Field, register_samplers

BRICK = 8


@wp.struct
class GridData:
    """Device-side grid.

    ``values`` is flat, x slowest and z fastest, padded by one edge-replicated voxel on both sides of
    each axis (voxel i of the grid is entry i + 1): interpolating into the pad reproduces clamp-to-edge
    exactly, so the trilinear stencil needs no clamp on its weights.
    """

    values: wp.array(dtype=wp.float32)
    stride_x: int
    stride_y: int
    origin: wp.vec3
    spacing: wp.vec3
    inv_spacing: wp.vec3
    dims: wp.vec3i
    lo: wp.vec3
    hi: wp.vec3
    empty: wp.array3d(dtype=wp.uint8)  # 1 = brick transparent under the current TF
    brick: int


@wp.func
def grid_bounds(g: GridData):
    return g.lo, g.hi


@wp.func
def to_voxel(g: GridData, p: wp.vec3) -> wp.vec3:
    """Continuous voxel coordinates of world point ``p`` (voxel i spans [i, i + 1))."""
    return wp.cw_mul(p - g.origin, g.inv_spacing)


@wp.func
def nearest_voxel(g: GridData, c: wp.vec3) -> float:
    """Value of the voxel containing voxel-space point ``c``."""
    i = wp.clamp(int(wp.floor(c[0])), 0, g.dims[0] - 1) + 1
    j = wp.clamp(int(wp.floor(c[1])), 0, g.dims[1] - 1) + 1
    k = wp.clamp(int(wp.floor(c[2])), 0, g.dims[2] - 1) + 1
    return g.values[i * g.stride_x + j * g.stride_y + k]


@wp.func
def trilinear_cell(g: GridData, c: wp.vec3):
    """The cell of the trilinear stencil around voxel-space point ``c``: the flat index of its lower
    corner in the padded array and the position inside it (in [0, 1] for points inside the grid)."""
    x = c[0] + 0.5  # padded index space: the centre of grid voxel i sits at i + 1.5
    y = c[1] + 0.5
    z = c[2] + 0.5
    i = wp.clamp(int(wp.floor(x)), 0, g.dims[0])
    j = wp.clamp(int(wp.floor(y)), 0, g.dims[1])
    k = wp.clamp(int(wp.floor(z)), 0, g.dims[2])
    return i * g.stride_x + j * g.stride_y + k, wp.vec3(x - float(i), y - float(j), z - float(k))


@wp.func
def cell_corners(g: GridData, n: int):
    """The eight values of the cell at flat index ``n``: (z = k corners, z = k + 1 corners), each
    ordered (i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1)."""
    v = g.values
    sx = g.stride_x
    sy = g.stride_y
    low = wp.vec4(v[n], v[n + sx], v[n + sy], v[n + sx + sy])
    high = wp.vec4(v[n + 1], v[n + sx + 1], v[n + sy + 1], v[n + sx + sy + 1])
    return low, high


@wp.func
def interpolate_cell(low: wp.vec4, high: wp.vec4, f: wp.vec3) -> float:
    """Trilinear interpolation of a cell's corners at fractional position ``f``."""
    c00 = wp.lerp(low[0], low[1], f[0])
    c10 = wp.lerp(low[2], low[3], f[0])
    c01 = wp.lerp(high[0], high[1], f[0])
    c11 = wp.lerp(high[2], high[3], f[0])
    return wp.lerp(wp.lerp(c00, c10, f[1]), wp.lerp(c01, c11, f[1]), f[2])


@wp.func
def ray_cubic(low: wp.vec4, high: wp.vec4, a: wp.vec3, b: wp.vec3) -> wp.vec4:
    """A cell's trilinear interpolant along a ray, as the cubic p0 + p1 τ + p2 τ² + p3 τ³.

    On the ray the cell coordinates are affine, ``a + b τ``, so the interpolant of the corners
    (``low``/``high`` as from :func:`cell_corners`) is exactly a cubic in τ: inside a cell a sample
    costs one Horner evaluation instead of a stencil.
    """
    c0 = low[0]
    cx = low[1] - c0
    cy = low[2] - c0
    cz = high[0] - c0
    cxy = low[3] - low[1] - low[2] + c0
    cxz = high[1] - low[1] - high[0] + c0
    cyz = high[2] - low[2] - high[0] + c0
    cxyz = high[3] - high[1] - high[2] - low[3] + low[1] + low[2] + high[0] - c0
    ax = a[0]
    ay = a[1]
    az = a[2]
    bx = b[0]
    by = b[1]
    bz = b[2]
    p0 = c0 + cx * ax + cy * ay + cz * az + cxy * ax * ay + cxz * ax * az + cyz * ay * az + cxyz * ax * ay * az
    p1 = (
        cx * bx
        + cy * by
        + cz * bz
        + cxy * (ax * by + bx * ay)
        + cxz * (ax * bz + bx * az)
        + cyz * (ay * bz + by * az)
        + cxyz * (ax * ay * bz + ax * by * az + bx * ay * az)
    )
    p2 = cxy * bx * by + cxz * bx * bz + cyz * by * bz + cxyz * (ax * by * bz + bx * ay * bz + bx * by * az)
    return wp.vec4(p0, p1, p2, cxyz * bx * by * bz)


@wp.func
def cell_exit(a: wp.vec3, b: wp.vec3, inv_b: wp.vec3) -> float:
    """τ at which ``a + b τ`` leaves the unit cell (a inside it); ``inv_b`` = 1 / b, per ray."""
    e = float(1.0e30)
    for i in range(3):
        if b[i] > 0.0:
            e = wp.min(e, (1.0 - a[i]) * inv_b[i])
        elif b[i] < 0.0:
            e = wp.min(e, -a[i] * inv_b[i])
    return e


@wp.func
def trilinear_voxel(g: GridData, c: wp.vec3) -> float:
    """Trilinear interpolation between the eight voxel centres around voxel-space point ``c``."""
    n, f = trilinear_cell(g, c)
    low, high = cell_corners(g, n)
    return interpolate_cell(low, high, f)


@wp.func
def sample_nearest(g: GridData, p: wp.vec3) -> float:
    """Value of the voxel containing world point ``p``."""
    return nearest_voxel(g, to_voxel(g, p))


@wp.func
def sample_trilinear(g: GridData, p: wp.vec3) -> float:
    """Trilinear interpolation at world point ``p``."""
    return trilinear_voxel(g, to_voxel(g, p))


@wp.func
def brick_of(g: GridData, c: wp.vec3) -> wp.vec3i:
    """Macrocell containing voxel-space point ``c`` (clamped to the grid)."""
    nb = wp.vec3i(g.empty.shape[0], g.empty.shape[1], g.empty.shape[2])
    return wp.vec3i(
        wp.clamp(int(wp.floor(c[0])) // g.brick, 0, nb[0] - 1),
        wp.clamp(int(wp.floor(c[1])) // g.brick, 0, nb[1] - 1),
        wp.clamp(int(wp.floor(c[2])) // g.brick, 0, nb[2] - 1),
    )


@wp.func
def brick_box(g: GridData, b: wp.vec3i):
    """Voxel-space corners of brick ``b``."""
    lo = wp.vec3(float(b[0]), float(b[1]), float(b[2])) * float(g.brick)
    hi = lo + wp.vec3(float(g.brick))
    return lo, hi


register_samplers(
    "grid",
    {"nearest": (GridData, sample_nearest, grid_bounds), "trilinear": (GridData, sample_trilinear, grid_bounds)},
)


def _dilate(a: np.ndarray, op) -> np.ndarray:
    """``op`` (np.minimum / np.maximum) over each voxel's 3×3×3 neighbourhood, edges clamped."""
    out = a
    for axis in range(3):
        p = np.pad(out, [(1, 1) if ax == axis else (0, 0) for ax in range(3)], mode="edge")
        n = out.shape[axis]
        sl = [slice(None)] * 3
        parts = []
        for s in (0, 1, 2):
            sl[axis] = slice(s, s + n)
            parts.append(p[tuple(sl)])
        out = op(op(parts[0], parts[1]), parts[2])
    return out


def _block_reduce(a: np.ndarray, b: int, op) -> np.ndarray:
    pad = [(0, (-s) % b) for s in a.shape]
    a = np.pad(a, pad, mode="edge")
    nx, ny, nz = (s // b for s in a.shape)
    return op.reduce(op.reduce(op.reduce(a.reshape(nx, b, ny, b, nz, b), axis=5), axis=3), axis=1)


class Voxels:
    """What a field standing for a regular grid answers from the grid's geometry alone (``dims``,
    ``spacing``, ``origin``, ``length_units``): its scene's defaults and its description. Mixed into
    :class:`GridField` and :class:`~fieldscope.fields.NeuralField`, so the two draw with one scene."""

    def default_unit_distance(self) -> float:
        return float(4.0 * self.spacing.mean())

    def default_step(self) -> float:
        return float(0.5 * self.spacing.min())

    def voxel_description(self) -> dict:
        return {
            "dims": [int(x) for x in self.dims],
            "spacing": [float(x) for x in self.spacing],
            "origin": [float(x) for x in self.origin],
            "length_units": self.length_units,
        }


class GridField(Voxels, Field):
    """A scalar field on a regular grid of cell-centred voxels.

    Voxel (i, j, k) is centred at ``origin + (i + ½, j + ½, k + ½) · spacing``; the bounds are
    [``origin``, ``origin + dims · spacing``].

    Parameters
    ----------
    values : array_like, shape (nx, ny, nz)
        Values indexed ``[x, y, z]``, in ``units``; any real dtype (stored as float32 on the device), all
        finite.
    spacing : array_like of 3 float
        Voxel size along x, y, z in field length units (> 0).
    origin : array_like of 3 float
        Lower corner of the grid's bounds in field length units.
    name : str
        Name of the value (what ``--field`` selects).
    units : str
        Units of the value (the file's, e.g. ``"g/cm**3"``; ``""`` when unknown).
    length_units : str
        Units of ``spacing`` and ``origin`` (``""`` when unknown).
    source : str, optional
        The file the grid came from, for messages.
    meta : dict, optional
        What the reader knows besides (shown by :meth:`describe`).

    Raises
    ------
    fieldscope.errors.DataError
        ``values`` is not 3-D, has an empty axis, is not real or holds NaN/inf.
    fieldscope.errors.InvalidParameterError
        ``spacing`` is not positive, or the bounds are not finite.
    fieldscope.errors.ResourceError
        The grid, with its one-voxel padding, has 2³¹ voxels or more.
    """

    kind = "grid"

    def __init__(
        self,
        values,
        spacing=(1.0, 1.0, 1.0),
        origin=(0.0, 0.0, 0.0),
        name="value",
        units="",
        length_units="",
        source: str | None = None,
        meta: dict | None = None,
    ):
        values = np.asarray(values)
        if values.ndim != 3:
            raise DataError(f"a grid must be 3-D (got shape {values.shape})")
        if min(values.shape) < 1:
            raise DataError(f"grid has an empty axis (shape {values.shape})")
        if not np.issubdtype(values.dtype, np.number) or np.issubdtype(values.dtype, np.complexfloating):
            raise DataError(f"grid values must be real numbers (got dtype {values.dtype})")
        if np.issubdtype(values.dtype, np.floating):
            bad = int(np.count_nonzero(~np.isfinite(values)))
            if bad:
                raise DataError(f"grid '{name}' has {bad} NaN/inf values; mask or fill them first")
        if np.prod(np.array(values.shape, dtype=np.int64) + 2) >= 2**31:
            raise ResourceError(
                f"grid {'x'.join(map(str, values.shape))} has more than 2^31 voxels: downsample it or split it"
            )
        spacing = np.asarray(spacing, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(spacing)) or np.any(spacing <= 0):
            raise InvalidParameterError(f"voxel spacing must be positive (got {spacing.tolist()})")
        origin = np.asarray(origin, dtype=np.float64).reshape(3)
        with np.errstate(over="ignore", invalid="ignore"):  # refused just below
            bounds = np.stack([origin, origin + np.array(values.shape) * spacing])
        if not np.all(np.isfinite(bounds)):
            raise InvalidParameterError(
                f"grid origin {origin.tolist()} and spacing {spacing.tolist()} give non-finite bounds"
            )
        self.values = values
        self.spacing = spacing
        self.origin = origin
        self.dims = np.array(values.shape, dtype=np.int64)
        self.bounds = bounds
        self.name, self.units, self.length_units = name, units, length_units
        self.source = source
        self.meta = dict(meta or {})
        self._device_values: dict[str, wp.array] = {}
        self._macro: tuple[np.ndarray, np.ndarray] | None = None
        self._sample: np.ndarray | None = None

    def sample_values(self) -> np.ndarray:
        if self._sample is None:
            flat = self.values.reshape(-1)
            stride = max(1, flat.size // 4_000_000)  # percentiles from ≤ 4 M voxels, deterministically
            self._sample = np.asarray(flat[::stride], dtype=np.float64)
        return self._sample

    def sample_positions(self) -> np.ndarray:
        flat = np.arange(0, self.values.size, max(1, self.values.size // 4_000_000))
        index = np.stack(np.unravel_index(flat, self.values.shape), axis=1)
        return self.origin + (index + 0.5) * self.spacing

    def value_range(self) -> tuple[float, float]:
        return float(self.values.min()), float(self.values.max())

    def describe(self) -> dict:
        d = super().describe()
        d.update(self.voxel_description(), dtype=str(self.values.dtype))
        d.update(self.meta)
        return d

    def sidecar(self) -> dict:
        """The JSON sidecar that reads this grid back from a ``.npy`` (:mod:`fieldscope.io.grid_formats`):
        spacing, origin, field, units and length units."""
        return {
            "spacing": [float(x) for x in self.spacing],
            "origin": [float(x) for x in self.origin],
            "field": self.name,
            "units": self.units,
            "length_units": self.length_units,
        }

    # ------------------------------------------------------------------ macrocells
    def macrocells(self) -> tuple[np.ndarray, np.ndarray]:
        """The macrocells of empty-space skipping (Levoy 1990), computed once.

        Returns
        -------
        lo, hi : numpy.ndarray
            Per brick of 8³ voxels (:data:`BRICK` per side; shape ⌈dims / 8⌉, float32, in ``units``): the minimum and
            maximum of the values a sample inside the brick can interpolate (the brick plus a one-voxel
            apron).
        """
        if self._macro is None:
            v = self.values.astype(np.float32, copy=False)
            lo = _block_reduce(_dilate(v, np.minimum), BRICK, np.minimum)
            hi = _block_reduce(_dilate(v, np.maximum), BRICK, np.maximum)
            self._macro = (lo, hi)
        return self._macro

    # ------------------------------------------------------------------ device
    def device_bytes(self) -> int:
        return int(np.prod(self.dims + 2)) * 4 + int(np.prod(-(-self.dims // BRICK)))

    def device_values(self, device: str) -> wp.array:
        """The values on ``device``, uploaded once.

        Parameters
        ----------
        device : str
            Warp device, ``cpu`` or ``cuda:N``.

        Returns
        -------
        warp.array
            Flat float32 copy of the values padded by one edge voxel on every side, x slowest.
        """
        if device not in self._device_values:
            host = np.pad(np.asarray(self.values, dtype=np.float32), [(1, 1)] * 3, mode="edge")
            self._device_values[device] = wp.array(host.reshape(-1), dtype=wp.float32, device=device)
        return self._device_values[device]

    def sampler_key(self, request: DeviceRequest | None = None) -> tuple[str, str]:
        """The :data:`fieldscope.fields.SAMPLERS` entry drawing this field with ``request.interpolation``."""
        return ("grid", (request or DeviceRequest()).interpolation)

    def device_arg(self, device: str, request: DeviceRequest | None = None) -> GridData:
        """The device struct (values uploaded once); with ``request.transfer``, the bricks that transfer
        function makes transparent are flagged empty (empty-space skipping)."""
        transfer = (request or DeviceRequest()).transfer
        lo, hi = self.macrocells()
        return grid_struct(self.device_values(device), self.dims, self.spacing, self.origin, lo, hi, transfer, device)


def grid_struct(
    values: wp.array, dims, spacing, origin, lo: np.ndarray, hi: np.ndarray, transfer, device: str
) -> GridData:
    """A :class:`GridData` over ``values`` (padded, flat) for a grid of ``dims`` voxels, with the bricks
    whose macrocell range [``lo``, ``hi``] ``transfer`` makes transparent flagged empty (none without one).
    A field that is not held as voxels (the neural field) passes a placeholder for ``values`` and uses the
    rest: the geometry and the flags."""
    dims = np.asarray(dims, np.int64)
    spacing = np.asarray(spacing, np.float64)
    origin = np.asarray(origin, np.float64)
    g = GridData()
    g.values = values
    nx, ny, nz = (int(x) + 2 for x in dims)
    g.stride_y = nz
    g.stride_x = ny * nz
    g.origin = wp.vec3(*origin)
    g.spacing = wp.vec3(*spacing)
    g.inv_spacing = wp.vec3(*(1.0 / spacing))
    g.dims = wp.vec3i(*(int(x) for x in dims))
    g.lo = wp.vec3(*origin)
    g.hi = wp.vec3(*(origin + dims * spacing))
    g.brick = BRICK
    flags = np.zeros(lo.shape, dtype=np.uint8)
    if transfer is not None:
        flags = transfer.is_transparent(lo, hi).astype(np.uint8)
    g.empty = wp.array(flags, dtype=wp.uint8, device=device)
    return g

"""The neural field: a scalar field held as a trained network (:mod:`fieldscope.neural.hashgrid`) and
evaluated wherever it is sampled, with no grid of values in memory.

It keeps the geometry of the grid it was trained on (dimensions, spacing, origin: the network's [0, 1]³
spans the grid's bounds, voxel centre i at (i + ½) / n as in training), its value range (the network gives
values normalised to it) and the macrocells stored with it, so the grid ray marcher
(:mod:`fieldscope.render.integrators.grid_march`) walks it brick by brick like a grid, skipping the bricks
the transfer function makes transparent, and evaluates the network at each sample it draws. It registers a
point sampler too (``("neural", "network")``), so projections, MIP and point queries work on it as on
every field.
"""

# No "from __future__ import annotations": Warp evaluates struct annotations.

import numpy as np
import warp as wp

from ..device import launch, resolve
from ..neural.hashgrid import Layout, Network, evaluate, evaluate_kernel, network
from .base import DeviceRequest, Field, register_samplers
from .grid import GridData, GridField, Voxels, grid_struct, to_voxel

#: Most voxel centres :meth:`NeuralField.sample_values` evaluates for the value distribution.
SAMPLE_POINTS = 1 << 20


@wp.struct
class NeuralData:
    """Device view of a neural field: its network, the grid geometry and empty bricks (``grid``; its values
    unused) and the value range the network's output is scaled to."""

    net: Network
    grid: GridData
    inv_dims: wp.vec3
    lo: float
    span: float


@wp.func
def network_at_voxel(d: NeuralData, c: wp.vec3) -> float:
    """The field's value at voxel-space point ``c`` (voxel i spans [i, i + 1))."""
    return d.lo + d.span * evaluate(d.net, wp.cw_mul(c, d.inv_dims))


@wp.func
def sample_network(d: NeuralData, p: wp.vec3) -> float:
    """The field's value at world point ``p``."""
    return network_at_voxel(d, to_voxel(d.grid, p))


@wp.func
def network_bounds(d: NeuralData):
    return d.grid.lo, d.grid.hi


register_samplers("neural", {"network": (NeuralData, sample_network, network_bounds)})


class NeuralField(Voxels, Field):
    """A scalar field held as a network trained on a grid (or on a field's samples over a grid's box).

    Parameters
    ----------
    params : numpy.ndarray
        The network's float32 parameters (:class:`~fieldscope.neural.hashgrid.Layout` ``layout``).
    layout : Layout
        Table size and resolutions of the encoding.
    dims, spacing, origin : array_like of 3
        The grid it stands for: voxels, voxel size and lower corner (``length_units``).
    value_range : (float, float)
        The range its output 0 … 1 is scaled to, in ``units``.
    macrocells : (numpy.ndarray, numpy.ndarray)
        Each brick's min and max (:data:`fieldscope.fields.grid.BRICK` voxels a side), covering the network's
        values there.
    name, units, length_units, source, meta
        As :class:`~fieldscope.fields.GridField`.
    """

    kind = "neural"

    def __init__(self, params, layout: Layout, dims, spacing, origin, value_range, macrocells, name="value",
                 units="", length_units="", source=None, meta=None):  # fmt: skip
        self.params = np.asarray(params, np.float32)
        self.layout = layout
        self.dims = np.asarray(dims, np.int64)
        self.spacing = np.asarray(spacing, np.float64)
        self.origin = np.asarray(origin, np.float64)
        self.bounds = np.stack([self.origin, self.origin + self.dims * self.spacing])
        self.range = (float(value_range[0]), float(value_range[1]))
        self._macro = tuple(np.asarray(m, np.float32) for m in macrocells)
        self.name, self.units, self.length_units = name, units, length_units
        self.source = source
        self.meta = dict(meta or {})
        self._device: dict = {}
        self._sample: np.ndarray | None = None

    # ------------------------------------------------------------------ host
    def macrocells(self) -> tuple[np.ndarray, np.ndarray]:
        return self._macro

    def voxel_centres(self, stride: int = 1) -> np.ndarray:
        """Every ``stride``-th voxel centre (flat order, x slowest) in the network's [0, 1]³, float32."""
        flat = np.arange(0, int(np.prod(self.dims)), stride)
        index = np.stack(np.unravel_index(flat, tuple(self.dims)), axis=1)
        return ((index + 0.5) / self.dims).astype(np.float32)

    def values_at(self, points: np.ndarray, device: str = "auto") -> np.ndarray:
        """The field at ``points`` in the network's [0, 1]³ ((n, 3)), in ``units`` (float32; all cores)."""
        device = resolve(device)
        pts = wp.array(np.ascontiguousarray(points, np.float32), dtype=wp.vec3, device=device)
        out = wp.zeros(len(pts), dtype=wp.float32, device=device)
        launch(evaluate_kernel(), len(pts), [self._net(device), pts, out], device)
        lo, hi = self.range
        return (lo + (hi - lo) * out.numpy()).astype(np.float32)

    def decoded(self, device: str = "auto") -> GridField:
        """The grid of the network's values at the voxel centres (what ``fieldscope decompress`` writes)."""
        values = np.empty(int(np.prod(self.dims)), np.float32)
        chunk = 1 << 22  # bounded staging (16 M voxels would take 200 MB of points at once)
        for start in range(0, values.size, chunk):
            index = np.stack(np.unravel_index(np.arange(start, min(start + chunk, values.size)), tuple(self.dims)), 1)
            values[start : start + len(index)] = self.values_at((index + 0.5) / self.dims, device)
        return GridField(values.reshape(tuple(self.dims)), self.spacing, self.origin, self.name, self.units,
                         self.length_units, self.source, self.meta)  # fmt: skip

    def _sample_stride(self) -> int:
        return max(1, int(np.prod(self.dims)) // SAMPLE_POINTS)

    def sample_values(self) -> np.ndarray:
        if self._sample is None:
            self._sample = self.values_at(self.voxel_centres(self._sample_stride())).astype(np.float64)
        return self._sample

    def sample_positions(self) -> np.ndarray:
        return self.origin + self.voxel_centres(self._sample_stride()) * self.dims * self.spacing

    def value_range(self) -> tuple[float, float]:
        return self.range

    def describe(self) -> dict:
        d = super().describe()
        d.update(self.voxel_description(), parameters=int(self.layout.size))
        d.update(self.meta)
        return d

    # ------------------------------------------------------------------ device
    def _net(self, device: str) -> Network:
        if device not in self._device:
            self._device[device] = network(wp.array(self.params, dtype=wp.float32, device=device), self.layout, device)
        return self._device[device]

    def device_bytes(self) -> int:
        return self.params.nbytes + self._macro[0].size

    def sampler_key(self, request: DeviceRequest | None = None) -> tuple[str, str]:
        return ("neural", "network")

    def device_arg(self, device: str, request: DeviceRequest | None = None) -> NeuralData:
        """The device struct; with ``request.transfer``, the bricks whose stored range that transfer function
        makes transparent are flagged empty (empty-space skipping)."""
        transfer = (request or DeviceRequest()).transfer
        placeholder = wp.zeros(1, dtype=wp.float32, device=device)
        lo, hi = self._macro
        d = NeuralData()
        d.net = self._net(device)
        d.grid = grid_struct(placeholder, self.dims, self.spacing, self.origin, lo, hi, transfer, device)
        d.inv_dims = wp.vec3(*(1.0 / self.dims))
        d.lo = self.range[0]
        d.span = self.range[1] - self.range[0]
        return d

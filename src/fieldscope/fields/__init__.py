"""Fields: things that answer "what is the scalar value here?" on the device.

Each field kind lives in its own module with the interface of :mod:`.base` (:class:`~.base.Field`: bounds,
value range, histogram, :meth:`~.base.Field.device_arg` for a :class:`~.base.DeviceRequest`) and registers
its device samplers in :data:`SAMPLERS`: ``(kind, variant) -> (device struct, sampler @wp.func, bounds
@wp.func)``, where the variant is the grid interpolation, the SPH kernel, the Voronoi reconstruction or the neural
field's network.
Integrators are kernel factories over these entries, so one source serves every field kind and device
(:mod:`.base` says how one plugs in). :func:`.convert.convert` turns a field into the kind a renderer draws.
"""

from . import convert
from .base import SAMPLERS, DeviceRequest, Field
from .grid import GridField
from .neural import NeuralField
from .sheet import SheetField
from .sph import SphField
from .voronoi import VoronoiField

__all__ = [
    "SAMPLERS",
    "DeviceRequest",
    "Field",
    "GridField",
    "NeuralField",
    "SheetField",
    "SphField",
    "VoronoiField",
    "convert",
]

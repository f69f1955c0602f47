"""Fields: things that answer "what is the scalar value here?" on the device.

Each field kind lives in its own module with the same small interface (:class:`~.base.Field`) and registers
its device samplers in :data:`SAMPLERS`: ``(kind, variant) -> (device struct, sampler @wp.func, bounds
@wp.func)``, where the variant is the grid interpolation or the SPH kernel. Integrators are kernel
factories over these entries, so one source serves every field kind and device.
"""

from .base import Field
from .grid import SAMPLERS as _GRID
from .grid import GridField
from .sph import SAMPLERS as _SPH
from .sph import SphField
from .voronoi import SAMPLERS as _VORONOI
from .voronoi import VoronoiField

SAMPLERS = {
    **{("grid", k): v for k, v in _GRID.items()},
    **{("sph", k): v for k, v in _SPH.items()},
    **{("voronoi", k): v for k, v in _VORONOI.items()},
}

__all__ = ["SAMPLERS", "Field", "GridField", "SphField", "VoronoiField"]

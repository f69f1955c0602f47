"""fieldscope: emission–absorption volume rendering of scalar fields, on and off grids.

The public API::

    import fieldscope as fs
    field = fs.load("vis_male_128x256x256_uint8.raw")
    scene = fs.Scene(transfer=fs.TransferFunction(colormap="bone"), camera=fs.Camera(azimuth=30))
    result = fs.render(scene, field=field)
    result.save("head.png")
"""

from __future__ import annotations

from .errors import FieldscopeError
from .io import describe, load
from .metrics import compare
from .render.camera import Camera
from .render.renderer import RenderResult, render
from .render.transfer import TransferFunction
from .scene import DataSource, RenderSettings, Scene

__version__ = "0.1.0"

__all__ = [
    "Camera",
    "DataSource",
    "FieldscopeError",
    "RenderResult",
    "RenderSettings",
    "Scene",
    "TransferFunction",
    "compare",
    "describe",
    "explore",
    "load",
    "render",
]


def __getattr__(name: str):
    # The explorer's web stack (FastAPI, uvicorn) loads only when it is used.
    if name == "explore":
        from .app.server import explore

        return explore
    raise AttributeError(f"module 'fieldscope' has no attribute '{name}'")

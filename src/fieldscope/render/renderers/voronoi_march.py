"""``voronoi-nearest`` and ``voronoi-linear``: ray marching the nearest-cell or the Arepo-style linear
reconstruction of Voronoi cells (:mod:`..integrators.voronoi_march`; slices through the scalar kernel).

One module for both: they are one integrator over two reconstructions of the cells.
"""

from __future__ import annotations

from typing import Literal

from ...fields.base import DeviceRequest
from .base import Plan, Renderer, RendererOptions, Target, register

MODES = ("dvr", "mip", "projection", "slice")


class VoronoiNearestOptions(RendererOptions):
    name: Literal["voronoi-nearest"] = "voronoi-nearest"


class VoronoiLinearOptions(RendererOptions):
    name: Literal["voronoi-linear"] = "voronoi-linear"


def _prepare(linear: bool):
    def prepare(scene, field, options, target: Target) -> Plan:
        from ..integrators.projection import scalar_kernel
        from ..integrators.voronoi_march import voronoi_kernel

        r = scene.render
        cam = scene.camera.params(r.width, r.height)
        cells = field.device_arg(target.device, DeviceRequest(linear=linear))
        if r.mode == "slice":
            return Plan(
                kernel=scalar_kernel("voronoi", "linear" if linear else "nearest", "slice"), inputs=[cam, cells]
            )
        tf = scene.transfer.params(target.device, step=r.step)
        return Plan(kernel=voronoi_kernel("march", r.mode), inputs=[cam, cells, tf])

    return prepare


NEAREST = register(
    Renderer(
        name="voronoi-nearest",
        kinds=("voronoi",),
        modes=MODES,
        options=VoronoiNearestOptions,
        prepare=_prepare(False),
        summary="Voronoi cells: ray marching the nearest-cell (piecewise constant) reconstruction",
        rank=21,
        marching=("dvr", "mip", "projection"),
    )
)
LINEAR = register(
    Renderer(
        name="voronoi-linear",
        kinds=("voronoi",),
        modes=MODES,
        options=VoronoiLinearOptions,
        prepare=_prepare(True),
        summary="Voronoi cells: ray marching Arepo's linear reconstruction (slope-limited gradients)",
        rank=22,
        marching=("dvr", "mip", "projection"),
    )
)

"""``voronoi-nearest`` and ``voronoi-linear``: ray marching the nearest-cell or the Arepo-style linear
reconstruction of Voronoi cells (:mod:`..integrators.voronoi_march`; slices through the scalar kernel).

One module for both: they are one integrator over two reconstructions of the cells.
"""

from __future__ import annotations

from typing import Literal

from ...fields.base import DeviceRequest
from .base import Plan, Renderer, RendererOptions, Target, register, transfer_params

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
        tf = transfer_params(scene, target.device)
        return Plan(kernel=voronoi_kernel("march", r.mode), inputs=[cam, cells, tf])

    return prepare


def _renderer(name: str, options: type[RendererOptions], linear: bool, summary: str, rank: int) -> Renderer:
    return register(
        Renderer(
            name=name,
            kinds=("voronoi",),
            modes=MODES,
            options=options,
            prepare=_prepare(linear),
            summary=summary,
            rank=rank,
            marching=("dvr", "mip", "projection"),
        )
    )


NEAREST = _renderer(
    "voronoi-nearest",
    VoronoiNearestOptions,
    False,
    "Voronoi cells: ray marching the nearest-cell (piecewise constant) reconstruction",
    21,
)
LINEAR = _renderer(
    "voronoi-linear",
    VoronoiLinearOptions,
    True,
    "Voronoi cells: ray marching Arepo's linear reconstruction (slope-limited gradients)",
    22,
)

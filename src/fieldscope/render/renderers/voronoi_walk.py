"""``voronoi-walk``: the exact walk through Voronoi cells, face to face (:mod:`..integrators.voronoi_march`)."""

from __future__ import annotations

from typing import Literal

from .base import Plan, Renderer, RendererOptions, Target, register, transfer_params


class VoronoiWalkOptions(RendererOptions):
    name: Literal["voronoi-walk"] = "voronoi-walk"


def prepare(scene, field, options, target: Target) -> Plan:
    from ..integrators.voronoi_march import voronoi_kernel

    r = scene.render
    cam = scene.camera.params(r.width, r.height)
    cells = field.device_arg(target.device)
    tf = transfer_params(scene, target.device)
    return Plan(kernel=voronoi_kernel("walk", r.mode), inputs=[cam, cells, tf])


RENDERER = register(
    Renderer(
        name="voronoi-walk",
        kinds=("voronoi",),
        modes=("dvr", "mip", "projection"),
        options=VoronoiWalkOptions,
        prepare=prepare,
        summary="Voronoi cells (e.g. Arepo gas): the exact walk through the faces, each cell's value over its "
        "chord; the default for cells",
        rank=20,
    )
)

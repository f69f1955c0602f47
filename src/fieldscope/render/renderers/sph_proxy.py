"""``sph-proxy``: Voronoi cells drawn as SPH particles of support H = 2 (3V / 4π)^(1/3) — yt's convention
for Arepo data, offered for comparison — by the SPH renderer each mode defaults to."""

from __future__ import annotations

from typing import Literal

from ...fields import convert
from .base import Plan, Renderer, RendererOptions, Target, register


class SphProxyOptions(RendererOptions):
    name: Literal["sph-proxy"] = "sph-proxy"


def _sph_renderer(mode: str):
    from . import default_for

    return default_for("sph", mode)


def prepare(scene, particles, options, target: Target) -> Plan:
    r = _sph_renderer(scene.render.mode)
    return r.prepare(scene, particles, r.options().resolved(scene, particles), target)


def check(scene, particles, options) -> None:
    r = _sph_renderer(scene.render.mode)
    if r.check is not None:
        r.check(scene, particles, r.options())


RENDERER = register(
    Renderer(
        name="sph-proxy",
        kinds=("voronoi",),
        modes=("dvr", "mip", "projection", "slice"),
        options=SphProxyOptions,
        prepare=prepare,
        summary="Voronoi cells as SPH particles (yt's convention H = 2 (3V/4π)^(1/3)), for comparison",
        rank=60,
        marching=("dvr", "mip"),
        check=check,
        adapt=lambda cells: convert.convert(cells, ("sph",)),
    )
)

"""``projection``: maximum intensity projection, line integral and slices of any field's sampler
(:mod:`..integrators.projection`)."""

from __future__ import annotations

from typing import Literal

from ...fields import SAMPLERS, DeviceRequest
from .base import Plan, Renderer, RendererOptions, Target, register


class ProjectionOptions(RendererOptions):
    name: Literal["projection"] = "projection"


def prepare(scene, field, options, target: Target) -> Plan:
    from ..integrators.projection import scalar_kernel

    r = scene.render
    cam = scene.camera.params(r.width, r.height)
    request = DeviceRequest(interpolation=r.interpolation)
    return Plan(
        kernel=scalar_kernel(*field.sampler_key(request), r.mode),
        inputs=[cam, field.device_arg(target.device, request)],
    )


RENDERER = register(
    Renderer(
        name="projection",
        kinds=tuple(sorted({k for k, _ in SAMPLERS})),
        modes=("mip", "projection", "slice"),
        options=ProjectionOptions,
        prepare=prepare,
        summary="any field: maximum intensity, line integral (midpoint rule on the ray step) or slice of its sampler",
        rank=40,
        marching=("mip", "projection"),
    )
)

"""``grid_march``: emission–absorption ray marching through a regular grid (:mod:`..integrators.grid_march`)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from ...fields.base import DeviceRequest
from .base import Plan, Renderer, RendererOptions, Target, register


class GridMarchOptions(RendererOptions):
    name: Literal["grid_march"] = "grid_march"
    skip_empty: bool = Field(
        True,
        description="empty-space skipping: jump over macrocells the transfer function makes transparent "
        "(the image is unchanged)",
        json_schema_extra={"cli": "--no-skip-empty"},
    )


def prepare(scene, field, options, target: Target) -> Plan:
    from ..integrators.grid_march import grid_dvr_kernel

    r = scene.render
    skip = options.skip_empty
    request = DeviceRequest(interpolation=r.interpolation, transfer=scene.transfer if skip else None)
    data = field.device_arg(target.device, request)
    tf = scene.transfer.params(target.device, step=r.step)
    cam = scene.camera.params(r.width, r.height)
    _, variant = field.sampler_key(request)  # the grid's interpolation, or the neural field's network
    return Plan(kernel=grid_dvr_kernel(variant, skip), inputs=[cam, data, tf])


RENDERER = register(
    Renderer(
        name="grid_march",
        kinds=("grid", "neural"),
        modes=("dvr",),
        options=GridMarchOptions,
        prepare=prepare,
        summary="regular grids: trilinear (or nearest) ray marching with empty-space skipping; neural fields: "
        "the network at every sample",
        rank=5,
        marching=("dvr",),
    )
)

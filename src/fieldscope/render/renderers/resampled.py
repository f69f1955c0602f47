"""``resampled``: SPH particles resampled exactly onto a grid (kernel-volume integrals,
:mod:`fieldscope.resample.sph_grid`), then drawn by the grid renderers — Piochowiak et al.'s "volume
resampling" baseline, and the way to MIP and slice particles."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from . import grid_march, projection
from .base import Plan, Renderer, RendererOptions, Target, register


class ResampledOptions(RendererOptions):
    name: Literal["resampled"] = "resampled"
    grid: int = Field(
        256, ge=8, le=4096, description="voxels along the longest side", json_schema_extra={"cli": "--resample-grid"}
    )


def check(scene, field, options: ResampledOptions) -> None:
    # The grid's own refusal names the outliers, a truer reason than a step count.
    from ...resample.sph_grid import check_spread

    check_spread(field, options.grid)


def resampled(field, n: int, dev: str):
    """The field's exact resampling to ``n`` voxels along its longest side (cached on the field)."""
    from ...resample.sph_grid import resample

    key = ("resample", field.name, n, dev)
    field.forget(lambda k: k[0] == "resample" and k != key)
    return field.prepared("resample", key, lambda: resample(field, n, "exact", dev))


def prepare(scene, field, options: ResampledOptions, target: Target) -> Plan:
    grid = resampled(field, options.grid, target.device)
    if scene.render.mode == "dvr":
        plan = grid_march.prepare(scene, grid, grid_march.GridMarchOptions(), target)
    else:
        plan = projection.prepare(scene, grid, projection.ProjectionOptions(), target)
    plan.field = grid
    return plan


def _grid_bytes(field, options: ResampledOptions, device: str) -> int:
    from ...resample.sph_grid import deposit_bytes

    return deposit_bytes(field, options.grid, device)


RENDERER = register(
    Renderer(
        name="resampled",
        kinds=("sph",),
        modes=("dvr", "mip", "projection", "slice"),
        options=ResampledOptions,
        prepare=prepare,
        summary="SPH → grid (exact kernel-volume integrals), then the grid renderer",
        rank=12,
        marching=("dvr", "mip", "projection"),
        check=check,
        memory=lambda scene, field, options, device: _grid_bytes(field, options, device),
    )
)

"""``exact``: SPH volume rendering summing every particle at every sample (the stochastic renderer's
cell-table walk at p = 1, :mod:`..integrators.sph_stochastic`), and the exact pixel-averaged SPH projection
(:mod:`..integrators.sph_projection`)."""

from __future__ import annotations

from typing import Literal

import numpy as np
import warp as wp

from ...errors import InvalidParameterError
from .base import Plan, Renderer, RendererOptions, Target, register
from .stochastic import stochastic_plan


class ExactOptions(RendererOptions):
    name: Literal["exact"] = "exact"


def prepare(scene, field, options, target: Target) -> Plan:
    r = scene.render
    if r.mode == "projection" and scene.camera.projection != "ortho":
        return _ray_columns(scene, field, target)
    if r.mode == "projection":
        return Plan(draw=lambda film: _project(scene, field, target, film))
    # The cell-table walk at p = 1 (every particle, weight 1), one transfer function or one per phase. It
    # replaced the hash-grid walk (sph_march): 71 s against 16 s a frame on 10^7 particles, 34 s against 22 s
    # on supports spanning 3.5 decades, though there the hash grid held 58 MiB against the dense cell tables'
    # 370 MiB (10^6 particles; benchmarks/bench_sph_exact.py, CPU).
    return stochastic_plan(scene, field, target, "none", 1.0, 1.0)


def _ray_columns(scene, field, target: Target) -> Plan:
    """The column along each ray of a perspective, fisheye or equirect view: the line integral of the SPH
    density (the midpoint rule on the ray step, :mod:`..integrators.projection`). A pixel's value is the mean
    over its solid angle, which ``render.frames`` jittered rays per pixel estimate (one: its centre ray)."""
    from .projection import ProjectionOptions
    from .projection import prepare as columns

    if field.name not in ("density", "masses"):
        raise InvalidParameterError(
            f"the mass-weighted projection of '{field.name}' needs an orthographic camera (--camera ortho); "
            "a perspective, fisheye or 360° view projects the density"
        )
    return columns(scene, field, ProjectionOptions(), target)


def _project(scene, field, target: Target, film) -> None:
    """Exact pixel-averaged SPH projection: column density, or the mass-weighted mean of an attribute."""
    from ..integrators.sph_projection import project

    r = scene.render
    dev, cam = target.device, scene.camera
    common = dict(preset=r.preset, cancel=target.cancel, clip=target.clip)
    mass = project(field, cam, r.width, r.height, dev, **common)
    if field.name in ("density", "masses"):
        image = mass
    else:
        num = project(field, cam, r.width, r.height, dev, field.name, **common)
        image = np.where(mass > 0, num / np.maximum(mass, 1e-38), np.nan)
    film.accum = wp.array(image.astype(np.float32).ravel(), dtype=wp.float32, device=dev)
    film.frames = 1


def _memory(scene, field, device: str) -> int:
    from .. import memory

    r = scene.render
    if r.mode == "projection":
        weighted = 0 if field.name in ("density", "masses") else 4 * len(field.positions)  # m × the attribute
        return memory.projection_bytes(field, r.width, r.height, device) + weighted
    from .stochastic import table_axis

    return memory.cell_table_bytes(field, table_axis(scene))


RENDERER = register(
    Renderer(
        name="exact",
        kinds=("sph",),
        modes=("dvr", "projection"),
        options=ExactOptions,
        prepare=prepare,
        summary="SPH: every particle at every sample (DVR), the exact pixel-averaged column (projection)",
        rank=10,
        preferred=(("sph", "projection"),),
        marching=("dvr",),
        phases=True,
        memory=lambda scene, field, options, device: _memory(scene, field, device),
    )
)

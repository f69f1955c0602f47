"""``stochastic``: SPH volume rendering that sums a random subset of the particles at each step
(Piochowiak, Rapp & Dachsbacher, CGF 2020; :mod:`..integrators.sph_stochastic`).

The subset's probabilities p_min ≤ p ≤ p_max come from the preset unless given (:data:`PRESETS`); the
per-cell importance p_i is computed once per field, view axis and transfer functions and reused from frame
to frame (a viewer orbiting with one transfer function pays it once).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import warp as wp
from pydantic import Field

from ...errors import InvalidParameterError
from ..transfer import phase_params
from .base import Plan, Renderer, RendererOptions, Target, register

#: (p_min, p_max) of the presets (the ray step stays the quality step, so presets trade noise for time
#: against the same exact image). Measured on the 1 M-particle bubble at 512², CPU
#: (benchmarks/bench_stochastic.py, README): fast 12.5× faster than no sampling at RMSE 2.0 on the 0–255
#: scale, quality 4.2× at RMSE 0.7; at equal time 0.46× and 0.48× the RMSE of uniform subsampling.
PRESETS = {"exact": (1.0, 1.0), "quality": (0.0005, 1.0), "fast": (0.0005, 0.06)}


class StochasticOptions(RendererOptions):
    name: Literal["stochastic"] = "stochastic"
    sampling: Literal["importance", "uniform"] = Field(
        "importance",
        description="importance (p from visibility and data entropy, Piochowiak et al. Eq. 4) or uniform "
        "(p = pmax everywhere: the paper's equal-time baseline)",
    )
    p_min: float | None = Field(
        None,
        gt=0,
        le=1,
        description="lowest sampling probability, where the data is simple or hidden (default: the preset's)",
        json_schema_extra={"cli": "--pmin"},
    )
    p_max: float | None = Field(
        None,
        gt=0,
        le=1,
        description="highest sampling probability, at interfaces in plain view (default: the preset's)",
        json_schema_extra={"cli": "--pmax"},
    )

    preset_fields = ("p_min", "p_max")

    def resolved(self, scene, field) -> StochasticOptions:
        p_min, p_max = PRESETS[scene.render.preset]
        p_max = p_max if self.p_max is None else self.p_max
        p_min = min(p_min, p_max) if self.p_min is None else self.p_min
        if p_min > p_max:
            raise InvalidParameterError(f"p_min ({p_min:g}) must not exceed p_max ({p_max:g})")
        return self.model_copy(update=dict(p_min=p_min, p_max=p_max))

    def step_preset(self, preset: str) -> str:
        return "quality"  # presets set the probabilities; the step stays that of the exact image


def stochastic_plan(scene, field, target: Target, sampling: str, p_min: float, p_max: float) -> Plan:
    """The stochastic kernel's plan (``sampling="none"``: every particle, the exact sum) with the
    preprocessing seconds (cell tables, once per field; importance, per render)."""
    from ...sph import cellgrid, importance
    from ..integrators.sph_stochastic import SAMPLING, StochasticParams, stochastic_dvr_kernel

    r = scene.render
    dev = target.device
    axis = table_axis(scene)
    table, table_seconds = cellgrid.cell_table(field, axis)
    cells = cellgrid.cell_data(field, dev, multiphase=bool(scene.phases), shepard=bool(r.normalise), axis=axis)
    transfers = scene.phases or [scene.transfer]
    if sampling == "importance":
        key = (field.name, axis, dev, bool(scene.phases), [tf.model_dump_json() for tf in transfers])
        last = field.__dict__.get("_importance")
        if last is not None and last[0] == key:
            imp, typical, imp_seconds = last[1], last[2], 0.0
        else:
            imp, typical, imp_seconds = importance.compute(table, cells, transfers, dev)
            field._importance = (key, imp, typical)
    else:  # uniform sampling (the paper's baseline) and the exact sum use no per-cell preprocessing
        imp = wp.zeros(1, dtype=wp.float32, device=dev)  # never read (the kernel reads it for importance only)
        typical, imp_seconds = wp.zeros(1, dtype=wp.vec2, device=dev), 0.0
    sp = StochasticParams()
    sp.p_min = float(p_min)
    sp.p_max = float(p_max)
    sp.sampling = SAMPLING[sampling]
    sp.rounding = 0
    evals = wp.zeros(r.width * r.height, dtype=wp.int32, device=dev)
    cam = scene.camera.params(r.width, r.height)
    carry = target.carry
    if carry is None:
        rays = wp.zeros(1, dtype=wp.vec4, device=dev)  # never read
    else:
        rays = wp.array(carry.state.reshape(-1, 4), dtype=wp.vec4, device=dev)

    def finish():
        if carry is not None:  # the state the rays leave the box in, for the box behind
            carry.state[...] = rays.numpy().reshape(carry.state.shape)
        return {"kernel_evaluations": int(evals.numpy().sum(dtype=np.int64))}

    return Plan(
        kernel=stochastic_dvr_kernel(field.sampler_key()),
        inputs=[cam, cells, phase_params(transfers, dev, r.step), imp, typical, sp, evals, rays, int(bool(carry))],
        counters=[evals],
        kept=[rays] if carry is not None else [],
        finish=finish,
        extra={"cell_table_seconds": table_seconds, "importance_seconds": imp_seconds},
    )


def prepare(scene, field, options: StochasticOptions, target: Target) -> Plan:
    return stochastic_plan(scene, field, target, options.sampling, options.p_min, options.p_max)


def table_axis(scene) -> int:
    """The world axis the cell tables' rows run along: the view's main axis, so a piece of a ray spans a few
    long rows."""
    return int(np.argmax(np.abs(scene.camera.frame()[3])))


def _cell_table_bytes(scene, field) -> int:
    from ..memory import cell_table_bytes

    return cell_table_bytes(field, table_axis(scene))


RENDERER = register(
    Renderer(
        name="stochastic",
        kinds=("sph",),
        modes=("dvr",),
        options=StochasticOptions,
        prepare=prepare,
        summary="SPH (Piochowiak et al. 2020): sums a random subset of the particles at each step; --preset "
        "sets how many",
        rank=11,
        marching=("dvr",),
        phases=True,
        memory=lambda scene, field, options, device: _cell_table_bytes(scene, field),
        carries=True,
    )
)

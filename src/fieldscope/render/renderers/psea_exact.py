"""``psea-exact``: the phase-space sheet's exact reference — every tetrahedron event of every pixel, sorted
and composited (:func:`..integrators.psea_plan.exact`); slow, never coarsened."""

from __future__ import annotations

from typing import Literal

from ... import progress
from .base import Plan, Renderer, RendererOptions, Target, march_params, register
from .psea import CULL, column, supersampled


class PseaExactOptions(RendererOptions):
    name: Literal["psea-exact"] = "psea-exact"
    cull: bool = CULL


def prepare(scene, field, options: PseaExactOptions, target: Target) -> Plan:
    extra: dict = {}
    r = scene.render
    if r.mode == "projection":
        return Plan(
            draw=lambda film: column(scene, field, target, film, options.cull, False, extra), finish=lambda: extra
        )

    def draw(film) -> None:
        from ..integrators import psea_plan

        tf = scene.transfer.params(target.device, step=r.step)
        mp = march_params(scene, 0, clip=target.clip)
        streams = field.name == "streams"
        extra["events"] = 0

        def one(cam, p) -> None:
            with progress.stage("sorting events", total=100) as counted:

                def advance(done: float) -> None:  # the fraction of the image's rows done
                    counted.update(round(100 * done) - counted.done)

                extra["events"] += psea_plan.exact(
                    field, cam, p, target.device, tf, mp, film.accum, streams, advance, target.cancel
                )

        supersampled(scene, field, target, film, options.cull, False, extra, one)

    return Plan(draw=draw, finish=lambda: extra)


RENDERER = register(
    Renderer(
        name="psea-exact",
        kinds=("sheet",),
        modes=("dvr", "projection"),
        options=PseaExactOptions,
        prepare=prepare,
        summary="phase-space sheet: every event sorted per pixel (the slow exact reference); reads the dm particles",
        rank=31,
        part="dm",
    )
)

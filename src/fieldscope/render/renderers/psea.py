"""``psea``: dark matter as a phase-space sheet (Kaehler 2018): a k-buffer of the nearest tetrahedron events
per pixel plus log-depth slices for the rest, each slice drawing its events between its nearest and farthest
(:mod:`..integrators.psea`, :mod:`..integrators.psea_plan`); projections are the exact column density. Reads
the ``dm`` particles of a file by default.
"""

from __future__ import annotations

import contextlib
from typing import Literal

from pydantic import Field

from .base import Plan, Renderer, RendererOptions, Target, march_params, register

#: The cull option every sheet renderer has.
CULL = Field(True, description="pair each 64² tile only with the Lagrangian blocks it can see")


class PseaOptions(RendererOptions):
    name: Literal["psea"] = "psea"
    k: int = Field(16, ge=1, le=1024, description="events kept per pixel in the k-buffer")
    # 254 slices fill the 800 MiB a 512² frame at k = 16 was given (psea_plan.kbuffer_bytes): the error falls
    # about as 1 / slices (benchmarks/bench_psea.py).
    voxel_slices: int = Field(
        254,
        ge=1,
        le=4096,
        description="logarithmic depth slices carrying the events beyond the k-buffer (memory 12 bytes per "
        "pixel and slice)",
    )
    lod: bool = Field(
        True,
        description="draw blocks whose cubes are under a pixel from a coarser Lagrangian grid (mass is kept, "
        "sub-pixel multi-stream detail is not)",
    )
    cull: bool = CULL


def sheet_plan(scene, field, target: Target, cull: bool, lod: bool, offset=(0.0, 0.0)):
    """The view's camera (its image shifted by ``offset`` pixels), its work list (block pairs per tile) and
    the facts the result reports about it."""
    import warp as wp

    from ..integrators import psea_plan

    r = scene.render
    cam = scene.camera.params(r.width, r.height)
    cam.offset = wp.vec2(*offset)
    p = psea_plan.plan(field, cam, r.width, r.height, target.device, cull=cull, lod=lod, clip=target.clip)
    return cam, p, {"block_pairs": len(p.pair_tile), "coarse_blocks": int((p.inst_stride > 1).sum())}


def supersampled(scene, field, target: Target, film, cull: bool, lod: bool, extra: dict, draw) -> None:
    """``scene.render.frames`` frames into ``film``, each ``draw(cam, plan)`` adding one rasterised at the
    pixel centres shifted by frame k's :func:`~fieldscope.render.camera.subpixel` offset: their mean is each
    pixel's average over its area (one frame: its centre's ray), as the ray renderers' jittered frames are."""
    from ... import progress
    from ..camera import subpixel

    n = scene.render.frames
    with progress.stage("frames", total=n) if n > 1 else contextlib.nullcontext() as counted:
        for frame in range(n):
            cam, p, facts = sheet_plan(scene, field, target, cull, lod, subpixel(frame))
            extra.update(facts)
            draw(cam, p)
            if counted is not None:
                counted.update()
    film.frames = n


def column(scene, field, target: Target, film, cull: bool, lod: bool, extra: dict) -> None:
    """The exact column density (or the stream count's Σ chord) into ``film``."""
    from ..integrators import psea_plan

    streams = field.name == "streams"

    def draw(cam, p) -> None:
        psea_plan.column(field, cam, p, target.device, film.accum, streams, target.cancel)

    supersampled(scene, field, target, film, cull, lod, extra, draw)


def prepare(scene, field, options: PseaOptions, target: Target) -> Plan:
    extra: dict = {}
    r = scene.render
    if r.mode == "projection":
        return Plan(
            draw=lambda film: column(scene, field, target, film, options.cull, options.lod, extra), finish=lambda: extra
        )

    def draw(film) -> None:
        from ..integrators import psea_plan

        extra.update(k=options.k, voxel_slices=options.voxel_slices)
        tf = scene.transfer.params(target.device, step=r.step)
        mp = march_params(scene, 0, clip=target.clip)
        streams = field.name == "streams"

        def one(cam, p) -> None:
            psea_plan.kbuffer(
                field, cam, p, target.device, tf, mp, film.accum, options.k, options.voxel_slices, streams,
                target.cancel,
            )  # fmt: skip

        supersampled(scene, field, target, film, options.cull, options.lod, extra, one)

    return Plan(draw=draw, finish=lambda: extra)


RENDERER = register(
    Renderer(
        name="psea",
        kinds=("sheet",),
        modes=("dvr", "projection"),
        options=PseaOptions,
        prepare=prepare,
        summary="dark matter as a phase-space sheet (Kaehler 2018): a k-buffer of the nearest tetrahedron "
        "events per pixel plus log-depth slices; reads the dm particles",
        rank=30,
        part="dm",
    )
)

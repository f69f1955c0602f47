"""The render pipeline: scene -> renderer -> field -> resolved defaults -> plan -> frames -> film -> image.

Renderers are plugins (:mod:`fieldscope.render.renderers`); :func:`render` only chains them. All frames of a
render accumulate on the device; the result carries the linear image, the 8-bit picture and the timing.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import os
import time
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path

import numpy as np
import warp as wp

from .. import device as devices
from .. import progress as stages
from ..errors import InvalidParameterError
from ..fields import convert
from ..scene import DataSource, Scene
from . import renderers
from .clip import Carry, Clip
from .film import Film, check_size, rgba_to_rgb8, write_png
from .integrators.common import work_items
from .memory import check_memory
from .renderers import Plan, Renderer, Target
from .renderers.base import march_params

#: What a scalar image holds where a ray misses the data (every field kind, every renderer).
MISS_CONVENTION = {"projection": 0.0, "mip": float("nan"), "slice": float("nan")}

#: Most steps one ray may take: 10⁶ steps resolve 10⁶ voxels along the ray, far past any data this renders.
MAX_STEPS_PER_RAY = 1_000_000


_FIELD_CACHE: dict[str, object] = {}
_FIELD_CACHE_SIZE = 4


def load_field(source: DataSource):
    """Load (and cache, keyed by :func:`fieldscope.io.source_key`) the field a scene names."""
    from .. import io  # the demos' module only for a demo: 0.1 s of every file's render

    if source.path is None and source.region is not None:
        raise InvalidParameterError("a region applies to snapshot files, not to the built-in demos")
    key = io.source_key(source)
    if key not in _FIELD_CACHE:
        if source.path is None:
            from .. import datasets

            f = datasets.load_demo(source.demo, **source.options).select(source.field)
        else:
            extra = {"part": source.part} if source.part else {}
            if source.region is not None:
                extra["region"] = source.region
            f = io.load(source.path, field=source.field, **extra, **source.options)
        while len(_FIELD_CACHE) >= _FIELD_CACHE_SIZE:
            _FIELD_CACHE.pop(next(iter(_FIELD_CACHE)))
        _FIELD_CACHE[key] = f
    return _FIELD_CACHE[key]


@dataclass
class RenderResult:
    """A finished render.

    Parameters
    ----------
    scene
        The resolved scene (every default filled in); saving it reproduces the image.
    raw
        Linear image: H×W×4 premultiplied RGBA for ``dvr``, H×W float for the scalar modes. Rays that miss
        the data (:data:`MISS_CONVENTION`): ``projection``, the line integral in field units × length units,
        is 0 there, so ``raw.sum()`` × pixel area is the integral over the view; ``mip`` and ``slice`` are NaN
        (no sample). SPH projections of an attribute (not density or mass) are its mass-weighted mean
        along the ray, NaN where no mass is met.
    seconds
        Wall-clock time of the frames in seconds (excluding file loading).
    cpu_seconds
        Process CPU time of the frames in seconds (all threads).
    device
        The device that drew it (``cpu``, ``cuda:N``).
    renderer
        The renderer's name.
    field_name, units
        The field drawn and its units.
    load_seconds
        Seconds spent loading the field (0 when it came cached or was given).
    extra
        Renderer-specific facts for the ``--json`` record (preprocessing seconds, kernel evaluations, ...).
    """

    scene: Scene
    raw: np.ndarray
    seconds: float
    cpu_seconds: float
    device: str
    renderer: str
    field_name: str
    units: str
    load_seconds: float = 0.0
    extra: dict = dc_field(default_factory=dict)

    def rgb8(self) -> np.ndarray:
        """The 8-bit picture, H×W×3."""
        r = self.scene.render
        if r.mode == "dvr":
            return rgba_to_rgb8(self.raw, r.background)
        return self.scene.transfer.map_scalar8(self.raw, r.background)

    def info(self) -> dict:
        """The ``--json`` record of this render."""
        r = self.scene.render
        d = {
            "seconds": self.seconds,
            "cpu_seconds": self.cpu_seconds,
            "load_seconds": self.load_seconds,
            "device": self.device,
            "width": r.width,
            "height": r.height,
            "renderer": self.renderer,
            "frames": r.frames,
            "mode": r.mode,
            "field": self.field_name,
            "units": self.units,
            "vmin": self.scene.transfer.vmin,
            "vmax": self.scene.transfer.vmax,
        }
        ext = self.scene.camera.extent(r.width, r.height)
        if ext is not None:
            d["extent"] = ext
        d.update(self.extra)
        return d

    def save(self, path: str | Path, relative_data: bool = False) -> Path:
        """Write the image, its format chosen by suffix (:data:`~fieldscope.render.film.IMAGE_FORMATS`); a PNG
        embeds the scene (the other formats carry the pixels only).

        With ``relative_data`` the embedded data path is relative to the PNG's folder, so an image and its
        data can move together (as the README gallery does with ``../shared/data``).
        """
        scene = self.scene
        if relative_data and scene.data.path:
            from ..io import split_dataset_path

            file, dataset = split_dataset_path(scene.data.path)
            rel = os.path.relpath(file, Path(path).resolve().parent) + (f":{dataset}" if dataset else "")
            scene = scene.model_copy(update=dict(data=scene.data.model_copy(update=dict(path=rel))))
        meta = {"field": self.field_name, "units": self.units, "render": self.info()}
        return write_png(path, self.rgb8(), scene.to_json(indent=None), extra=meta)


def image_range(tf, image: np.ndarray, auto_lo: bool, auto_hi: bool):
    """The transfer function with its unset ends moved to percentiles of a scalar image.

    MIP and projection values are maxima and line integrals, not field values: their colour scale must
    come from the image itself. An open scale is log when the brightest pixels (99.9th percentile) stand two
    decades above the median positive pixel (clustered matter: clumps in a diffuse background), else linear.
    Linear: the 1st to 99th percentile. Log: up to the 99.5th percentile, at most four decades down (kernel
    tails reach far below anything worth a colour, and dense cores are rare).
    """
    v = image[np.isfinite(image)]
    scale = tf.scale
    if scale is None:  # no scale given: peaks two decades above the typical pixel ask for a log axis
        positive = v[v > 0]
        typical, peak = np.percentile(positive, (50.0, 99.9)) if positive.size else (0.0, 0.0)
        scale = "log" if typical > 0 and peak > 100.0 * typical else "linear"
        tf = tf.model_copy(update=dict(scale=scale))
    if scale == "log":
        v = v[v > 0]
    if v.size == 0:
        return tf.model_copy(update=dict(vmin=1.0 if auto_lo else tf.vmin, vmax=10.0 if auto_hi else tf.vmax))
    if scale == "log":
        lo, hi = (float(x) for x in np.percentile(v, (1.0, 99.5)))
        lo = max(lo, hi * 1e-4)
    else:
        lo, hi = (float(x) for x in np.percentile(v, (1.0, 99.0)))
    lo = lo if auto_lo else tf.vmin
    hi = hi if auto_hi else tf.vmax
    if hi <= lo:
        hi = lo + (abs(lo) or 1.0)
    return tf.model_copy(update=dict(vmin=lo, vmax=hi))


def check_steps(scene: Scene, field, renderer: Renderer) -> None:
    """Refuse a step so small that a ray of this view through ``field`` would take more than
    :data:`MAX_STEPS_PER_RAY` steps (``--step 1e-7`` on a CT runs for hours), naming the count."""
    r = scene.render
    if r.mode not in renderer.marching:
        return
    longest = longest_chord(scene.camera, field.bounds, r.width / r.height)
    steps = longest / float(r.step)
    if not steps <= MAX_STEPS_PER_RAY:
        raise InvalidParameterError(
            f"step {r.step:g} takes up to {steps:.3g} steps per ray ({longest:.3g} through the data in this view), "
            f"more than {MAX_STEPS_PER_RAY:,}: use a larger --step, or cut away data far outside the rest"
        )


def longest_chord(camera, bounds, aspect: float, samples: int = 9) -> float:
    """The longest stretch of a view ray inside ``bounds`` (field units), over a ``samples``² grid of the
    image's rays: in direction d a box of sides L holds at most min_a L_a / |d_a| of a line."""
    _, right, up, forward = camera.frame()
    extent = np.asarray(bounds[1], dtype=np.float64) - np.asarray(bounds[0], dtype=np.float64)
    if camera.projection in ("fisheye", "equirect"):  # rays in every direction: the box's diagonal bounds them
        return float(np.linalg.norm(extent))
    if camera.projection == "ortho":
        directions = forward[None, :]
    else:
        half_h = math.tan(math.radians(camera.fov) / 2)
        u, v = np.meshgrid(np.linspace(-1, 1, samples) * half_h * aspect, np.linspace(-1, 1, samples) * half_h)
        directions = forward + u.reshape(-1, 1) * right + v.reshape(-1, 1) * up
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        reach = np.min(extent / np.abs(directions), axis=1)
    return float(min(reach.max(), np.linalg.norm(extent)))


def render(
    scene: Scene | None = None,
    field=None,
    device: str = "auto",
    progress: bool = False,
    tiled: bool = True,
    first_frame: int = 0,
    cancel=None,
    clip: Clip | None = None,
    comm=None,
    carry: Carry | None = None,
) -> RenderResult:
    """Render ``scene`` (its data loaded from ``scene.data`` unless ``field`` is given).

    The pipeline: resolve the renderer (the scene's, or the default for the field's kind and mode), convert
    the field to a kind it draws, fill in the scene's defaults from the field, let the renderer prepare its
    plan, draw the frames, and finish the film.

    Parameters
    ----------
    scene
        What to draw; ``None`` = the default scene (the built-in demo).
    field
        A field object to draw instead of loading ``scene.data``.
    device
        ``auto``, ``cpu`` or ``cuda:N``.
    progress
        Show ``tqdm`` bars on stderr for the stages (reading, preparation, frames) that run longer than
        :data:`fieldscope.progress.BAR_DELAY` seconds (:func:`fieldscope.progress.reporting` chooses any
        other display).
    tiled
        Split CPU launches over all cores (turn off only to test that tiling changes nothing).
    first_frame
        Index of the first frame: a progressive viewer renders frame k alone (jittered, with frame k's
        random streams) and averages the results itself.
    cancel
        A callable asked between rounds of each frame's launch; when it answers true the render stops
        with :class:`fieldscope.device.Cancelled` (the explorer drops a frame whose view changed).
    clip
        Render only the part of each ray inside this box (:class:`~fieldscope.render.clip.Clip`), on the
        lattice of the whole: the images of adjacent boxes composite to the image of the whole.
    comm
        An ``mpi4py`` communicator of more than one rank: every rank calls ``render`` and draws one box of
        the data, and rank 0 returns the composite (:func:`fieldscope.distributed.run.render`); the other
        ranks return ``None``.
    carry
        The state each ray brings into ``clip``'s box from the boxes in front of it
        (:class:`~fieldscope.render.clip.Carry`), replaced by the state it leaves the box in; only for a
        renderer that :attr:`~fieldscope.render.renderers.base.Renderer.carries` (the ranks of a stochastic
        render draw their boxes so, one after another).

    Returns
    -------
    RenderResult
        The resolved scene, the linear image, the 8-bit picture and the timing.
    """
    if scene is not None and scene.camera.is_stereo:
        one_eye = functools.partial(
            render, field=field, device=device, progress=progress, tiled=tiled, first_frame=first_frame,
            cancel=cancel, clip=clip, comm=comm, carry=carry,
        )  # fmt: skip
        return _stereo(scene, one_eye)
    if comm is not None and comm.size > 1:
        from ..distributed.run import render as render_ranks

        one = functools.partial(render, cancel=cancel)
        return render_ranks(scene or Scene(), comm, field, device, one, load_field, image_range, first_frame)
    if progress:
        with stages.reporting(stages.Bars()):
            return render(scene, field, device, False, tiled, first_frame, cancel, clip, carry=carry)
    scene = Scene.checked(scene or Scene())  # whatever changed it since it was built meets the same rules
    dev = devices.resolve(device)
    devices.set_render_device(dev)  # what the field computes for itself runs there too
    r = scene.render
    check_size(r.width, r.height, 4 if r.mode == "dvr" else 1, dev)
    named = renderers.get(r.renderer.name) if r.renderer else None
    t_load = time.perf_counter()
    if field is None:
        scene = scene.model_copy(update=dict(data=_source(scene.data, named)))
        field = load_field(scene.data)
    load_seconds = time.perf_counter() - t_load
    meta = getattr(field, "meta", {})
    read = {k: meta[k] for k in ("bytes_read", "region") if k in meta}  # what reading the file cost
    check_memory(field.device_bytes(), dev, f"{field.kind} field '{field.name}'")
    renderer = named or default_renderer(field, r.mode)
    if carry is not None and not (renderer.carries and clip is not None):
        raise InvalidParameterError(f"renderer '{renderer.name}' does not carry rays from one clip box to the next")
    field = _drawn_field(field, renderer, r.mode)
    before = dict(field.preparation)
    auto_range = (scene.transfer.vmin is None, scene.transfer.vmax is None)
    scene = scene.resolved(field, renderer, image_range=True)
    options = scene.render.renderer or renderer.options().resolved(scene, field)
    if renderer.check is not None:
        renderer.check(scene, field, options)
    if renderer.memory is not None:
        need = renderer.memory(scene, field, options, dev)
        check_memory(need, dev, f"renderer '{renderer.name}' on {_elements(field)} at {r.width}x{r.height}")
    check_steps(scene, field, renderer)
    film = Film(r.width, r.height, 4 if r.mode == "dvr" else 1, dev)
    target = Target(dev, film, clip, cancel, carry)
    plan = renderer.prepare(scene, field, options, target)
    t0, c0 = _frames(scene, plan, target, tiled, first_frame)
    result = _finish(scene, plan.field or field, dev, renderer.name, load_seconds, auto_range, film, t0, c0)
    result.extra.update(plan.extra)
    if plan.finish is not None:
        result.extra.update(plan.finish())
    # What this render prepared for the field (kept for the next), by stage; draws that prepare inside
    # their frames have it counted in ``seconds`` too.
    prepared = {k: v - before.get(k, 0.0) for k, v in field.preparation.items() if v > before.get(k, 0.0)}
    result.extra["prepare"] = prepared
    result.extra["prepare_seconds"] = sum(prepared.values())
    result.extra.update(read)
    return result


def _stereo(scene: Scene, one_eye) -> RenderResult | None:
    """A stereo pair in one image: each eye drawn on its half (:meth:`~fieldscope.render.camera.Camera.eyes`),
    the right eye with the left's resolved scene, so both share one framing and one colour range."""
    r = scene.render
    left_eye, _, w, h = scene.camera.eyes(r.width, r.height)
    half = r.model_copy(update=dict(width=w, height=h))
    left = one_eye(scene.model_copy(update=dict(camera=left_eye, render=half)))
    if left is None:  # a rank other than 0 of an MPI render
        one_eye(scene.model_copy(update=dict(camera=left_eye.model_copy(update=dict(stereo_eye="right")), render=half)))
        return None
    right_cam = left.scene.camera.model_copy(update=dict(stereo_eye="right"))
    right = one_eye(left.scene.model_copy(update=dict(camera=right_cam)))
    axis = 1 if scene.camera.stereo == "side-by-side" else 0
    camera = left.scene.camera.model_copy(update=dict(stereo_eye=None))
    whole = left.scene.render.model_copy(update=dict(width=r.width, height=r.height))
    pair = left.scene.model_copy(update=dict(camera=camera, render=whole))
    return dataclasses.replace(
        left,
        scene=pair,
        raw=np.concatenate([left.raw, right.raw], axis=axis),
        seconds=left.seconds + right.seconds,
        cpu_seconds=left.cpu_seconds + right.cpu_seconds,
        load_seconds=left.load_seconds + right.load_seconds,
    )


def _elements(field) -> str:
    n = len(getattr(field, "positions", ()))
    return f"{n:,} {field.kind} elements" if n else f"the {field.kind} field"


def _source(data: DataSource, renderer: Renderer | None) -> DataSource:
    """The data to load (and to record in the image's session): a renderer that reads one particle type by
    default (sheets: dark matter) gets it from a file whose scene names none."""
    if renderer is None or renderer.part is None or data.path is None or data.part is not None:
        return data
    return data.model_copy(update=dict(part=renderer.part))


def default_renderer(field, mode: str) -> Renderer:
    """The renderer that draws ``mode`` images of ``field`` when the scene names none."""
    return renderers.default_for(field.kind, mode)


def drawn_field(scene: Scene, field):
    """``field`` as the scene's renderer (or the default one for its kind and mode) draws it: converted
    (dark matter → a sheet, SPH gas → cells, ...) and adapted, so framing and ranges match a render's."""
    r = scene.render
    renderer = renderers.get(r.renderer.name) if r.renderer else default_renderer(field, r.mode)
    return _drawn_field(field, renderer, r.mode)


def _drawn_field(field, renderer: Renderer, mode: str):
    """``field`` as the kind ``renderer`` draws (converted, then adapted), or a one-line refusal."""
    if not renderer.accepts(field.kind, mode):
        raise InvalidParameterError(f"renderer '{renderer.name}' cannot draw '{mode}' images of {field.kind} fields")
    field = convert.convert(field, renderer.kinds)  # framed and ranged as what is drawn
    return field if renderer.adapt is None else renderer.adapt(field)


def _frames(scene: Scene, plan: Plan, target: Target, tiled: bool, first_frame: int) -> tuple[float, float]:
    """Draw the frames of ``plan`` into the target's film; the wall and CPU clocks at their start."""
    r, film, dev = scene.render, target.film, target.device
    if plan.draw is not None:
        t0, c0 = time.perf_counter(), time.process_time()
        plan.draw(film)
        return t0, c0
    warm = [*plan.inputs, march_params(scene, 0, clip=target.clip), film.accum]
    kept = [wp.clone(a) for a in plan.kept]
    devices.launch(plan.kernel, 1, warm, dev)  # compile + warm up
    film.accum.zero_()
    for a, before in zip(plan.kept, kept, strict=True):
        wp.copy(a, before)
    for counter in plan.counters:
        counter.zero_()
    t0, c0 = time.perf_counter(), time.process_time()
    # One frame is the render itself (the explorer draws one at a time): only several make a stage.
    with stages.stage("frames", total=r.frames) if r.frames > 1 else contextlib.nullcontext() as counted:
        for frame in range(r.frames):
            mp = march_params(scene, first_frame + frame, clip=target.clip)
            devices.launch(
                plan.kernel, work_items(r.width, r.height), [*plan.inputs, mp, film.accum], dev, tiled, target.cancel
            )
            film.frames += 1
            if counted is not None:
                counted.update()
    return t0, c0


def _finish(scene, field, dev, name, load_seconds, auto_range, film, t0, c0) -> RenderResult:
    r = scene.render
    raw = film.mean()  # synchronises with the device
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    if r.mode in ("mip", "projection") and (auto_range[0] or auto_range[1] or scene.transfer.scale is None):
        scene = scene.model_copy(update=dict(transfer=image_range(scene.transfer, raw, *auto_range)))
    return RenderResult(
        scene=scene,
        raw=raw,
        seconds=seconds,
        cpu_seconds=cpu,
        device=dev,
        renderer=name,
        field_name=field.name,
        units=field.units,
        load_seconds=load_seconds,
    )

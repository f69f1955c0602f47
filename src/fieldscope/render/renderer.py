"""The render pipeline: scene -> field -> resolved defaults -> integrator frames -> film -> image.

Renderers are looked up in :data:`RENDERERS` by name; each names the field kinds and modes it serves,
and :func:`default_renderer` picks one when the scene does not. All frames of a render accumulate on the
device; the result carries the linear image, the 8-bit picture and the timing.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path

import numpy as np
import warp as wp
from tqdm import tqdm

from .. import device as devices
from ..errors import InvalidParameterError
from ..fields import SAMPLERS
from ..scene import DataSource, Scene
from .clip import Clip
from .film import Film, check_memory, check_size, rgba_to_rgb8, to_uint8, write_png
from .integrators.common import MarchParams, work_items
from .integrators.grid_march import grid_dvr_kernel
from .integrators.projection import scalar_kernel
from .integrators.sph_march import sph_dvr_kernel
from .integrators.sph_projection import project
from .integrators.sph_stochastic import SAMPLING, StochasticParams, stochastic_dvr_kernel
from .integrators.voronoi_march import voronoi_kernel
from .transfer import phase_params

#: name -> (field kinds, modes)
RENDERERS = {
    "grid_march": (("grid",), ("dvr",)),
    "exact": (("sph",), ("dvr", "projection")),
    "stochastic": (("sph",), ("dvr",)),
    "resampled": (("sph",), ("dvr", "mip", "projection", "slice")),
    # Voronoi cells (Arepo gas read as particles is tessellated on first use).
    "voronoi-walk": (("voronoi", "sph"), ("dvr", "mip", "projection")),
    "voronoi-nearest": (("voronoi", "sph"), ("dvr", "mip", "projection", "slice")),
    "voronoi-linear": (("voronoi", "sph"), ("dvr", "mip", "projection", "slice")),
    "projection": (tuple(sorted({k for k, _ in SAMPLERS})), ("mip", "projection", "slice")),
    # yt's convention for Voronoi cells: SPH particles with H = 2 (3V / 4π)^(1/3), for comparison.
    "sph-proxy": (("voronoi",), ("dvr", "mip", "projection", "slice")),
    # Dark matter as a phase-space sheet (dm particles with IDs are tessellated on first use): Kaehler's
    # k-buffer + log-depth slices, and the exact reference that sorts every event.
    "psea": (("sheet", "sph"), ("dvr", "projection")),
    "psea-exact": (("sheet", "sph"), ("dvr", "projection")),
}

#: Renderers a field kind prefers for a mode (before the first match in RENDERERS).
PREFERRED = {("sph", "projection"): "exact"}

#: What a scalar image holds where a ray misses the data (every field kind, every renderer).
MISS_CONVENTION = {"projection": 0.0, "mip": float("nan"), "slice": float("nan")}

#: Renderers that walk each ray in steps of ``render.step`` (in the modes listed; SPH projections with
#: ``exact`` integrate each particle's footprint instead, sheets and the Voronoi walk need no step).
MARCHING = {
    "grid_march": ("dvr",),
    "exact": ("dvr",),
    "stochastic": ("dvr",),
    "resampled": ("dvr", "mip", "projection"),
    "voronoi-nearest": ("dvr", "mip", "projection"),
    "voronoi-linear": ("dvr", "mip", "projection"),
    "projection": ("mip", "projection"),
}

#: Most steps one ray may take: 10⁶ steps resolve 10⁶ voxels along the ray, far past any data this renders.
MAX_STEPS_PER_RAY = 1_000_000


def default_renderer(kind: str, mode: str) -> str:
    if (kind, mode) in PREFERRED:
        return PREFERRED[(kind, mode)]
    for name, (kinds, modes) in RENDERERS.items():
        if kind in kinds and mode in modes:
            return name
    modes = sorted({m for kinds, ms in RENDERERS.values() if kind in kinds for m in ms})
    hint = f" (use --mode {' or '.join(modes)})" if modes else ""
    raise InvalidParameterError(f"no renderer draws '{mode}' images of {kind} fields yet{hint}")


_FIELD_CACHE: dict[str, object] = {}
_FIELD_CACHE_SIZE = 4


def load_field(source: DataSource):
    """Load (and cache, keyed by path, modification time and options) the field a scene names."""
    from .. import datasets, io

    if source.path is None:
        key = json.dumps(["demo", source.demo, source.field, source.options], sort_keys=True)
    else:
        file, _ = io.split_dataset_path(source.path)
        mtime = file.stat().st_mtime_ns if file.exists() else None
        key = json.dumps([source.path, mtime, source.field, source.part, source.options], sort_keys=True)
    if key not in _FIELD_CACHE:
        if source.path is None:
            f = datasets.load_demo(source.demo, **source.options).select(source.field)
        else:
            extra = {"part": source.part} if source.part else {}
            f = io.load(source.path, field=source.field, **extra, **source.options)
        while len(_FIELD_CACHE) >= _FIELD_CACHE_SIZE:
            _FIELD_CACHE.pop(next(iter(_FIELD_CACHE)))
        _FIELD_CACHE[key] = f
    return _FIELD_CACHE[key]


@dataclass
class RenderResult:
    """A finished render.

    Attributes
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
        Wall-clock time of the frames (excluding file loading), and ``cpu_seconds`` the process CPU time.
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
        return to_uint8(self.scene.transfer.map_scalar(self.raw, r.background))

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


def _image_range(tf, image: np.ndarray, auto_lo: bool, auto_hi: bool):
    """The transfer function with its unset ends moved to percentiles of a scalar image.

    MIP and projection values are maxima and line integrals, not field values: their colour scale must
    come from the image itself. Linear: the 1st to 99th percentile. Log: up to the 99.5th percentile, at most
    four decades down (kernel tails reach far below anything worth a colour, and dense cores are rare).
    """
    v = image[np.isfinite(image)]
    if tf.scale == "log":
        v = v[v > 0]
    if v.size == 0:
        return tf
    if tf.scale == "log":
        lo, hi = (float(x) for x in np.percentile(v, (1.0, 99.5)))
        lo = max(lo, hi * 1e-4)
    else:
        lo, hi = (float(x) for x in np.percentile(v, (1.0, 99.0)))
    lo = lo if auto_lo else tf.vmin
    hi = hi if auto_hi else tf.vmax
    if hi <= lo:
        hi = lo + (abs(lo) or 1.0)
    return tf.model_copy(update=dict(vmin=lo, vmax=hi))


def check_steps(scene: Scene, field, name: str) -> None:
    """Refuse a step so small that a ray of this view through ``field`` would take more than
    :data:`MAX_STEPS_PER_RAY` steps (``--step 1e-7`` on a CT runs for hours), naming the count."""
    r = scene.render
    if r.mode not in MARCHING.get(name, ()):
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


def _march_params(scene: Scene, frame: int, jitter: bool = False, clip: Clip | None = None) -> MarchParams:
    r = scene.render
    mp = MarchParams()
    mp.clip = 0 if clip is None else 1
    mp.clip_lo = wp.vec3(*(clip.lo if clip else (-1e30,) * 3))
    mp.clip_hi = wp.vec3(*(clip.hi if clip else (1e30,) * 3))
    own = clip is None or clip.lattice_lo is None  # the data's own bounds anchor the lattice
    mp.lattice_lo = wp.vec3(*((1.0, 0.0, 0.0) if own else clip.lattice_lo))
    mp.lattice_hi = wp.vec3(*((0.0, 0.0, 0.0) if own else clip.lattice_hi))
    mp.step = float(r.step)
    mp.frame = frame
    mp.seed = int(r.seed)
    mp.jitter = 1 if r.frames > 1 or jitter else 0
    mp.min_transmittance = float(r.min_transmittance)
    mp.slice_axis = "xyz".index(r.slice_axis)
    mp.slice_position = float(r.slice_position or 0.0)
    return mp


def render(
    scene: Scene | None = None,
    field=None,
    device: str = "auto",
    progress: bool = False,
    tiled: bool = True,
    first_frame: int = 0,
    cancel=None,
    clip: Clip | None = None,
) -> RenderResult:
    """Render ``scene`` (its data loaded from ``scene.data`` unless ``field`` is given).

    Parameters
    ----------
    scene
        What to draw; ``None`` = the default scene (the built-in demo).
    field
        A field object to draw instead of loading ``scene.data``.
    device
        ``auto``, ``cpu`` or ``cuda:N``.
    progress
        Show a progress bar over frames.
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
    """
    scene = Scene.checked(scene or Scene())  # whatever changed it since it was built meets the same rules
    dev = devices.resolve(device)
    devices.set_render_device(dev)  # what the field computes for itself runs there too
    check_size(scene.render.width, scene.render.height, 4 if scene.render.mode == "dvr" else 1, dev)
    t_load = time.perf_counter()
    chosen = scene.render.renderer or ""
    if chosen.startswith("psea") and scene.data.path and scene.data.part is None and field is None:
        scene = scene.model_copy(update=dict(data=scene.data.model_copy(update=dict(part="dm"))))  # sheets are DM
    if field is None:
        field = load_field(scene.data)
    load_seconds = time.perf_counter() - t_load
    check_memory(field.device_bytes(), dev, f"{field.kind} field '{field.name}'")
    auto_range = (scene.transfer.vmin is None, scene.transfer.vmax is None)
    if not chosen and getattr(field, "moving_mesh", False):
        chosen = "voronoi-nearest" if scene.render.mode == "slice" else "voronoi-walk"  # Arepo gas: its cells
    if chosen.startswith("voronoi-") and field.kind == "sph":
        field = field.voronoi()  # Arepo gas read as particles: its cells (framed and ranged as cells)
    elif chosen == "sph-proxy" and field.kind == "voronoi":
        field = field.as_particles()
    elif chosen.startswith("psea") and field.kind == "sph":
        field = field.sheet()
    scene = scene.resolved(field)
    r = scene.render
    name = r.renderer or default_renderer(field.kind, r.mode)
    if name == "sph-proxy":
        name = default_renderer("sph", r.mode)
    if name not in RENDERERS:
        raise InvalidParameterError(f"unknown renderer '{name}' (available: {', '.join(RENDERERS)})")
    kinds, modes = RENDERERS[name]
    if field.kind not in kinds or r.mode not in modes:
        raise InvalidParameterError(f"renderer '{name}' cannot draw '{r.mode}' images of {field.kind} fields")
    if name == "resampled":  # the grid's own refusal names the outliers, a truer reason than the step count
        from ..resample.sph_grid import check_spread

        check_spread(field, r.resample_grid)
    check_steps(scene, field, name)

    film = Film(r.width, r.height, 4 if r.mode == "dvr" else 1, dev)
    cam = scene.camera.params(r.width, r.height)
    if name == "resampled":
        # Piochowiak et al.'s "volume resampling" baseline: exact kernel-volume resampling, then the grid.
        field = _resampled(field, r.resample_grid, dev)

    if field.kind == "sheet":
        film, t0, c0, extra = _sheet_frame(scene, field, dev, film, name, progress, cancel, clip)
        result = _finish(scene, field, dev, name, load_seconds, auto_range, film, t0, c0)
        result.extra.update(extra)
        return result
    key = field.sampler_key(r)
    evals = None  # per-pixel kernel evaluation counts, where the integrator counts them
    preprocessing = {}  # seconds of per-field and per-render preparation, where an integrator reports them
    if field.kind == "voronoi":
        linear = name == "voronoi-linear"
        cells = field.device_data(dev, linear)
        if r.mode != "slice":
            kernel = voronoi_kernel("walk" if name == "voronoi-walk" else "march", r.mode)
            fixed = [cam, cells, scene.transfer.params(dev, step=r.step)]
        else:
            kernel = scalar_kernel("voronoi", "linear" if linear else "nearest", r.mode)
            fixed = [cam, cells]
    elif r.mode == "dvr":
        if field.kind == "grid":
            kernel = grid_dvr_kernel(r.interpolation, r.skip_empty)
            data = field.device_data(dev, scene.transfer if r.skip_empty else None)
            fixed = [cam, data, scene.transfer.params(dev, step=r.step)]
        elif name == "stochastic" or scene.phases:
            kernel = stochastic_dvr_kernel(key)
            evals = wp.zeros(r.width * r.height, dtype=wp.int32, device=dev)
            inputs, preprocessing = _stochastic_inputs(scene, field, dev, "none" if name == "exact" else r.sampling)
            fixed = [cam, *inputs, evals]
        else:
            kernel = sph_dvr_kernel(key)
            evals = wp.zeros(r.width * r.height, dtype=wp.int32, device=dev)
            tf = scene.transfer.params(dev, step=r.step)
            fixed = [cam, field.device_data(dev, shepard=bool(r.normalise)), tf, evals]
    else:
        kernel = scalar_kernel(*key, r.mode)
        fixed = [cam, field.device_data(dev)]
    if field.kind == "sph" and r.mode == "projection":
        projected = _sph_projection(scene, field, dev, film, cancel, clip)
        return _finish(scene, field, dev, name, load_seconds, auto_range, *projected)
    devices.launch(kernel, 1, [*fixed, _march_params(scene, 0, clip=clip), film.accum], dev)  # compile + warm up
    film.accum.zero_()
    if evals is not None:
        evals.zero_()

    t0, c0 = time.perf_counter(), time.process_time()
    frames = tqdm(range(r.frames), desc="rendering", unit="frame", disable=not progress or r.frames < 2, leave=False)
    for frame in frames:
        mp = _march_params(scene, first_frame + frame, jitter=first_frame > 0, clip=clip)
        devices.launch(kernel, work_items(r.width, r.height), [*fixed, mp, film.accum], dev, tiled, cancel)
        film.frames += 1
    result = _finish(scene, field, dev, name, load_seconds, auto_range, film, t0, c0)
    if evals is not None:
        result.extra["kernel_evaluations"] = int(evals.numpy().sum(dtype=np.int64))
    result.extra.update(preprocessing)
    return result


def _stochastic_inputs(scene: Scene, field, dev: str, sampling: str):
    """Inputs ``(cells, transfers, importance, typical, params)`` of the stochastic kernel and the preprocessing
    seconds (cell tables, once per field; importance, per render)."""
    from ..sph import importance

    r = scene.render
    # Rows of cells along the view's main axis: a piece of a ray then spans a few long rows.
    axis = int(np.argmax(np.abs(scene.camera.frame()[3])))
    table, table_seconds = field.cell_table(axis)
    cells = field.cell_data(dev, multiphase=bool(scene.phases), shepard=bool(r.normalise), axis=axis)
    transfers = scene.phases or [scene.transfer]
    if sampling == "importance":
        # Importance depends on the cells and the transfer functions only: a viewer orbiting with one
        # transfer function reuses it from frame to frame.
        key = (field.name, axis, dev, bool(scene.phases), [tf.model_dump_json() for tf in transfers])
        last = field.__dict__.get("_importance")
        if last is not None and last[0] == key:
            imp, typical, imp_seconds = last[1], last[2], 0.0
        else:
            imp, typical, imp_seconds = importance.compute(table, cells, transfers, dev)
            field._importance = (key, imp, typical)
    else:  # uniform sampling (the paper's baseline) and the exact sum use no per-cell preprocessing
        imp = wp.zeros(table.cell_count, dtype=wp.float32, device=dev)
        typical, imp_seconds = wp.zeros(table.cell_count, dtype=wp.vec2, device=dev), 0.0
    sp = StochasticParams()
    sp.p_min = float(r.p_min or 1.0)
    sp.p_max = float(r.p_max or 1.0)
    sp.sampling = SAMPLING[sampling]
    sp.rounding = 0
    inputs = [cells, phase_params(transfers, dev, r.step), imp, typical, sp]
    return inputs, {"cell_table_seconds": table_seconds, "importance_seconds": imp_seconds}


def _resampled(field, n: int, dev: str):
    """The field's exact resampling to ``n`` voxels along its longest side (cached on the field)."""
    from ..resample.sph_grid import resample

    cache = field.__dict__.setdefault("_resampled", {})
    key = (field.name, n, dev)
    if key not in cache:
        cache.clear()
        cache[key] = resample(field, n, "exact", dev)
    return cache[key]


def _sph_projection(scene: Scene, field, dev: str, film: Film, cancel=None, clip: Clip | None = None):
    """Exact pixel-averaged SPH projection: column density, or the mass-weighted mean of an attribute."""
    r = scene.render
    t0, c0 = time.perf_counter(), time.process_time()
    column = field.name in ("density", "masses")

    mass = project(field, scene.camera, r.width, r.height, dev, preset=r.preset, cancel=cancel, clip=clip)
    if column:
        image = mass
    else:
        weights = field.masses * field.particle_values()
        num = project(field, scene.camera, r.width, r.height, dev, weights, r.preset, cancel, clip)
        image = np.where(mass > 0, num / np.maximum(mass, 1e-38), np.nan)
    film.accum = wp.array(image.astype(np.float32).ravel(), dtype=wp.float32, device=dev)
    film.frames = 1
    return film, t0, c0


def _sheet_frame(scene: Scene, field, dev: str, film: Film, name: str, progress: bool, cancel=None, clip=None):
    """A phase-space sheet image (:mod:`.integrators.psea_plan`): the exact column density, Kaehler's
    k-buffer + log-depth slices (``psea``) or every event sorted (``psea-exact``, never coarsened)."""
    from .integrators import psea_plan

    r = scene.render
    t0, c0 = time.perf_counter(), time.process_time()
    cam = scene.camera.params(r.width, r.height)
    streams = field.name == "streams"
    p = psea_plan.plan(field, cam, r.width, r.height, dev, cull=r.cull, lod=r.lod and name == "psea", clip=clip)
    extra = {"block_pairs": len(p.pair_tile), "coarse_blocks": int((p.inst_stride > 1).sum())}
    if r.mode == "projection":
        film.accum = psea_plan.column(field, cam, p, dev, streams, cancel)
    elif name == "psea":
        tf = scene.transfer.params(dev, step=r.step)
        mp = _march_params(scene, 0, clip=clip)
        psea_plan.kbuffer(field, cam, p, dev, tf, mp, film.accum, r.k, r.voxel_slices, streams, cancel)
        extra.update(k=r.k, voxel_slices=r.voxel_slices)
    else:
        tf = scene.transfer.params(dev, step=r.step)
        bar = tqdm(total=100, desc="sorting events", unit="%", disable=not progress, leave=False)

        def advance(done: float) -> None:
            bar.update(round(100 * done) - bar.n)

        mp = _march_params(scene, 0, clip=clip)
        extra["events"] = psea_plan.exact(field, cam, p, dev, tf, mp, film.accum, streams, advance, cancel)
        bar.close()
    film.frames = 1
    return film, t0, c0, extra


def _finish(scene, field, dev, name, load_seconds, auto_range, film, t0, c0) -> RenderResult:
    r = scene.render
    raw = film.mean()  # synchronises with the device
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    if r.mode in ("mip", "projection") and (auto_range[0] or auto_range[1]):
        scene = scene.model_copy(update=dict(transfer=_image_range(scene.transfer, raw, *auto_range)))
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

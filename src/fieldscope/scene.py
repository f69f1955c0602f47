"""The scene / session: one pydantic model shared by the Python API, the CLI and the explorer.

A :class:`Scene` names its data, its transfer function, its camera and its render settings. Values left
``None`` are filled in from the data by :meth:`Scene.resolved` (camera framing, TF range, step), and the
resolved scene is what images embed, so ``fieldscope render --session image.png`` (or a saved ``.json``)
reproduces an image exactly, whatever later versions choose as defaults.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from .errors import DataError, InvalidParameterError
from .models import Model, one_line
from .render import renderers
from .render.camera import Camera
from .render.camera_path import CameraPath
from .render.transfer import TransferFunction, phase_transfers

SCHEMA_VERSION = 1

#: Most progressive frames one render averages (noise falls as 1/√frames: 10⁴ frames are 1 % of one frame's).
MAX_FRAMES = 10_000

#: A number in [0, 1] (a colour component).
Unit = Annotated[float, Field(ge=0.0, le=1.0)]

#: Step multipliers of the presets, relative to the field's default step.
PRESET_STEP = {"exact": 0.5, "quality": 1.0, "fast": 2.0}


class DataSource(Model):
    """Where the field comes from: a file (``path``) or a built-in demo (``demo``).

    Parameters
    ----------
    path
        The data file (``file.h5:/dataset`` names one dataset of an HDF5 file); a relative path in a saved
        session is taken beside the session file.
    demo
        A built-in demo (:data:`fieldscope.datasets.DEMOS`) when there is no ``path``.
    field
        The field (dataset) to draw, by the file's own name or a common alias (``density``, ``masses``,
        ``temperature``, ``smoothing_length``); ``None``: the file's default.
    part
        The particle type of a snapshot: ``gas``, ``dm`` or ``stars`` (PySPH: an array's name).
    options
        Reader or demo options (``kernel``, ``physical``, ``centre`` in file length units, ``lagrangian``;
        a demo's size and seed).
    region
        Read only this box of a SWIFT/Gadget/Arepo HDF5 snapshot: ``[x0, y0, z0, x1, y1, z1]`` in the file's
        length units as stored (comoving), with the particles whose support reaches into it
        (:mod:`fieldscope.io.region`); ``None``: the whole file.
    """

    where = "data"

    path: str | None = None
    demo: str | None = None
    field: str | None = None
    part: str | None = None
    options: dict = Field(default_factory=dict)
    region: list[float] | None = None

    @field_validator("region")
    @classmethod
    def _region(cls, value):
        from .errors import FieldscopeError
        from .io.region import Region

        if value is None:
            return None
        try:
            return Region.parse(value, "six numbers").numbers
        except FieldscopeError as e:
            raise ValueError(str(e)) from None


#: Render settings that older sessions kept flat and now belong to one renderer's options:
#: old key -> (its default then, the option's name now).
LEGACY_OPTIONS = {
    "sampling": ("importance", "sampling"),
    "p_min": (None, "p_min"),
    "p_max": (None, "p_max"),
    "skip_empty": (True, "skip_empty"),
    "resample_grid": (256, "grid"),
    "k": (16, "k"),
    "voxel_slices": (256, "voxel_slices"),
    "lod": (True, "lod"),
    "cull": (True, "cull"),
}


class RenderSettings(Model):
    """How to render: the mode, the renderer and its options, the image size, the sampling.

    ``renderer`` holds the chosen renderer's own options, tagged by name (``{"name": "psea", "k": 16}``;
    :mod:`fieldscope.render.renderers`); ``None`` draws with the default renderer for the field's kind and
    the mode. A renderer may be given by name alone (``renderer="stochastic"``), and the options older
    sessions kept here flat (``k``, ``p_min``, ``resample_grid``, ...) are moved into it.

    Parameters
    ----------
    mode
        ``dvr`` (emission–absorption colour), ``mip`` (the largest value along each ray), ``projection``
        (the line integral along each ray, field units × length units) or ``slice`` (the value on a plane).
    renderer
        The renderer and its options (``fieldscope renderers`` lists them); ``None``: the default.
    preset
        ``exact``, ``quality`` or ``fast``: the ray step relative to the field's default, and for some
        renderers their own accuracy (SPH projections, stochastic sampling probabilities).
    interpolation
        Grid sampling, ``trilinear`` or ``nearest``.
    width, height
        Image size in pixels.
    frames
        Progressive frames averaged (jittered, with independent random streams).
    seed
        Seed of the jitter and of the stochastic draws.
    multiphase
        SPH DVR: draw each phase of the data with its own transfer function (``Scene.phases``).
    normalise
        SPH: Shepard-normalised interpolation; ``None``: on for multi-phase images.
    step
        Ray-marching step in field length units; ``None``: the field's default × the preset's factor.
    min_transmittance
        Rays stop once their transmittance falls below this (early ray termination).
    slice_axis, slice_position
        The slice plane's normal axis and its coordinate along it (field length units; ``None``: the
        centre of the data).
    background
        Background colour, RGB in [0, 1].
    """

    where = "render"

    mode: Literal["dvr", "mip", "projection", "slice"] = "dvr"
    renderer: renderers.options_type() | None = None
    preset: Literal["exact", "quality", "fast"] = "quality"
    interpolation: Literal["nearest", "trilinear"] = "trilinear"
    width: int = Field(512, gt=0)
    height: int = Field(512, gt=0)
    frames: int = Field(1, ge=1, le=MAX_FRAMES)
    seed: int = 0
    # SPH DVR: draw each phase with its own transfer function (Scene.phases) when the data has phases;
    # Shepard-normalised interpolation A = Σ a_j W / Σ (m_j/ρ_j) W (None = on for multi-phase images).
    multiphase: bool = True
    normalise: bool | None = None
    step: float | None = Field(None, gt=0)
    min_transmittance: float = Field(1e-4, ge=0, lt=1)
    slice_axis: Literal["x", "y", "z"] = "z"
    slice_position: float | None = None
    background: tuple[Unit, Unit, Unit] = (0.0, 0.0, 0.0)

    @model_validator(mode="before")
    @classmethod
    def _renderer_options(cls, data):
        if not isinstance(data, dict):
            return data
        spec = data.get("renderer")
        flat = {k: data[k] for k in LEGACY_OPTIONS if k in data}
        if not flat and not isinstance(spec, str):
            return data
        data = {k: v for k, v in data.items() if k not in LEGACY_OPTIONS}
        if isinstance(spec, str):
            spec = {"name": spec}
        moved = {LEGACY_OPTIONS[k][1]: v for k, v in flat.items() if v is not None and v != LEGACY_OPTIONS[k][0]}
        if spec is None and moved:  # options without a renderer: the first renderer that has them all
            owner = next(
                (n for n in renderers.names() if moved.keys() <= renderers.get(n).options.model_fields.keys()), None
            )
            if owner is None:
                raise ValueError(f"{', '.join(sorted(flat))} are not the options of one renderer")
            spec = {"name": owner}
        if isinstance(spec, dict) and isinstance(spec.get("name"), str):
            options = renderers.get(spec["name"]).options.model_fields  # an unknown name: one line naming the others
            spec = {**{k: v for k, v in moved.items() if k in options}, **spec}
        data["renderer"] = spec
        return data

    @property
    def renderer_name(self) -> str | None:
        """The chosen renderer's name (``None``: the default for the field and mode)."""
        return None if self.renderer is None else self.renderer.name


class Scene(Model):
    """Everything needed to reproduce an image.

    Parameters
    ----------
    version
        Schema version of the session (newer than this fieldscope's: refused).
    data
        Where the field comes from (:class:`DataSource`).
    transfer
        The transfer function (:class:`~fieldscope.render.transfer.TransferFunction`).
    camera
        The camera (:class:`~fieldscope.render.camera.Camera`).
    render
        How to render (:class:`RenderSettings`).
    phases
        One transfer function per phase for multi-phase SPH DVR (in the order of the field's phase ids);
        empty: filled in from the data when it has several phases.
    path
        A camera path for movies (:mod:`fieldscope.render.camera_path`: keyframes, orbit, flythrough or
        zoom); ``None``: none saved.
    """

    version: int = Field(SCHEMA_VERSION, ge=1)
    data: DataSource = Field(default_factory=DataSource)
    transfer: TransferFunction = Field(default_factory=TransferFunction)
    camera: Camera = Field(default_factory=Camera)
    render: RenderSettings = Field(default_factory=RenderSettings)
    #: One transfer function per phase (in the order of the field's phase ids) for multi-phase SPH DVR;
    #: empty = filled in from the data when it has several phases (``render.multiphase``).
    phases: list[TransferFunction] = Field(default_factory=list)
    path: CameraPath | None = None

    # ------------------------------------------------------------------ (de)serialisation
    def to_json(self, indent: int | None = 2) -> str:
        return self.model_dump_json(indent=indent)

    @classmethod
    def from_json(cls, text: str, origin: str = "scene") -> Scene:
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as e:
            raise DataError(f"{origin}: not valid JSON ({e.msg}, line {e.lineno})") from None
        if not isinstance(raw, dict):
            raise DataError(f"{origin}: a scene is a JSON object, not {type(raw).__name__}")
        version = raw.get("version", SCHEMA_VERSION)
        if isinstance(version, bool) or not isinstance(version, int):
            raise InvalidParameterError(f"{origin}: version must be a whole number (got {json.dumps(version)})")
        if version > SCHEMA_VERSION:
            raise DataError(f"{origin}: scene version {version} is newer than this fieldscope")
        return cls.checked(raw, origin)

    @classmethod
    def checked(cls, scene: Scene | dict, origin: str = "") -> Scene:
        """``scene`` validated afresh: a scene changed by ``model_copy`` or by assignment, which pydantic does
        not check, meets the same rules as one read from JSON (a one-line error names the first problem)."""
        raw = scene.model_dump() if isinstance(scene, Scene) else scene
        try:
            return cls.model_validate(raw)
        except ValidationError as e:
            raise InvalidParameterError(f"{origin}: {one_line(e)}" if origin else one_line(e)) from None

    def save(self, path: str | Path) -> Path:
        from .render.film import atomic_write

        return atomic_write(path, lambda tmp: tmp.write_text(self.to_json()))

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        """Read a scene from ``.json`` or from the metadata of a fieldscope PNG.

        A relative data path is taken relative to the session file, so sessions can travel with their data,
        or, when no such file lies beside it, relative to the working directory (the explorer saves paths
        relative to its data root, and a session downloaded from the page lands elsewhere).
        """
        from .render.film import read_png_scene

        path = Path(path)
        if not path.exists():
            raise DataError(f"{path}: no such session file")
        if not path.is_file():
            raise DataError(f"{path}: a session is a .json file or a fieldscope PNG, not a folder")
        try:
            text = read_png_scene(path) if path.suffix.lower() == ".png" else path.read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise DataError(f"{path}: cannot read the session ({e})") from None
        scene = cls.from_json(text, origin=str(path))
        if scene.data.path and not Path(scene.data.path).is_absolute():
            from .io import split_dataset_path

            file, dataset = split_dataset_path(scene.data.path)
            try:
                beside = (path.parent / file).resolve()
                here = Path.cwd() / file
                data = str(beside if beside.exists() or not here.exists() else here.resolve())
                data += f":{dataset}" if dataset else ""
            except (ValueError, OSError, RuntimeError) as e:  # a NUL byte, a symlink loop
                raise DataError(f"{path}: data.path {scene.data.path!r} is not a usable path ({e})") from None
            scene = scene.model_copy(update=dict(data=scene.data.model_copy(update=dict(path=data))))
        return scene

    # ------------------------------------------------------------------ defaults from the data
    def resolved(self, field, renderer=None, image_range: bool = False) -> Scene:
        """A copy with every ``None`` default filled in from ``field`` (the field ``renderer`` draws: its
        :class:`~fieldscope.render.renderers.Renderer`, by default the scene's or the default one).

        With ``image_range``, a projection's or MIP's open transfer-function range (and scale) is left for the
        rendered image to set (:meth:`~fieldscope.render.transfer.TransferFunction.resolved`)."""
        r = self.render
        if renderer is None:
            renderer = renderers.get(r.renderer.name) if r.renderer else renderers.default_for(field.kind, r.mode)
        cam = self.camera
        mode = r.mode
        updates = {}
        if cam.projection is None:
            updates["projection"] = "perspective" if mode == "dvr" else "ortho"
        view = {"x": (90.0, 0.0), "y": (0.0, 90.0), "z": (0.0, 0.0)}[r.slice_axis] if mode == "slice" else (0, 0)
        if cam.azimuth is None:
            updates["azimuth"] = float(view[0])
        if cam.elevation is None:
            updates["elevation"] = float(view[1])
        cam = cam.model_copy(update=updates).framed(field.view_bounds(), r.width / r.height, field.fill_bounds())
        render_updates = {}
        options = r.renderer or renderer.options()
        if r.step is None:
            render_updates["step"] = field.default_step() * PRESET_STEP[options.step_preset(r.preset)]
        if r.renderer is not None:
            render_updates["renderer"] = r.renderer.resolved(self, field)
        if mode == "slice" and r.slice_position is None:
            a = "xyz".index(r.slice_axis)
            render_updates["slice_position"] = float(np.mean(field.bounds[:, a]))
        tf = self.transfer.resolved(field, from_image=image_range and mode in ("mip", "projection"))
        phases = self._resolved_phases(field, tf, renderer)
        if r.normalise is None:
            # Phases meeting at an interface are shares of one normalised interpolant (they add up to the
            # mixture, and a subsampled estimate of a near-constant field stays near-exact).
            render_updates["normalise"] = bool(phases)
        return self.model_copy(
            update=dict(camera=cam, transfer=tf, phases=phases, render=r.model_copy(update=render_updates))
        )

    def _resolved_phases(self, field, tf, renderer) -> list[TransferFunction]:
        """Per-phase transfer functions (resolved), or ``[]`` when the image uses the one ``transfer``."""
        from .sph.importance import MAX_PHASES

        r = self.render
        ids = field.phase_ids() if field.kind == "sph" else [0]
        if not (r.multiphase and r.mode == "dvr" and len(ids) > 1 and renderer.phases):
            return []
        if len(ids) > MAX_PHASES:
            raise InvalidParameterError(
                f"{len(ids)} phases, but at most {MAX_PHASES} can have their own transfer function "
                "(render them as one field with --single-phase)"
            )
        phases = self.phases or phase_transfers(field, tf)
        if len(phases) != len(ids):
            raise InvalidParameterError(f"the scene has {len(phases)} phase transfer functions for {len(ids)} phases")
        return [p.resolved(field.phase_values(k)) for k, p in enumerate(phases)]

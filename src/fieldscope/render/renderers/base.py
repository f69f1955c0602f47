"""What a renderer plugin is: its name, what it draws, its options, and how it prepares a render.

A plugin module in :mod:`fieldscope.render.renderers` builds one :class:`Renderer` (or a few closely related
ones) and passes it to :func:`register`. The pipeline (:func:`fieldscope.render.renderer.render`) asks the
registry for the renderer a scene names, or the default one for the field's kind and the mode, converts the
field to a kind the renderer draws (:mod:`fieldscope.fields.convert`), resolves the scene, and calls
``prepare``, whose :class:`Plan` says how the frames are drawn. The command line's renderer flags, their
``--help``, ``fieldscope renderers`` and the explorer's controls are all generated from the registry.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

from ...models import Model

if TYPE_CHECKING:
    import warp as wp

    from ...scene import Scene
    from ..clip import Carry, Clip
    from ..film import Film


class RendererOptions(Model):
    """The options of one renderer, stored in a session as ``render.renderer``: ``{"name": ..., ...}``.

    Each plugin subclasses this with ``name: Literal["its-name"]`` and its own fields; a field's
    ``description`` is its ``--help`` text, and ``json_schema_extra={"cli": "--flag"}`` overrides the flag
    (default ``--`` + the field name with dashes). A bool field gets ``--flag on|off``, or, when the flag
    starts with ``--no-``, a switch that turns it off.
    """

    where = "render.renderer"

    name: str

    #: Fields whose ``None`` is filled in from the render preset, and reset when the preset changes.
    preset_fields: ClassVar[tuple[str, ...]] = ()

    def resolved(self, scene: Scene, field) -> RendererOptions:
        """A copy with every ``None`` filled in (from the preset, the data); the default returns ``self``."""
        return self

    def step_preset(self, preset: str) -> str:
        """The preset whose ray step this renderer uses under ``preset`` (its own, by default)."""
        return preset


@dataclass
class Target:
    """Where and how a render draws: the device, the film, and the caller's clip range, cancel check and the
    rays' state carried into the clip box (:class:`~fieldscope.render.clip.Carry`, for a renderer that
    :attr:`~Renderer.carries`)."""

    device: str
    film: Film
    clip: Clip | None = None
    cancel: Callable[[], bool] | None = None
    carry: Carry | None = None


@dataclass
class Plan:
    """How the frames of one render are drawn, as :meth:`Renderer.prepare` sets them up.

    Attributes
    ----------
    kernel, inputs
        A kernel launched over the image's work items once per frame with arguments
        ``(offset, *inputs, march, accum)`` (:class:`~fieldscope.render.integrators.common.MarchParams`, the
        film's accumulator); the pipeline compiles and warms it up first.
    counters
        Arrays the kernel adds into (kernel evaluation counts), cleared after the warm-up.
    kept
        Arrays the kernel updates that the frames start from (a carried ray state): restored after the
        warm-up.
    draw
        Instead of a kernel: a callable that writes one finished frame into the film (renderers with host
        steps between launches: particle projections, phase-space sheets). It runs inside the timing.
    finish
        Called after the frames; returns facts for the result's ``--json`` record.
    extra
        Facts known after preparation (preprocessing seconds).
    field
        The field the result reports (its name and units), when the plan draws another one (a resampling).
    """

    kernel: wp.Kernel | None = None
    inputs: list = field(default_factory=list)
    counters: list = field(default_factory=list)
    kept: list = field(default_factory=list)
    draw: Callable[[Film], None] | None = None
    finish: Callable[[], dict] | None = None
    extra: dict = field(default_factory=dict)
    field: Any = None


@dataclass(frozen=True)
class Renderer:
    """A renderer plugin.

    Attributes
    ----------
    name
        What scenes, ``--renderer`` and the explorer call it.
    kinds
        Field kinds it draws; a field of another kind reaches it through :func:`fieldscope.fields.convert.convert`
        when a conversion exists (SPH gas → Voronoi cells, dark matter → a sheet).
    modes
        Image modes it draws (``dvr``, ``mip``, ``projection``, ``slice``).
    options
        Its :class:`RendererOptions` subclass.
    prepare
        ``prepare(scene, field, options, target) -> Plan``, with the scene resolved, the field converted and
        ``options`` its resolved :class:`RendererOptions`.
    summary
        One line for ``--help`` and ``fieldscope renderers``.
    rank
        Order among the defaults: for a field kind and mode, the renderer of lowest rank among those drawing
        it natively is the default (ties: registration order).
    preferred
        ``(kind, mode)`` pairs for which it is the default whatever the ranks.
    marching
        Modes in which it walks rays in steps of ``render.step`` (a step too small for the view is refused).
    phases
        Whether it draws each phase of multi-phase SPH data with its own transfer function.
    part
        The particle type it reads from a file by default (``dm`` for phase-space sheets).
    adapt
        A last change of the converted field before the scene is resolved (cells as SPH particles).
    check
        ``check(scene, field, options)``: a refusal of its own before anything is prepared (one-line error).
    memory
        ``memory(scene, field, options, device)``: the bytes the render allocates beyond the field's arrays
        (:mod:`fieldscope.render.memory`), refused before anything is prepared when the device lacks them.
    carries
        Whether it takes a :class:`~fieldscope.render.clip.Carry` (the state each ray brings into the clip
        box) and leaves in it the state the ray goes on with: boxes drawn one after another front to back
        then give the one-box image where a ray's samples depend on what lies in front of them.
    """

    name: str
    kinds: tuple[str, ...]
    modes: tuple[str, ...]
    options: type[RendererOptions]
    prepare: Callable[[Scene, Any, RendererOptions, Target], Plan]
    summary: str
    rank: int = 50
    preferred: tuple[tuple[str, str], ...] = ()
    marching: tuple[str, ...] = ()
    phases: bool = False
    part: str | None = None
    adapt: Callable[[Any], Any] | None = None
    check: Callable[[Scene, Any, RendererOptions], None] | None = None
    memory: Callable[[Scene, Any, RendererOptions, str], int] | None = None
    carries: bool = False

    def draws(self, kind: str, mode: str) -> bool:
        """Whether it draws ``mode`` images of ``kind`` fields natively."""
        return kind in self.kinds and mode in self.modes

    def accepts(self, kind: str, mode: str) -> bool:
        """Whether it draws ``mode`` images of ``kind`` fields, natively or converted
        (:mod:`fieldscope.fields.convert`)."""
        from ...fields import convert

        return mode in self.modes and bool({kind, *convert.targets(kind)} & set(self.kinds))


#: The renderers by name, in registration order.
REGISTRY: dict[str, Renderer] = {}


def register(renderer: Renderer) -> Renderer:
    """Add ``renderer`` to the registry (a name registered twice is a programming error)."""
    if renderer.name in REGISTRY:
        raise ValueError(f"renderer '{renderer.name}' is registered twice")
    if renderer.options.model_fields["name"].annotation.__args__ != (renderer.name,):
        raise ValueError(f"renderer '{renderer.name}': its options' name must be Literal['{renderer.name}']")
    REGISTRY[renderer.name] = renderer
    return renderer


def transfer_params(scene, device: str):
    """The transfer function's device struct for a kernel that takes one in every mode: the scene's for DVR;
    for the scalar modes, which map their values after the render (with a range the image itself may set), a
    neutral one the kernel carries but does not read."""
    from ..transfer import TransferFunction

    r = scene.render
    tf = scene.transfer if r.mode == "dvr" else TransferFunction(vmin=0.0, vmax=1.0, scale="linear", unit_distance=1.0)
    return tf.params(device, step=r.step)


def march_params(scene: Scene, frame: int, clip: Clip | None = None):
    """The :class:`~fieldscope.render.integrators.common.MarchParams` of frame ``frame`` of ``scene``
    (jittered from the second frame on: frame 0 samples pixel centres and segment midpoints, whether it is
    one frame of many or a viewer's first progressive frame, so both average the same frames), with
    ``clip``'s boxes."""
    import warp as wp

    from ..integrators.common import MarchParams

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
    mp.jitter = 1 if frame > 0 else 0
    mp.min_transmittance = float(r.min_transmittance)
    mp.slice_axis = "xyz".index(r.slice_axis)
    mp.slice_position = float(r.slice_position or 0.0)
    return mp


def option_controls(options: type[RendererOptions]) -> list[dict]:
    """The options of a renderer as plain descriptions (what the command line's flags and the explorer's
    controls are built from): ``option``, ``type`` (``bool``, ``int``, ``float`` or ``choice``), ``default``,
    ``optional`` (``None`` allowed: filled in from the preset), ``choices``, ``min``/``max`` (inclusive or
    ``exclusive_min``), ``description`` and ``flag``."""
    import types
    import typing

    out = []
    for option, info in options.model_fields.items():
        if option == "name":
            continue
        annotation = info.annotation
        optional = False
        if isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is typing.Union:
            optional = type(None) in typing.get_args(annotation)
            annotation = next(a for a in typing.get_args(annotation) if a is not type(None))
        d = dict(option=option, default=info.default, optional=optional, description=info.description or option)
        if typing.get_origin(annotation) is typing.Literal:
            d.update(type="choice", choices=list(typing.get_args(annotation)))
        else:
            d["type"] = annotation.__name__
        for m in info.metadata:
            for attr, key in (("ge", "min"), ("gt", "min"), ("le", "max"), ("lt", "max")):
                if getattr(m, attr, None) is not None:
                    d[key] = getattr(m, attr)
                    if attr in ("gt", "lt"):
                        d["exclusive_" + key] = True
        d["flag"] = (info.json_schema_extra or {}).get("cli", "--" + option.replace("_", "-"))
        out.append(d)
    return out

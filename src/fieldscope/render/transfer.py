"""Transfer functions: scalar value -> emitted colour and extinction, baked to a LUT on the device.

A transfer function has a colour part (a named matplotlib colormap or explicit colour points) and an
opacity part (piecewise-linear control points plus Gaussians), both defined on the normalised axis
``s ∈ [0, 1]`` that spans ``[vmin, vmax]`` linearly or, with ``scale="log"``, in log10. Values outside
the range are clamped to its ends. Opacity is turned into an extinction coefficient

    σ(v) = opacity(s(v)) / unit_distance      [1 / field length unit]

so a material of opacity 1 has optical depth 1 over ``unit_distance``; the integrators composite with
α = 1 − exp(−σ Δt), which is exact for any step Δt (Max 1995, "Optical models for direct volume
rendering"). Unset ``vmin``/``vmax`` default to the 1st and 99th percentiles of the field's histogram
(``vmin`` 0 for a positive field that varies by under 10 %).
"""

from __future__ import annotations

import functools
from typing import Literal

import numpy as np
import warp as wp
from pydantic import Field, field_validator

from ..errors import InvalidParameterError
from ..models import Model

#: Smallest positive value used on a log axis (values <= 0 map to the bottom of the range).
LOG_FLOOR = 1e-30


vec8 = wp.types.vector(length=8, dtype=wp.float32)


@wp.struct
class TransferParams:
    """Device-side transfer function: LUT of (r, g, b, σ) over the normalised axis."""

    lut: wp.array(dtype=wp.vec4)
    # Entry i: (c·α, α) of LUT bin i and its difference to bin i + 1, with α = 1 − exp(−σ·step) for one
    # full step (premultiplied): one contiguous load serves a linear interpolation.
    step_lut: wp.array(dtype=vec8)
    scale: float  # LUT position u = x·scale + bias, x the value on the mapped (linear or log10) axis
    bias: float
    log: int
    n: int


@wp.func
def lut_position(tf: TransferParams, v: float) -> float:
    """Position u ∈ [0, n − 1] of value ``v`` in the LUT (entry i sits at s = i / (n − 1))."""
    x = v
    if tf.log != 0:
        x = wp.log10(wp.max(v, 1.0e-30))
    return wp.clamp(x * tf.scale + tf.bias, 0.0, float(tf.n - 1))


@wp.func
def classify(tf: TransferParams, v: float) -> wp.vec4:
    """(r, g, b, σ) of value ``v``, linearly interpolated in the LUT."""
    u = lut_position(tf, v)
    i = wp.min(int(u), tf.n - 2)
    return wp.lerp(tf.lut[i], tf.lut[i + 1], u - float(i))


@wp.func
def classify_step(tf: TransferParams, v: float) -> wp.vec4:
    """Premultiplied (c·α, α) of value ``v`` over one full step, linearly interpolated in the step LUT.

    Baking α = 1 − exp(−σ Δt) per LUT entry (opacity correction, Engel et al. 2006, "Real-Time Volume
    Graphics", §9.1) saves an exponential per sample; with 1024 entries the interpolation differs from
    exp of the interpolated σ by O((Δσ·Δt)²), far below float32 image precision.
    """
    u = lut_position(tf, v)
    i = int(u)  # the last entry's slope is 0, so u = n − 1 needs no clamp
    f = u - float(i)
    b = tf.step_lut[i]
    return wp.vec4(b[0] + f * b[4], b[1] + f * b[5], b[2] + f * b[6], b[3] + f * b[7])


@wp.func
def segment_emission(tf: TransferParams, v: float, seg: float, shortened: bool) -> wp.vec4:
    """Premultiplied (c·α, α) of a ray segment of length ``seg`` whose sample is ``v``: from the step LUT
    for full-length segments, with α = 1 − exp(−σ seg) for the ``shortened`` last one."""
    e = wp.vec4()
    if shortened:
        e = classify(tf, v)
        a = 1.0 - wp.exp(-e[3] * seg)
        e = wp.vec4(e[0] * a, e[1] * a, e[2] * a, a)
    else:
        e = classify_step(tf, v)
    return e


@functools.cache
def colormap_table(name: str) -> np.ndarray:
    """The ``(N, 3)`` RGB table of matplotlib's colormap ``name`` (N = 256 for the named maps), kept on disk
    (:func:`fieldscope.cache.stored_array`, keyed by the matplotlib version) so that a command mapping its
    image does not import matplotlib (0.25 s of every command's start).

    Raises
    ------
    fieldscope.errors.InvalidParameterError
        No colormap of that name.
    """
    from importlib.metadata import version

    from ..cache import stored_array

    def build():
        import matplotlib

        try:
            cmap = matplotlib.colormaps[name]
        except KeyError:
            raise InvalidParameterError(
                f"unknown colormap {name!r} (try viridis, inferno, magma, plasma, gray, bone, coolwarm)"
            ) from None
        return cmap(np.arange(cmap.N))[:, :3]

    if not name or not all(c.isalnum() or c in "_-." for c in name):  # a key that is a safe file name
        raise InvalidParameterError(f"unknown colormap {name!r}")  # repr: one line, whatever it holds
    return stored_array("colormaps", f"{name}-matplotlib-{version('matplotlib')}", np.float64, build)


def colormap_rgb(name: str, s: np.ndarray) -> np.ndarray:
    """Colormap ``name`` at ``s`` (NaN black), exactly as matplotlib's lookup: entry ⌊s N⌋, clamped."""
    table = colormap_table(name)
    bad = np.isnan(s)
    rgb = table[_colormap_index(np.where(bad, 0.0, s), len(table))]
    if bad.any():
        rgb[bad] = 0.0
    return rgb


def _colormap_index(s: np.ndarray, n: int) -> np.ndarray:
    """matplotlib's entry of a table of ``n`` colours at (finite) ``s``: ⌊s n⌋, clamped to the table."""
    index = np.multiply(s, n)
    np.clip(index, 0, n - 1, out=index)
    return index.astype(np.intp)


class TransferFunction(Model):
    """Colour and opacity as functions of the field value.

    Both are defined on the normalised axis s ∈ [0, 1] spanning [``vmin``, ``vmax``] (linearly, or in
    log10 with ``scale="log"``); values outside the range are clamped to its ends. Opacity becomes the
    extinction coefficient σ = opacity / ``unit_distance`` (in 1 / field length unit), composited with
    α = 1 − exp(−σ Δt) (Max 1995, "Optical models for direct volume rendering"). Fields left ``None`` are
    filled in from the field by :meth:`resolved`.

    Parameters
    ----------
    colormap : str
        A matplotlib colormap name, used when ``colors`` is empty.
    colors : list of (s, r, g, b)
        Explicit colour points, s, r, g, b in [0, 1], interpolated linearly in s.
    opacity : list of (s, opacity)
        Piecewise-linear opacity control points (opacity dimensionless, ≥ 0; at least one point).
    gaussians : list of (centre, width, height)
        Opacity bumps height · exp(−(s − centre)² / 2 width²) added to the control points (centre and
        width on the s axis, width > 0; height in opacity).
    scale : {"linear", "log"}, optional
        Value axis; ``None`` = log when the field is positive and its 1st–99th percentiles span more than
        three decades (typical of astrophysical densities), else linear.
    vmin, vmax : float, optional
        Value range in field units; ``None`` = 1st / 99th percentile of the field.
    unit_distance : float, optional
        Length (field length units, > 0) over which opacity 1 gives optical depth 1; ``None`` = the field's
        default (a few voxel sizes for a grid, the median kernel support for particles).
    resolution : int
        Number of LUT entries, 2 to 65536.
    """

    where = "transfer"

    colormap: str = "inferno"
    colors: list[tuple[float, float, float, float]] = Field(default_factory=list)
    opacity: list[tuple[float, float]] = Field(default_factory=lambda: [(0.0, 0.0), (1.0, 1.0)])
    gaussians: list[tuple[float, float, float]] = Field(default_factory=list)
    scale: Literal["linear", "log"] | None = None
    vmin: float | None = None
    vmax: float | None = None
    unit_distance: float | None = Field(None, gt=0)
    resolution: int = Field(1024, ge=2, le=65536)

    @field_validator("colormap")
    @classmethod
    def _known_colormap(cls, name: str) -> str:
        colormap_table(name)
        return name

    @field_validator("gaussians")
    @classmethod
    def _positive_widths(cls, bumps):
        if any(width <= 0 for _, width, _ in bumps):
            raise ValueError("a gaussian's width must be positive")
        return bumps

    @field_validator("opacity")
    @classmethod
    def _sorted_points(cls, pts):
        if not pts:
            raise ValueError("opacity needs at least one control point")
        return sorted(pts)

    # ------------------------------------------------------------------ host side
    def resolved(self, field, from_image: bool = False) -> TransferFunction:
        """A copy with ``scale``, ``vmin``, ``vmax`` and ``unit_distance`` filled in from ``field``.

        Parameters
        ----------
        field : fieldscope.fields.Field
            The field drawn: its value percentiles give the range (``vmin`` 0 for a positive field that
            varies by under 10 %), its :meth:`~fieldscope.fields.Field.default_unit_distance` the unit
            distance.
        from_image : bool
            The image will set the open ends of the range and, unless the field names one, the scale
            (projections and MIP, whose values are line integrals and maxima, not field values): they stay
            ``None`` here, and the field's values are not looked at.

        Returns
        -------
        TransferFunction
            The resolved transfer function (range in field units, ``unit_distance`` in field length units).

        Raises
        ------
        fieldscope.errors.InvalidParameterError
            The range is not finite, ``vmin`` ≥ ``vmax`` (both given), or a log axis has ``vmin`` ≤ 0.
        """
        scale = self.scale or field.default_scale()
        unit = self.unit_distance if self.unit_distance is not None else field.default_unit_distance()
        if from_image:
            return self.model_copy(update=dict(scale=scale, unit_distance=float(unit)))
        if scale is None:
            lo, hi = field.percentiles((1.0, 99.0))
            scale = "log" if lo > 0 and hi > 1e3 * lo else "linear"
        vmin, vmax = self.vmin, self.vmax
        if vmin is None or vmax is None:
            lo, hi = field.percentiles((1.0, 99.0), positive=scale == "log")
            if scale == "linear" and lo > 0 and hi - lo < 0.1 * hi:
                # A nearly constant positive field (a liquid's density): its ±few % wiggles would be colour
                # noise, so the range starts at 0 and the body shows its shape.
                lo = 0.0
            vmin = lo if vmin is None else vmin
            vmax = hi if vmax is None else vmax
        if not (np.isfinite(vmin) and np.isfinite(vmax)):
            raise InvalidParameterError(f"transfer-function range [{vmin}, {vmax}] is not finite")
        if vmax <= vmin and self.vmin is not None and self.vmax is not None:
            raise InvalidParameterError(f"vmin ({vmin:g}) must be below vmax ({vmax:g})")
        if vmax <= vmin:
            # A constant field: open the range symmetrically so the value sits in the middle.
            pad = abs(vmin) * 0.5 or 0.5
            vmin, vmax = vmin - pad, vmax + pad
        if scale == "log" and vmin <= 0:
            raise InvalidParameterError(f"log scale needs vmin > 0 (got vmin={vmin:g})")
        return self.model_copy(update=dict(scale=scale, vmin=float(vmin), vmax=float(vmax), unit_distance=float(unit)))

    def axis(self) -> tuple[float, float]:
        """The value range on the mapped axis.

        Returns
        -------
        lo, hi : float
            ``vmin`` and ``vmax`` in field units, or their log10 for a log scale.

        Raises
        ------
        fieldscope.errors.InvalidParameterError
            The range is unset: :meth:`resolved` first.
        """
        if self.vmin is None or self.vmax is None:
            raise InvalidParameterError("transfer function has no range: resolve it against a field first")
        if self.scale == "log":
            return float(np.log10(self.vmin)), float(np.log10(self.vmax))
        return float(self.vmin), float(self.vmax)

    def normalise(self, values: np.ndarray) -> np.ndarray:
        """Normalised coordinate s ∈ [0, 1] of ``values`` (host version of the device lookup).

        Parameters
        ----------
        values : array_like
            Field values in field units.

        Returns
        -------
        numpy.ndarray
            s of each value (float64, same shape), clamped to [0, 1].
        """
        lo, hi = self.axis()
        x = np.asarray(values, dtype=np.float64)
        if self.scale == "log":
            x = np.log10(np.maximum(x, LOG_FLOOR))
        return np.clip((x - lo) / (hi - lo), 0.0, 1.0)

    def colour(self, s: np.ndarray) -> np.ndarray:
        """The colour at normalised coordinates ``s``.

        Parameters
        ----------
        s : array_like
            Normalised coordinates in [0, 1].

        Returns
        -------
        numpy.ndarray
            RGB in [0, 1], shape ``s.shape + (3,)``.
        """
        s = np.asarray(s, dtype=np.float64)
        if self.colors:
            pts = np.array(sorted(self.colors), dtype=np.float64)
            return np.stack([np.interp(s, pts[:, 0], pts[:, c]) for c in (1, 2, 3)], axis=-1)
        return colormap_rgb(self.colormap, s)

    def opacity_at(self, s: np.ndarray) -> np.ndarray:
        """The opacity at normalised coordinates ``s``: control points plus Gaussian bumps.

        Parameters
        ----------
        s : array_like
            Normalised coordinates in [0, 1].

        Returns
        -------
        numpy.ndarray
            Opacity (dimensionless, ≥ 0), same shape as ``s``.
        """
        s = np.asarray(s, dtype=np.float64)
        pts = np.array(self.opacity, dtype=np.float64)
        a = np.interp(s, pts[:, 0], pts[:, 1])
        for centre, width, height in self.gaussians:
            a = a + height * np.exp(-0.5 * ((s - centre) / width) ** 2)
        return np.maximum(a, 0.0)

    def bake(self) -> np.ndarray:
        """The lookup table the device interpolates.

        Returns
        -------
        numpy.ndarray
            ``resolution`` × 4 float32 of (r, g, b, σ) at s = i / (resolution − 1): colour in [0, 1] and
            extinction σ in 1 / field length unit.

        Raises
        ------
        fieldscope.errors.InvalidParameterError
            ``unit_distance`` is unset: :meth:`resolved` first.
        """
        if self.unit_distance is None:
            raise InvalidParameterError("transfer function has no unit_distance: resolve it first")
        s = np.linspace(0.0, 1.0, self.resolution)
        lut = np.empty((self.resolution, 4), dtype=np.float64)
        lut[:, :3] = self.colour(s)
        lut[:, 3] = self.opacity_at(s) / self.unit_distance
        return lut.astype(np.float32)

    def zero_opacity_bins(self) -> np.ndarray:
        """Prefix count of LUT entries with σ > 0, for empty-space tests.

        Returns
        -------
        numpy.ndarray
            Length ``resolution`` + 1 (int): entry i counts the entries below i with σ > 0.
        """
        return np.concatenate([[0], np.cumsum(self.bake()[:, 3] > 0)])

    def is_transparent(self, vlo: np.ndarray, vhi: np.ndarray) -> np.ndarray:
        """Where every value in [``vlo``, ``vhi``] classifies to σ = 0, for empty-space skipping.

        Conservative: one LUT bin of margin on each side absorbs float32 rounding on the device.

        Parameters
        ----------
        vlo, vhi : array_like
            Lower and upper value bounds in field units (e.g. per brick), of one shape.

        Returns
        -------
        numpy.ndarray of bool
            True where the whole interval is transparent.
        """
        n = self.resolution
        count = self.zero_opacity_bins()
        ilo = np.clip(np.floor(self.normalise(vlo) * (n - 1)).astype(np.int64) - 1, 0, n - 1)
        ihi = np.clip(np.ceil(self.normalise(vhi) * (n - 1)).astype(np.int64) + 1, 0, n - 1)
        return (count[ihi + 1] - count[ilo]) == 0

    def step_lut(self, step: float) -> np.ndarray:
        """The LUT premultiplied for one ray step (opacity correction, Engel et al. 2006, §9.1).

        Parameters
        ----------
        step : float
            Step length in field length units.

        Returns
        -------
        numpy.ndarray
            ``resolution`` × 4 float32 of (c·α, α) with α = 1 − exp(−σ · step).
        """
        lut = self.bake().astype(np.float64)
        alpha = -np.expm1(-lut[:, 3] * step)
        return np.concatenate([lut[:, :3] * alpha[:, None], alpha[:, None]], axis=1).astype(np.float32)

    def params(self, device: str, step: float | None = None) -> TransferParams:
        """Upload the LUTs and return the device struct.

        Parameters
        ----------
        device : str
            Warp device, ``cpu`` or ``cuda:N``.
        step : float, optional
            Ray step in field length units for the premultiplied step LUT (:meth:`step_lut`); ``None`` = the
            plain LUT in its place.

        Returns
        -------
        TransferParams
            The Warp struct read by :func:`classify` and :func:`classify_step`.
        """
        lo, hi = self.axis()
        p = TransferParams()
        lut = self.bake()
        p.lut = wp.array(lut, dtype=wp.vec4, device=device)
        steps = self.step_lut(step) if step else lut
        p.step_lut = wp.array(
            np.concatenate([steps, np.diff(steps, axis=0, append=steps[-1:])], axis=1), dtype=vec8, device=device
        )
        p.scale = (self.resolution - 1) / (hi - lo)
        p.bias = -lo * p.scale
        p.log = 1 if self.scale == "log" else 0
        p.n = self.resolution
        return p

    def map_scalar(self, image: np.ndarray, background=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Colour a scalar image (MIP, projection, slice) with the colour part of this transfer function.

        Parameters
        ----------
        image : numpy.ndarray
            H×W values in the image's units (field units for MIP and slices; the line integral, field
            units × length units, for projections), mapped through [``vmin``, ``vmax``].
        background : tuple of 3 float
            RGB in [0, 1] of non-finite pixels (rays that missed the data).

        Returns
        -------
        numpy.ndarray
            H×W×3 float RGB in [0, 1].
        """
        finite = np.isfinite(image)
        rgb = self.colour(self.normalise(np.where(finite, image, self.vmin)))
        rgb[~finite] = background
        return rgb

    def map_scalar8(self, image: np.ndarray, background=(0.0, 0.0, 0.0)) -> np.ndarray:
        """:meth:`map_scalar` rounded to 8 bits, H×W×3 uint8: the same bytes, looked up in a table of 8-bit
        colours for a named colormap (a third of the time for a 1024² image)."""
        from .film import to_uint8

        if self.colors:
            return to_uint8(self.map_scalar(image, background))
        finite = np.isfinite(image)
        table = to_uint8(colormap_table(self.colormap))
        rgb = table[_colormap_index(self.normalise(np.where(finite, image, self.vmin)), len(table))]
        rgb[~finite] = to_uint8(np.asarray(background, dtype=np.float64))
        return rgb


#: Colours of phases that have no transfer function of their own (tab10's first four).
PHASE_COLOURS = ((0.12, 0.47, 0.71), (1.0, 0.50, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16))


def phase_transfers(field, base: TransferFunction) -> list[TransferFunction]:
    """Default transfer functions of a multi-phase field's phases, unresolved: the file's (demo's) choice
    where it has one (``field.meta["phase_transfers"]``, by phase id), else ``base``'s opacity with one hue
    per phase (:data:`PHASE_COLOURS`)."""
    chosen = field.meta.get("phase_transfers", {})
    out = []
    for k, pid in enumerate(field.phase_ids()):
        if pid in chosen or str(pid) in chosen:
            out.append(TransferFunction.model_validate(chosen.get(pid, chosen.get(str(pid)))))
            continue
        r, g, b = PHASE_COLOURS[k % len(PHASE_COLOURS)]
        colours = [(0.0, 0.25 * r, 0.25 * g, 0.25 * b), (1.0, r, g, b)]
        out.append(base.model_copy(update=dict(colors=colours, vmin=None, vmax=None, scale=None)))
    return out


@wp.struct
class PhaseTransfers:
    """One transfer function per phase (multi-material rendering), their LUTs end to end.

    Phase k's entries start at ``start[k]``; ``scale``, ``bias``, ``log`` and ``n`` are as in
    :class:`TransferParams`, per phase.
    """

    lut: wp.array(dtype=wp.vec4)
    step_lut: wp.array(dtype=vec8)
    # Per phase (up to four), held in the struct itself: no loads per sample.
    start: wp.vec4i
    scale: wp.vec4
    bias: wp.vec4
    log: wp.vec4i
    n: wp.vec4i
    clear: wp.vec4i  # 1: value 0 is transparent (a phase absent from a sample costs no lookup)


@wp.func
def phase_emission(pt: PhaseTransfers, k: int, v: float, seg: float, shortened: bool) -> wp.vec4:
    """:func:`segment_emission` with phase ``k``'s transfer function."""
    x = v
    if pt.log[k] != 0:
        x = wp.log10(wp.max(v, 1.0e-30))
    n = pt.n[k]
    u = wp.clamp(x * pt.scale[k] + pt.bias[k], 0.0, float(n - 1))
    s = pt.start[k]
    e = wp.vec4()
    if shortened:
        i = wp.min(int(u), n - 2)
        e = wp.lerp(pt.lut[s + i], pt.lut[s + i + 1], u - float(i))
        a = 1.0 - wp.exp(-e[3] * seg)
        e = wp.vec4(e[0] * a, e[1] * a, e[2] * a, a)
    else:
        i = int(u)
        f = u - float(i)
        b = pt.step_lut[s + i]
        e = wp.vec4(b[0] + f * b[4], b[1] + f * b[5], b[2] + f * b[6], b[3] + f * b[7])
    return e


def phase_params(transfers, device: str, step: float) -> PhaseTransfers:
    """Upload one resolved transfer function per phase (step LUTs for ``step``)."""
    parts = [tf.params(device, step=step) for tf in transfers]
    sizes = [tf.resolution for tf in transfers]
    pt = PhaseTransfers()
    pt.lut = wp.array(np.concatenate([p.lut.numpy() for p in parts]), dtype=wp.vec4, device=device)
    pt.step_lut = wp.array(np.concatenate([p.step_lut.numpy() for p in parts]), dtype=vec8, device=device)
    if len(parts) > 4:
        raise InvalidParameterError(f"at most 4 phases can have their own transfer function (got {len(parts)})")

    def four(values, fill):
        return [*values, *[fill] * (4 - len(values))]

    pt.start = wp.vec4i(*four([int(x) for x in np.concatenate([[0], np.cumsum(sizes)[:-1]])], 0))
    pt.scale = wp.vec4(*four([float(p.scale) for p in parts], 1.0))
    pt.bias = wp.vec4(*four([float(p.bias) for p in parts], 0.0))
    pt.log = wp.vec4i(*four([int(p.log) for p in parts], 0))
    pt.n = wp.vec4i(*four(sizes, 2))
    pt.clear = wp.vec4i(*four([int(tf.opacity_at(tf.normalise(np.zeros(1)))[0] == 0.0) for tf in transfers], 1))
    return pt

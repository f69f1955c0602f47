"""One client's view in the explorer: its scene, its image size, and two-tier progressive rendering.

While the user interacts (and for :data:`IDLE` seconds after the last change) frames are rendered small
(at most :data:`INTERACTIVE_PIXELS`, fewer when a frame takes longer than :data:`INTERACTIVE_SECONDS`)
with the ``fast`` preset — the stochastic SPH renderer for particle
DVR — and sent as JPEG. Once idle, the view is rendered at full size with the scene's own settings, one
frame at a time, and sent after each frame until it has converged (:meth:`Viewer.target_frames`); the
converged image goes as PNG with the scene embedded. Grid and stochastic DVR average jittered frames with
independent random streams; exact particle DVR shows a full-size ``fast`` stochastic preview, then the
exact image. A change of view cancels the frame in progress between tiles (CPU) or rounds (CUDA) of its launch.

Every change bumps :attr:`Viewer.version`; a frame carries the version it was rendered for, so the server
drops frames that a newer request has made stale. :meth:`Viewer.close` (the client has gone) stops the frame
in progress between rounds of its launch, as a change does. The methods ``img_cols_rows``,
``process_resize_event`` and ``process_interaction_event`` follow trame's remote-controlled-area
protocol, so the viewer can be embedded there too.

Files lie under the data root: every path a client names is taken relative to the root (never to the
server's working directory), its symlinks resolved, and refused unless it lands under the root. Inside,
the scene keeps absolute paths; every scene a client is shown (``info``, ``session``, the scene embedded in
a converged PNG) names its file relative to the root, so no client learns where the root lies.
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import math
import threading
import time
from pathlib import Path

import numpy as np
from PIL import Image

from ..device import Cancelled, resolve, set_render_device
from ..errors import DataError, InvalidParameterError
from ..io import split_dataset_path
from ..models import one_line
from ..render import renderers
from ..render.film import png_bytes, rgba_to_rgb8
from ..render.renderer import default_renderer, load_field, render
from ..render.renderers.base import option_controls
from ..render.renderers.stochastic import StochasticOptions
from ..scene import DataSource, Scene
from .protocol import MAX_FRAMES, MAX_SIDE, InteractionEvent

#: Seconds without a change before the full-quality progressive frames start.
IDLE = 0.15
#: Most pixels of an interactive frame.
INTERACTIVE_PIXELS = 256 * 256
#: Fewest pixels of an interactive frame.
MIN_INTERACTIVE_PIXELS = 96 * 96
#: Seconds an interactive frame aims at: its pixel count follows the measured frame time.
INTERACTIVE_SECONDS = 0.2
#: Frames a converged DVR image averages, unless the scene asks for more.
PROGRESSIVE_FRAMES = 16
#: Orbit degrees per view width dragged.
ORBIT_DEGREES = 180.0
#: Bins of the histogram drawn behind the transfer-function editor.
HISTOGRAM_BINS = 128
#: Colormaps the page offers, with a preview strip of each.
COLORMAP_PRESETS = (
    "inferno", "magma", "plasma", "viridis", "cividis", "turbo", "gray", "bone", "hot", "coolwarm", "RdBu_r",
    "twilight",
)  # fmt: skip


class Viewer:
    """The view state of one explorer client.

    Parameters
    ----------
    scene
        The starting scene (its data source names a demo or a file).
    data_root
        Directory that every file the client names must lie under (relative paths are taken from it);
        the scene's own file too.
    device
        Warp device for the renders.
    frames
        What draws a frame: :func:`fieldscope.render` (the default), or under MPI all the ranks together
        (:meth:`fieldscope.distributed.service.Frames.render`).
    """

    def __init__(self, scene: Scene, data_root: Path | str, device: str = "auto", frames=None):
        self.frames = render if frames is None else frames
        self.data_root = Path(data_root).resolve()
        self.scene = self._rooted(scene)
        _check_limits(self.scene)
        self.device = device
        set_render_device(resolve(device))  # this thread's histograms sum densities on it
        self.closed = False
        self.width, self.height = scene.render.width, scene.render.height
        self.version = 0
        self._frame_id = 0
        self._interactive_pixels = INTERACTIVE_PIXELS
        self.changed = 0.0  # time of the last change
        self.resolved: Scene | None = None
        #: Held by every change of the view (the control thread) and by a frame's start and finish (the render
        #: thread): a frame renders without it, from the state it read, and keeps its result only if no change
        #: came meanwhile, so a change never interleaves with a frame's bookkeeping.
        self.lock = threading.RLock()
        self._drag: tuple[float, float, float, float] | None = None
        self._reset_accumulation()
        self.field = load_field(scene.data)

    # ------------------------------------------------------------------ trame remote-controlled area
    def img_cols_rows(self) -> tuple[int, int]:
        """The view's size in pixels (columns, rows)."""
        return self.width, self.height

    def process_resize_event(self, width: int, height: int) -> None:
        if not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE):
            raise InvalidParameterError(f"view {width}x{height} is outside 1..{MAX_SIDE} pixels per side")
        self.width, self.height = int(width), int(height)
        self._changed(reframe=True)

    def process_interaction_event(self, event: dict | InteractionEvent) -> None:
        """Orbit with the left button, pan with the right or middle button (or shift + left), zoom with the
        wheel; ``x``, ``y`` are in [0, 1] of the view."""
        if not isinstance(event, InteractionEvent):
            event = _checked(InteractionEvent, event, "event")
        kind, x, y = event.type, event.x, event.y
        cam = self._camera()
        if kind in ("LeftButtonPress", "RightButtonPress", "MiddleButtonPress"):
            pan = kind != "LeftButtonPress" or event.shiftKey
            self._drag = (x, y, cam, pan)
        elif kind == "MouseMove" and self._drag is not None:
            x0, y0, cam0, pan = self._drag
            if pan:
                scale = 0.5 * float(np.linalg.norm(np.ptp(self.field.view_bounds(), axis=0)))
                self.update_camera(dict(target=_panned(cam0, x - x0, y - y0, self.width / self.height, scale)))
            else:
                az = (cam0.azimuth or 0.0) - (x - x0) * ORBIT_DEGREES
                el = min(89.0, max(-89.0, (cam0.elevation or 0.0) + (y - y0) * ORBIT_DEGREES))
                self.update_camera(dict(azimuth=az, elevation=el))
        elif kind in ("LeftButtonRelease", "RightButtonRelease", "MiddleButtonRelease"):
            self._drag = None
            self._changed()
        elif kind == "MouseWheel":
            delta = event.delta
            self.update_camera(dict(zoom=cam.zoom * (math.pow(1.1, -math.copysign(1.0, delta)) if delta else 1.0)))
        else:
            raise InvalidParameterError(f"unknown interaction event '{kind}'")

    # ------------------------------------------------------------------ scene changes
    def _camera(self):
        return self._resolved().camera

    def update_camera(self, changes: dict) -> None:
        base = self._camera()
        camera = _validated(base, changes, "camera")  # checked before any value is used
        if "zoom" in changes and "distance" not in changes and "ortho_height" not in changes:
            # Zoom moves a framed camera in (or narrows an orthographic view) by the zoom ratio.
            ratio = base.zoom / camera.zoom
            moved = {}
            if base.distance and base.projection == "perspective":
                moved["distance"] = base.distance * ratio
            if base.ortho_height is not None:
                moved["ortho_height"] = base.ortho_height * ratio
            camera = _validated(camera, moved, "camera")
        self.scene = self.scene.model_copy(update=dict(camera=camera))
        self._changed()

    def update_transfer(self, changes: dict, phase: int | None = None) -> None:
        if "scale" in changes:  # a new axis: the range resolves afresh unless given
            changes = {"vmin": None, "vmax": None, **changes}
        if phase is None:
            tf = _validated(self._resolved().transfer, changes, "transfer")
            self.scene = self.scene.model_copy(update=dict(transfer=tf))
        else:
            phases = list(self._resolved().phases)
            self._check_phase(phase)
            phases[phase] = _validated(phases[phase], changes, "transfer")
            self.scene = self.scene.model_copy(update=dict(phases=phases))
        self._changed()

    def rescale(self, to: str, clip: float = 1.0, phase: int | None = None) -> None:
        """Set the transfer function's range to the ``clip`` … 100 − ``clip`` percentiles of the values in
        the whole field (``to="data"``) or of those in view (``to="visible"``)."""
        if phase is not None:
            self._check_phase(phase)
        tf = self._resolved().transfer if phase is None else self._resolved().phases[phase]
        values = self.field.sample_values()
        if to == "visible":
            values = values[self._in_view()]
        if tf.scale == "log":
            values = values[values > 0]
        values = values[np.isfinite(values)]
        if values.size == 0:
            where = "in view" if to == "visible" else "in the field"
            raise InvalidParameterError(f"no {'positive ' if tf.scale == 'log' else ''}values {where}")
        lo, hi = (float(v) for v in np.percentile(values, (clip, 100.0 - clip)))
        if hi <= lo:
            lo, hi = float(values.min()), float(values.max())
        self.update_transfer(dict(vmin=lo, vmax=hi), phase)

    def _check_phase(self, phase: int) -> None:
        count = len(self._resolved().phases)
        if not 0 <= phase < count:
            raise InvalidParameterError(f"phase {phase}: the image has {count} phase transfer functions")

    def _in_view(self) -> np.ndarray:
        """Mask of the field's sample values whose positions project into the image (all, if unknown)."""
        points = self.field.sample_positions()
        values = self.field.sample_values()
        if points is None or len(points) != len(values):
            return np.ones(len(values), dtype=bool)
        cam = self._resolved().camera.model_copy(update=dict(stereo=None, stereo_eye=None))  # a pair: its centre
        eye, right, up, forward = cam.frame()
        pw = cam.params(self.width, self.height)
        d = points - eye
        depth, u, v = d @ forward, d @ right, d @ up
        if cam.projection == "equirect":
            return np.ones(len(values), dtype=bool)
        if cam.projection == "fisheye":
            return np.arctan2(np.hypot(u, v), depth) <= pw.half_h
        if cam.projection == "perspective":
            ahead = depth > 0
            depth = np.where(ahead, depth, 1.0)
            return ahead & (np.abs(u / depth) <= pw.half_w) & (np.abs(v / depth) <= pw.half_h)
        return (np.abs(u) <= pw.half_w) & (np.abs(v) <= pw.half_h)

    def update_render(self, changes: dict) -> None:
        settings = _validated(self.scene.render, changes, "render")
        _check_limits(self.scene.model_copy(update=dict(render=settings)))
        name = settings.renderer_name
        if name is not None and name not in self._renderers(settings.mode):
            if "renderer" in changes:
                raise InvalidParameterError(
                    f"renderer '{name}' cannot draw '{settings.mode}' images of {self.field.kind} fields "
                    f"(available: {', '.join(self._renderers(settings.mode))})"
                )
            settings = settings.model_copy(update=dict(renderer=None))  # a new mode: its default renderer
        reset = {} if "step" in changes else {"step": None}
        if settings.renderer is not None:  # options the preset sets follow a new preset unless given
            given = changes.get("renderer") if isinstance(changes.get("renderer"), dict) else {}
            preset = {k: None for k in settings.renderer.preset_fields if k not in given}
            reset["renderer"] = settings.renderer.model_copy(update=preset)
        updates = dict(render=settings.model_copy(update=reset))
        if "mode" in changes and changes["mode"] != self.scene.render.mode:
            # Each mode has its own default projection (perspective DVR, orthographic integrals).
            updates["camera"] = self._camera().model_copy(update=dict(projection=None))
        self.scene = self.scene.model_copy(update=updates)
        self._changed()

    def set_scene(self, scene: Scene) -> None:
        """Show ``scene`` (a saved session); a file it names is taken relative to the data root and must lie
        under it."""
        scene = self._rooted(scene)
        _check_limits(scene)
        field = load_field(scene.data)
        self.scene, self.field = scene, field
        self.width = min(scene.render.width, MAX_SIDE)
        self.height = min(scene.render.height, MAX_SIDE)
        self._changed()

    def open(self, path: str, field: str | None = None, part: str | None = None, region=None) -> None:
        """Open a file under the data root (path traversal and absolute paths outside it refused), or only
        the box ``region`` of a snapshot (six numbers, :class:`~fieldscope.scene.DataSource`)."""
        data = DataSource(path=self.under_root(path), field=field, part=part, region=region)
        self.set_scene(Scene(data=data, render=self.scene.render.model_copy(update=dict(step=None))))

    def select(self, field: str | None = None, part: str | None = None) -> None:
        """Draw another field (or particle type) of the same data."""
        data = self.scene.data.model_copy(update=dict(field=field, part=part or self.scene.data.part))
        loaded = load_field(data)
        # A new field has its own value range and axis: its transfer function keeps shape and colours only.
        tf = self.scene.transfer.model_copy(update=dict(vmin=None, vmax=None, scale=None, unit_distance=None))
        self.scene = self.scene.model_copy(update=dict(data=data, transfer=tf, phases=[]))
        self.field = loaded
        self._changed()

    def under_root(self, path: str) -> str:
        """The absolute path of the file ``path`` names under the data root (see :func:`under_root`)."""
        return under_root(self.data_root, path)

    def _rooted(self, scene: Scene) -> Scene:
        return rooted(self.data_root, scene)

    def public(self, scene: Scene) -> Scene:
        """``scene`` as a client is shown it: its file relative to the data root."""
        return public(self.data_root, scene)

    def close(self) -> None:
        """The client has gone: the frame in progress stops between rounds, and no other starts."""
        self.closed = True

    def _changed(self, reframe: bool = False) -> None:
        with self.lock:
            self.version += 1
            self.changed = time.monotonic()
            self.resolved = None
            self._reset_accumulation()
        if reframe:
            cam = self.scene.camera.model_copy(update=dict(distance=None, ortho_height=None))
            self.scene = self.scene.model_copy(update=dict(camera=cam))

    def _reset_accumulation(self) -> None:
        self._sum = None
        self._last = None
        self._frames = 0

    def _resolved(self) -> Scene:
        """The scene with every default filled in (from the last frame, or resolved now)."""
        if self.resolved is None:
            self.resolved = self._full_size(self._base_scene(self.width, self.height).resolved(self.field))
        return self.resolved

    def keyframe(self, action: str, index: int | None = None) -> dict:
        """Add the current view as a keyframe of the scene's path (at ``index``, default the end), delete
        keyframe ``index``, or clear them; returns the ``path`` message (the path, public)."""
        from ..render.camera_path import Keyframe, KeyframePath

        path = self.scene.path if self.scene.path is not None and self.scene.path.kind == "keyframes" else None
        keys = list(path.keyframes) if path is not None else []
        if action == "add":
            tf = self._resolved().transfer
            key = Keyframe.of(self._camera(), vmin=tf.vmin, vmax=tf.vmax)
            keys.insert(len(keys) if index is None else min(index, len(keys)), key)
        elif action == "delete":
            if index is None or index >= len(keys):
                raise InvalidParameterError(f"keyframe {index}: the path has {len(keys)} keyframes")
            del keys[index]
        else:
            keys = []
        self.scene = self.scene.model_copy(update=dict(path=(path or KeyframePath()).model_copy(update=dict(
            keyframes=keys))))  # fmt: skip
        return {"type": "path", "path": self.scene.path.model_dump()}

    def movie_scene(self, preview: bool) -> Scene:
        """The scene a movie of this view draws: the view's size (even, for H.264) or, for a ``preview``,
        at most 160 pixels wide."""
        w, h = self.width, self.height
        if preview and w > 160:
            w, h = 160, max(2, round(160 * h / w))
        w, h = max(2, w - w % 2), max(2, h - h % 2)
        return self._base_scene(w, h)

    def session(self) -> dict:
        """The ``session`` message: the resolved scene, which reproduces the view."""
        return dict(type="session", scene=json.loads(self.public(self._resolved()).to_json()))

    def info(self, cause: str = "connect") -> dict:
        """The ``info`` message: the field's description, the fields and renderers to choose from, the
        resolved scene, colormap previews, and a histogram of the values over each transfer function's
        range (on its axis: log10 of the values for a log scale)."""
        sc = self._resolved()
        describe = self.field.describe()
        fields = list(describe.get("fields", {}) or [self.field.name])
        parts = []
        if self.scene.data.path is not None:
            from .. import io

            with contextlib.suppress(Exception):
                parts = list(io.describe(self.scene.data.path).get("parts", {}))
        return dict(
            type="info",
            cause=cause,
            field=describe,
            source=self.scene.data.path and Path(self.scene.data.path).name or f"demo {self.scene.data.demo}",
            fields=fields,
            selected=self.field.name,
            parts=parts,
            renderers=self._renderers(sc.render.mode),
            default_renderer=default_renderer(self.field, sc.render.mode).name,
            renderer_options={n: option_controls(renderers.get(n).options) for n in self._renderers(sc.render.mode)},
            scene=json.loads(self.public(sc).to_json()),
            histogram=self._histogram(sc.transfer),
            phase_histograms=[self._histogram(tf, phase=k) for k, tf in enumerate(sc.phases)],
            colormaps=_colormap_previews(),
        )

    def _renderers(self, mode: str) -> list[str]:
        """Renderers that can draw ``mode`` images of this field (as it is, or converted)."""
        return [n for n in renderers.names() if renderers.get(n).accepts(self.field.kind, mode)]

    def _histogram(self, tf, phase: int | None = None) -> dict:
        values = self.field.sample_values()
        if phase is not None and hasattr(self.field, "phase_values"):
            with contextlib.suppress(Exception):
                values = np.asarray(self.field.phase_values(phase).sample_values())
        log = tf.scale == "log"
        lo, hi = tf.axis()
        if log:
            values = np.log10(values[values > 0])
        try:
            counts, _ = np.histogram(values[np.isfinite(values)], bins=HISTOGRAM_BINS, range=(lo, hi))
        except ValueError:  # a range too wide (or too narrow) for distinct finite bins: nothing to draw
            counts = np.zeros(HISTOGRAM_BINS, dtype=np.int64)
        return dict(counts=[int(c) for c in counts], lo=float(lo), hi=float(hi), log=log)

    # ------------------------------------------------------------------ rendering
    def target_frames(self) -> int:
        """Frames until the image has converged: the scene's ``frames`` (at least 16) for DVR, which
        averages jittered frames; 2 for exact particle DVR (a preview, then the exact image); else 1 (phase-space
        sheets too: their DVR is exact at the pixel centres, with nothing to average)."""
        r = self.scene.render
        if self._preview_then_exact():
            return 2
        sheet = self.field.kind == "sheet" or (r.renderer_name or "").startswith("psea")
        return max(r.frames, PROGRESSIVE_FRAMES) if r.mode == "dvr" and not sheet else 1

    def _preview_then_exact(self) -> bool:
        """Exact particle DVR refines as a full-size stochastic preview, then the exact image.

        A ``fast`` stochastic frame (Piochowiak et al. 2020) costs about a twelfth of an exact one for 1 M
        particles; averaging enough of them to match the exact image would cost more than the exact frame.
        The exact frame is the stochastic renderer's cell-table walk at p = 1 (every particle, weight 1),
        which sums the same kernels as the ``exact`` ray marcher in about half its time.
        """
        r = self.scene.render
        exact = r.renderer_name in (None, "exact") or (r.renderer_name == "stochastic" and r.preset == "exact")
        return self._particles() and r.mode == "dvr" and exact

    def _particles(self) -> bool:
        """SPH particles (Arepo gas is read as its Voronoi cells, with no stochastic tier)."""
        return self.field.kind == "sph"

    def converged(self) -> bool:
        return self._frames >= self.target_frames()

    def interacting(self) -> bool:
        return self._drag is not None or time.monotonic() - self.changed < IDLE

    def next_frame(self) -> tuple[dict, bytes] | None:
        """Render the next frame: ``(header, image bytes)``, or ``None`` when the image has converged."""
        with self.lock:
            version = self.version
            if self.closed:
                return None
            tier = self._interactive if self.interacting() else None if self.converged() else self._progressive
        return None if tier is None else tier(version)

    def _base_scene(self, width: int, height: int) -> Scene:
        stereo = self.scene.camera.stereo
        if stereo == "side-by-side" and width > 1:  # each eye half the image
            width -= width % 2
        elif stereo == "top-bottom" and height > 1:
            height -= height % 2
        render_settings = self.scene.render.model_copy(update=dict(width=width, height=height, frames=1))
        return self.scene.model_copy(update=dict(render=render_settings))

    def _interactive(self, version: int) -> tuple[dict, bytes]:
        with self.lock:
            scale = min(1.0, math.sqrt(self._interactive_pixels / (self.width * self.height)))
            w, h = max(1, int(self.width * scale)), max(1, int(self.height * scale))
            sc = self._base_scene(w, h)
            r = sc.render
            fast = dict(preset="fast", step=None)
            if r.renderer is not None and r.renderer.preset_fields:
                fast["renderer"] = r.renderer.model_copy(update=dict.fromkeys(r.renderer.preset_fields))
            if self._particles() and r.mode == "dvr" and r.renderer_name in (None, "exact", "stochastic"):
                fast["renderer"] = _stochastic(r)
            sc = sc.model_copy(update=dict(render=r.model_copy(update=fast)))
            field = self.field
        t0 = time.perf_counter()
        try:
            result = self.frames(sc, field=field, device=self.device, cancel=lambda: self.closed)
        except Cancelled:  # the client has gone
            return dict(version=version, frames=0, converged=False, cancelled=True, tier="interactive"), b""
        seconds = time.perf_counter() - t0
        with self.lock:
            if version == self.version:
                self.resolved = self._full_size(result.scene)
            # Level of detail: the next interactive frame's pixel count aims at INTERACTIVE_SECONDS (a frame's
            # cost is close to proportional to its pixels); half-way steps keep one slow frame from overshooting.
            aim = w * h * math.sqrt(INTERACTIVE_SECONDS / max(seconds, 1e-3))
            self._interactive_pixels = int(min(INTERACTIVE_PIXELS, max(MIN_INTERACTIVE_PIXELS, aim)))
            header = self._header(version, result, 1, False, w, h, seconds)
        return {**header, "tier": "interactive"}, _jpeg(result.rgb8())

    def _progressive(self, version: int) -> tuple[dict, bytes]:
        cancelled = dict(version=version, frames=0, converged=False, cancelled=True, tier="progressive"), b""
        with self.lock:
            if version != self.version:
                return cancelled
            sc = self._base_scene(self.width, self.height)
            r = sc.render
            staged = self._preview_then_exact()
            preview = staged and self._frames == 0
            if staged:
                stage = dict(renderer=_stochastic(r), preset="fast" if preview else "exact")
                sc = sc.model_copy(update=dict(render=r.model_copy(update=stage)))
            first = 0 if staged else self._frames
            field = self.field
        t0 = time.perf_counter()
        try:
            # A change of view stops the frame between rounds of its launch: the old view is not wanted.
            stale = lambda: self.closed or version != self.version  # noqa: E731
            result = self.frames(sc, field=field, device=self.device, first_frame=first, cancel=stale)
        except Cancelled:
            return cancelled
        with self.lock:
            if version != self.version:  # changed meanwhile: this frame belongs to the old view
                return cancelled
            if not staged:
                self.resolved = self._full_size(result.scene)
            elif not preview:  # the session of the exact image names the renderer that made it
                self.resolved = result.scene
            if result.scene.render.mode == "dvr" and not staged:
                self._sum = result.raw.astype(np.float64) if self._sum is None else self._sum + result.raw
                self._frames += 1
                rgb8 = rgba_to_rgb8((self._sum / self._frames).astype(np.float32), result.scene.render.background)
            else:
                self._frames = 1 if preview else self.target_frames()
                rgb8 = result.rgb8()
            self._last = rgb8
            done = self.converged()
            session = self.public(self.resolved).to_json(indent=None) if done else None
            header = self._header(version, result, self._frames, done, self.width, self.height, 0.0)
        image = png_bytes(rgb8, session) if done else _jpeg(rgb8)
        header["ms"] = round(1000.0 * (time.perf_counter() - t0), 2)
        return header, image

    def _full_size(self, scene: Scene) -> Scene:
        """The session of the full-size image: the view's settings at its size, with the frames the
        converged image averages (a session that renders it again must average as many)."""
        size = dict(width=self.width, height=self.height)
        if not self._preview_then_exact():
            size["frames"] = self.target_frames()
        return scene.model_copy(update=dict(render=self.scene.render.model_copy(update=size)))

    def _header(self, version, result, frames, converged, w, h, seconds) -> dict:
        self._frame_id += 1
        return dict(
            id=self._frame_id,
            version=version,
            frames=frames,
            target=self.target_frames(),
            converged=converged,
            ms=round(1000.0 * seconds, 2),
            width=w,
            height=h,
            format="png" if converged else "jpeg",
            tier="progressive",
            device=result.device,
            renderer=result.renderer,
            camera=json.loads(result.scene.camera.model_dump_json()),
        )

    def screenshot(self) -> bytes:
        """The full-quality image (converging first if needed) as a PNG with the resolved scene embedded."""
        while not self.converged():
            self._progressive(self.version)
        return png_bytes(self._last, self.public(self.resolved).to_json(indent=None))


def _stochastic(settings) -> StochasticOptions:
    """The stochastic renderer's options for a preview of ``settings``: its probabilities from the preset."""
    sampling = settings.renderer.sampling if settings.renderer_name == "stochastic" else "importance"
    return StochasticOptions(sampling=sampling)


def _validated(model, changes: dict, what: str):
    """``model`` with ``changes`` applied, validated (a one-line error names the bad field)."""
    return _checked(type(model), {**model.model_dump(), **changes}, what)


def _checked(model_type, values: dict, what: str):
    """``values`` validated as a ``model_type`` (a one-line error names the bad field)."""
    from pydantic import ValidationError

    try:
        return model_type.model_validate(values)
    except ValidationError as e:
        raise InvalidParameterError(one_line(e, what)) from None


def under_root(root: Path, path: str) -> str:
    """The absolute path of the file ``path`` names (relative to ``root``, an absolute path as it is,
    ``:dataset`` kept), symlinks resolved; a one-line :class:`DataError` unless it is an existing file under
    ``root`` (itself resolved)."""
    if "\x00" in path:
        raise InvalidParameterError("a path with a NUL character")
    shown = path if path.isprintable() else repr(path)  # a client's name may hold a line break
    file, dataset = split_dataset_path(path)
    try:
        target = (root / file).resolve()
        inside = target.is_relative_to(root)
        is_file = inside and target.is_file()
        exists = is_file or (inside and target.exists())
    except (OSError, RuntimeError) as e:  # a name too long, a symlink loop
        raise DataError(f"{shown}: cannot be opened ({getattr(e, 'strerror', None) or e})") from None
    if not inside:
        raise DataError(f"{shown}: outside the data root")
    if not is_file:
        raise DataError(f"{shown}: {'not a file' if exists else 'no such file'} under the data root")
    return str(target) + (f":{dataset}" if dataset else "")


def rooted(root: Path, scene: Scene) -> Scene:
    """``scene`` with its file (if any) resolved under ``root`` (:func:`under_root`)."""
    return scene if scene.data.path is None else _with_path(scene, under_root(root, scene.data.path))


def public(root: Path, scene: Scene) -> Scene:
    """``scene`` (its file resolved under ``root``) as a client is shown it: the file relative to ``root``."""
    if scene.data.path is None:
        return scene
    file, dataset = split_dataset_path(scene.data.path)
    return _with_path(scene, Path(file).relative_to(root).as_posix() + (f":{dataset}" if dataset else ""))


def _with_path(scene: Scene, path: str) -> Scene:
    return scene.model_copy(update=dict(data=scene.data.model_copy(update=dict(path=path))))


def _check_limits(scene: Scene) -> None:
    """Refuse work no view needs: more than :data:`MAX_FRAMES` frames to average."""
    if scene.render.frames > MAX_FRAMES:
        raise InvalidParameterError(f"render.frames: {scene.render.frames} exceeds {MAX_FRAMES}")


def _panned(cam, dx: float, dy: float, aspect: float, scale: float) -> tuple[float, float, float]:
    """The target of ``cam`` moved so that the point under the pointer follows a drag of (``dx``, ``dy``)
    view widths and heights (a view from the target itself: ``scale`` field units per view height)."""
    _, right, up, _ = cam.frame()
    if cam.projection == "ortho":
        height = cam.ortho_height
    elif cam.projection == "perspective" and cam.distance > 0:
        height = 2.0 * cam.distance * math.tan(math.radians(cam.fov) / 2)
    else:  # an eye at the target (fisheye, equirect): a drag across the view moves it a bounding radius
        height = scale
    shift = -dx * height * aspect * right + dy * height * up
    return tuple(float(t) for t in np.asarray(cam.target) + shift)


@functools.cache
def _colormap_previews() -> dict[str, list[str]]:
    """Each preset colormap sampled at 32 points, as CSS hex colours (for the page's preview strips)."""
    import matplotlib

    out = {}
    for name in COLORMAP_PRESETS:
        rgb = matplotlib.colormaps[name](np.linspace(0.0, 1.0, 32))[:, :3]
        out[name] = ["#" + "".join(f"{round(255 * c):02x}" for c in row) for row in rgb]
    return out


def _jpeg(rgb8: np.ndarray, quality: int = 85) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(rgb8).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()

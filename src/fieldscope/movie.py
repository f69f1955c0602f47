"""Movies: a camera path over one field or over a time series of snapshots, written as H.264 MP4.

Every frame is first written as a PNG (its scene embedded, so any frame reproduces itself) into a frames
folder, atomically; the MP4 is then encoded from them by the ffmpeg that the ``imageio-ffmpeg`` wheel
carries (no system ffmpeg). A movie stopped part way keeps every frame it wrote, and ``resume`` draws only
the frames missing, or those whose PNG was drawn for another movie (each frame records what it shows).

What is fixed for the whole movie: the field's preparation (done once per process and field: every frame
draws the same field object), the transfer-function range (set, else from the first frame, or from the last
snapshot of a series) and the random streams (every frame draws with the scene's seed and frame 0's streams,
so a stochastic renderer's noise does not flicker). Frames are spread over ``jobs`` processes, or over the
MPI ranks a launcher started, frame i on worker i mod N.
"""

from __future__ import annotations

import glob
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from . import progress
from .errors import DataError, InvalidParameterError
from .render import camera_path
from .scene import Scene

#: The PNG text field that records what a movie frame shows (its job): resume redraws frames that differ.
FRAME_KEY = "movie-frame"


@dataclass
class Frame:
    """One frame of a movie: its index, the scene it draws (camera and range set) and its label."""

    index: int
    scene: Scene
    label: str = ""

    def job(self) -> str:
        return json.dumps({"index": self.index, "scene": json.loads(self.scene.to_json(indent=None)),
                           "label": self.label}, sort_keys=True)  # fmt: skip


@dataclass
class MovieResult:
    """A finished movie: the MP4, its frame count and rate, the frames drawn now and kept from before, the
    PNG folder (``None`` once removed) and the seconds it took."""

    output: Path
    frames: int
    fps: float
    drawn: int
    kept: int
    frames_dir: Path | None
    seconds: float


# ------------------------------------------------------------------------------------------------ series
def snapshot_order(files: list[Path]) -> list[tuple[Path, float, str]]:
    """The snapshots of a series in the order of their header time (or of falling redshift), each with its
    sort key and its label (``t = …`` or ``z = …``).

    Raises
    ------
    fieldscope.errors.DataError
        A file's header holds neither a time nor a redshift, or the files mix the two.
    """
    from .io import describe

    keyed = []
    for f in files:
        d = describe(f)
        if d.get("time") is not None:
            keyed.append((f, "t", float(d["time"]), f"t = {float(d['time']):.4g}"))
        elif d.get("redshift") is not None:
            z = max(float(d["redshift"]), 0.0)
            keyed.append((f, "z", -z, f"z = {z:.2f}"))
        else:
            raise DataError(f"{f}: its header has no time or redshift to order the series by")
    if len({k[1] for k in keyed}) > 1:
        raise DataError("the series mixes snapshots with times and with redshifts: give one kind")
    keyed.sort(key=lambda k: k[2])
    return [(f, key, label) for f, _, key, label in keyed]


def series_files(pattern: str) -> list[Path]:
    """The files a glob ``pattern`` names (at least two, for a series)."""
    files = sorted(Path(p) for p in glob.glob(os.path.expanduser(pattern)))
    files = [f for f in files if f.is_file()]
    if len(files) < 2:
        raise DataError(f"'{pattern}' names {len(files)} file(s): a time series needs two or more")
    return files


def is_pattern(text: str | None) -> bool:
    return text is not None and any(c in text for c in "*?[")


# ------------------------------------------------------------------------------------------------- frames
def plan_frames(scene: Scene, path, field, snapshots=None, per_snapshot: int = 1) -> list[Frame]:
    """The frames of a movie of ``scene`` (its transfer function already fixed) along ``path``: one camera
    per frame (:func:`fieldscope.render.camera_path.cameras`, framed on ``field``); with ``snapshots`` (from
    :func:`snapshot_order`) each snapshot drawn for ``per_snapshot`` consecutive frames while the camera
    moves on."""
    r = scene.render
    if snapshots:
        path = path.model_copy(update=dict(frames=len(snapshots) * per_snapshot))
    resolved = scene.resolved(field)
    views = camera_path.cameras(path, resolved.camera, field.view_bounds(), r.width / r.height)
    frames = []
    for i, (cam, scalars) in enumerate(views):
        update = dict(camera=cam)
        tf = {k: v for k, v in scalars.items() if k in ("vmin", "vmax")}
        if tf:
            update["transfer"] = scene.transfer.model_copy(update=tf)
        label = ""
        if snapshots:
            file, _, label = snapshots[i // per_snapshot]
            update["data"] = scene.data.model_copy(update=dict(path=os.path.abspath(file)))
        elif "time" in scalars:
            label = f"t = {scalars['time']:.4g}"
        frames.append(Frame(i, scene.model_copy(update=update), label))
    return frames


def fixed_range(scene: Scene, field, device: str) -> Scene:
    """``scene`` with its transfer function's range fixed: DVR from the field (its histogram), projections
    and MIP from a frame of the scene's own view (their values come from the image)."""
    from .render.renderer import render

    if scene.transfer.vmin is not None and scene.transfer.vmax is not None and scene.transfer.scale is not None:
        return scene
    if scene.render.mode in ("projection", "mip"):
        tf = render(scene, field=field, device=device).scene.transfer
    else:
        tf = scene.resolved(field).transfer
    return scene.model_copy(update=dict(transfer=tf))


def labelled(rgb: np.ndarray, label: str) -> np.ndarray:
    """``rgb`` with ``label`` written in its top-left corner, white on a dark band."""
    if not label:
        return rgb
    image = Image.fromarray(rgb)
    draw = ImageDraw.Draw(image)
    scale = max(1, rgb.shape[0] // 256)
    box = draw.textbbox((0, 0), label)
    band = Image.new("RGB", (box[2] + 6, box[3] + 6), (0, 0, 0))
    ImageDraw.Draw(band).text((3, 2), label, fill=(255, 255, 255))
    band = band.resize((band.width * scale, band.height * scale), Image.NEAREST)
    image.paste(band, (4 * scale, 4 * scale))
    return np.asarray(image)


def frame_path(frames_dir: Path, index: int) -> Path:
    return frames_dir / f"frame_{index:06d}.png"


def is_drawn(frames_dir: Path, frame: Frame) -> bool:
    """Whether ``frame``'s PNG is there and was drawn for this frame (a resume keeps it)."""
    png = frame_path(frames_dir, frame.index)
    if not png.exists():
        return False
    try:
        with Image.open(png) as im:
            return im.text.get(f"fieldscope:{FRAME_KEY}") == frame.job()
    except (OSError, ValueError):
        return False


def draw_frame(frame: Frame, frames_dir: Path, device: str, field=None) -> int:
    """Render ``frame`` and write its PNG (the scene embedded, what it shows recorded); returns its index."""
    from .render.film import write_png
    from .render.renderer import render

    result = render(frame.scene, field=field, device=device)
    rgb = labelled(result.rgb8(), frame.label)
    write_png(frame_path(frames_dir, frame.index), rgb, result.scene.to_json(indent=None), {FRAME_KEY: frame.job()})
    return frame.index


def _worker_frame(job: tuple) -> int:
    frame, frames_dir, device = job
    return draw_frame(frame, Path(frames_dir), device)


def encode(frames_dir: Path, count: int, output: Path, fps: float) -> None:
    """Encode the ``count`` PNG frames as H.264 (yuv420p, for every player) at ``fps``; the movie appears
    under its name only once whole (ffmpeg is told the format by the temporary name's ``.mp4``)."""
    import imageio.v2 as imageio

    from .render.film import atomic_write

    def write(tmp: Path) -> None:
        writer = imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                    pixelformat="yuv420p", macro_block_size=2, ffmpeg_log_level="error")  # fmt: skip
        try:
            for i in range(count):
                with Image.open(frame_path(frames_dir, i)) as im:
                    writer.append_data(np.asarray(im.convert("RGB")))
        finally:
            writer.close()

    atomic_write(output, write, suffix=".part.mp4")


def check_movie(scene: Scene, output: Path) -> None:
    """One-line refusals before any work: the output's kind and an image H.264 cannot hold."""
    r = scene.render
    if output.suffix.lower() != ".mp4":
        raise InvalidParameterError(f"{output}: a movie is written as .mp4")
    if r.width % 2 or r.height % 2:
        raise InvalidParameterError(f"H.264 needs an even width and height (got {r.width}x{r.height})")
    if output.is_dir():
        raise InvalidParameterError(f"{output}: is a folder, not a movie file")


def make_movie(
    scene: Scene,
    path,
    output: str | Path,
    frames_dir: str | Path | None = None,
    resume: bool = False,
    snapshots: list[Path] | None = None,
    per_snapshot: int = 1,
    device: str = "auto",
    jobs: int = 1,
    comm=None,
    field=None,
) -> MovieResult | None:
    """Draw and encode a movie of ``scene`` along ``path`` (a :data:`~fieldscope.render.camera_path.CameraPath`).

    Parameters
    ----------
    scene
        What each frame draws; its camera starts the path (projection, stereo, framing).
    path
        The camera path (keyframes, orbit, flythrough, zoom); its ``frames`` and ``fps``.
    output
        The ``.mp4`` to write.
    frames_dir
        Where the PNG frames go and stay; ``None``: a folder beside ``output`` removed once it is encoded.
    resume
        Keep the frames already drawn for this movie in ``frames_dir`` and draw the rest.
    snapshots
        A time series (files): one snapshot per ``per_snapshot`` frames, in header-time order.
    device
        ``auto``, ``cpu`` or ``cuda:N``.
    jobs
        Processes drawing frames at once (each loads the field once).
    comm
        An ``mpi4py`` communicator of several ranks: rank r draws frames r, r + N, … and rank 0 encodes
        (the other ranks return ``None``).
    field
        A field object to draw instead of loading ``scene.data`` (one process only).

    Returns
    -------
    MovieResult or None
        The movie's facts (``None`` on MPI ranks other than 0).
    """
    from .render.renderer import drawn_field, load_field

    t0 = time.perf_counter()
    output = Path(output).expanduser()
    check_movie(scene, output)
    if jobs < 1:
        raise InvalidParameterError(f"--jobs must be at least 1 (got {jobs})")
    if field is not None and (jobs > 1 or snapshots):
        raise InvalidParameterError(
            "a field object is drawn in this process only: give its file for --jobs or a series"
        )
    order = snapshot_order(snapshots) if snapshots else None
    if order:  # the range (and framing) of the last snapshot
        scene = scene.model_copy(update=dict(data=scene.data.model_copy(update=dict(path=str(order[-1][0])))))
    ref = drawn_field(scene, field if field is not None else load_field(scene.data))
    scene = fixed_range(scene, ref, device)
    frames = plan_frames(scene, path, ref, order, per_snapshot)
    keep = frames_dir is not None
    folder = Path(frames_dir).expanduser() if keep else output.with_name(output.stem + "_frames")
    rank, size = (comm.rank, comm.size) if comm is not None and comm.size > 1 else (0, 1)
    if rank == 0:
        folder.mkdir(parents=True, exist_ok=True)
    if size > 1:
        comm.Barrier()
    done = {f.index for f in frames if resume and is_drawn(folder, f)}
    todo = [f for f in frames if f.index not in done and f.index % size == rank]
    with progress.stage("movie frames", what=output.name, total=len(frames)) as bar:
        for _ in done:
            bar.update()
        if jobs > 1 and todo:
            with ProcessPoolExecutor(jobs, mp_context=_spawn()) as pool:
                futures = [pool.submit(_worker_frame, (f, str(folder), device)) for f in todo]
                for fut in as_completed(futures):
                    fut.result()
                    bar.update()
        else:
            for f in todo:
                draw_frame(f, folder, device, field if not order else None)
                bar.update()
    if size > 1:
        comm.Barrier()
        if rank != 0:
            return None
    encode(folder, len(frames), output, path.fps)
    if not keep:
        for i in range(len(frames)):
            frame_path(folder, i).unlink(missing_ok=True)
        try:
            folder.rmdir()
        except OSError:  # something else is in it: leave it
            pass
    return MovieResult(output, len(frames), path.fps, len(frames) - len(done), len(done), folder if keep else None,
                       time.perf_counter() - t0)  # fmt: skip


def _spawn():
    import multiprocessing

    return multiprocessing.get_context("spawn")

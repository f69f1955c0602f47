"""The ``fieldscope render`` command: its arguments, the scene they make, and the files it writes.

Arguments override a ``--session``'s settings; what a new file, mode or size makes stale (the framing, the
colour range) is reset so that it is filled in from the new data.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from . import cli_renderers, progress
from .errors import InvalidParameterError
from .models import one_line

EPILOG_RENDER = """examples:
  fieldscope render -o demo.png                           built-in demo, defaults everywhere
  fieldscope render head_128x256x256_uint8.raw --tf bone --camera-azimuth 90 -o head.png
  fieldscope render ct.nii.gz --mode mip --json -o mip.png
  fieldscope render --session head.png --width 1024 --height 1024 -o head_big.png
  fieldscope render --demo bubble --renderer stochastic --preset fast -o fast.png
  fieldscope render --demo sheet --renderer psea --k 16 -o caustics.png

Unset options take sensible defaults: the camera frames the data, the transfer-function range is the
1st-99th percentile of the field, the step is half a voxel. The PNG embeds the full scene, so
--session IMAGE.png reproduces it exactly.
"""


def numbers(text: str, n: int, what: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise InvalidParameterError(f"{what}: expected {n} numbers separated by ',' (got '{text}')") from None
    if len(values) != n:
        raise InvalidParameterError(f"{what}: expected {n} numbers separated by ',' (got {len(values)})")
    if not all(np.isfinite(values)):
        raise InvalidParameterError(f"{what}: numbers must be finite (got '{text}')")
    return values


def _points(text: str, n: int, what: str) -> list[tuple[float, ...]]:
    try:
        pts = [tuple(float(x) for x in p.split(":")) for p in text.split(",") if p.strip()]
    except ValueError:
        raise InvalidParameterError(f"{what}: expected numbers like {'0:0,1:1' if n == 2 else 'c:w:h'}") from None
    if not pts or any(len(p) != n for p in pts):
        raise InvalidParameterError(f"{what}: each point needs {n} numbers separated by ':'")
    if not all(np.isfinite(x) for p in pts for x in p):
        raise InvalidParameterError(f"{what}: numbers must be finite (got '{text}')")
    return pts


def region_arguments(group, recentres: bool = False) -> None:
    """Add ``--region``, ``--centre`` and ``--radius`` to an argument group (``recentres``: ``--centre`` alone
    re-centres a periodic box, as ``render`` and ``explore`` have always done)."""
    group.add_argument(
        "--region",
        metavar="X0,Y0,Z0,X1,Y1,Z1",
        help="SWIFT/Gadget/Arepo HDF5: read only this box (file length units, as stored: comoving), with the "
        "particles whose support reaches into it; a box crossing a periodic box's face wraps",
    )
    centre = "re-centre a periodic box on this point (file units), wrapping; " if recentres else ""
    group.add_argument(
        "--centre", metavar="X,Y,Z", help=f"{centre}with --radius: the centre of the cube --region reads"
    )
    group.add_argument("--radius", type=float, metavar="R", help="with --centre: read the cube of half-side R")


def region_from_args(a, recentres: bool = False) -> list[float] | None:
    """The region the arguments name (``[x0, y0, z0, x1, y1, z1]``) or ``None``; one-line errors."""
    from .io.region import Region

    if a.radius is not None and a.region is not None:
        raise InvalidParameterError("give --region or --centre with --radius, not both")
    if a.radius is not None:
        if a.centre is None:
            raise InvalidParameterError("--radius needs --centre X,Y,Z (the cube of half-side R around it)")
        return Region.around(numbers(a.centre, 3, "--centre"), a.radius).numbers
    if a.centre is not None and not recentres:
        raise InvalidParameterError("--centre needs --radius R (the cube of half-side R around the centre)")
    return None if a.region is None else Region.parse(a.region, "--region").numbers


def add_parser(sub) -> None:
    """Add the ``render`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "render",
        help="render a field to a PNG",
        epilog=EPILOG_RENDER,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Render a field (a file, a built-in demo, or a saved session) to a PNG.",
    )
    scene_arguments(p)
    _output_arguments(p.add_argument_group("output"))


def scene_arguments(p, progressive: str = "--frames") -> None:
    """The arguments that describe a scene (data, rendering, camera, transfer function): ``render``'s and
    ``movie``'s (:func:`scene_from_args`), whose ``progressive`` flag sets the frames each image averages."""
    _data_arguments(p.add_argument_group("data"))
    _rendering_arguments(p.add_argument_group("rendering"), progressive)
    _camera_arguments(p.add_argument_group("camera"))
    _transfer_arguments(p.add_argument_group("transfer function"))


def _data_arguments(src) -> None:
    src.add_argument("file", nargs="?", help="data file (.raw, .npy, .nrrd/.nhdr, .nii[.gz], file.h5:/dataset)")
    src.add_argument(
        "--demo", help="built-in demo: shells (default), marschner_lobb, sph_clumps, bubble, sheet, voronoi_cloud"
    )
    src.add_argument("--session", metavar="S", help="scene to reproduce: a .json session or a fieldscope PNG")
    src.add_argument("--field", help="field (dataset) name, for files with several")
    src.add_argument("--kernel", help="SPH kernel: cubic, quartic, quintic, wendland_c2/c4/c6 (default: the code's)")
    src.add_argument(
        "--physical", action="store_true", help="cosmological snapshots: physical units (comoving × a/h, masses / h)"
    )
    region_arguments(src, recentres=True)
    src.add_argument(
        "--lagrangian-ids",
        choices=["ijk", "kji"],
        help="dark matter as a sheet (--renderer psea): how particle IDs give the Lagrangian grid point, "
        "ijk: id - base = (i N + j) N + k, x slowest (default); kji: x fastest (base = the smallest ID)",
    )
    src.add_argument(
        "--part",
        help="particle type: gas (default; dm in files without gas and for --renderer psea), dm, stars; PySPH: an "
        "array name or all; Phantom also dust, boundary, bulge, sinks or all",
    )


def _rendering_arguments(how, progressive: str) -> None:
    how.add_argument(
        "--mode",
        choices=["dvr", "mip", "projection", "slice"],
        help="image kind (default dvr): dvr (emission-absorption colour), mip (largest value along each ray; NaN, "
        "drawn as the background, where a ray meets no data), projection (line integral along each ray; 0 where "
        "a ray misses the data, for every field kind; SPH attributes other than density and mass: their "
        "mass-weighted mean, NaN where no mass), slice (the value on a plane; NaN off the data)",
    )
    cli_renderers.add_arguments(how)
    how.add_argument(
        "--single-phase",
        action="store_true",
        help="SPH with phases: one transfer function for all particles (default: one per phase)",
    )
    norm = how.add_mutually_exclusive_group()
    norm.add_argument(
        "--normalise",
        action="store_true",
        help="SPH: Shepard-normalised interpolation (default: on for multi-phase images; recommended with "
        "--renderer stochastic, whose normalised estimate is near-exact where the data are near constant)",
    )
    norm.add_argument("--no-normalise", action="store_true", help="SPH: plain SPH sums, never normalised")
    how.add_argument(
        "--preset",
        choices=["exact", "quality", "fast"],
        help="accuracy preset (default quality): the ray step of DVR and MIP; for SPH projections how large "
        "particles are drawn (exact: every particle's exact pixel integral, slow; quality/fast: a positive, "
        "mass-conserving B-spline image pyramid, ~2e-4 / ~1e-3 L1 from exact); for --renderer stochastic the sampling "
        "probabilities (exact: all particles; quality: pmin 0.0005, pmax 1; fast: pmin 0.0005, pmax 0.06)",
    )
    how.add_argument("--interpolation", choices=["nearest", "trilinear"], help="grid sampling (default trilinear)")
    how.add_argument(
        "--step",
        type=float,
        help="ray-marching step in field length units (default: preset); refused when a ray across the data "
        "would take more than 10^6 steps",
    )
    how.add_argument("--slice-axis", choices=["x", "y", "z"], help="slice normal (mode slice, default z)")
    how.add_argument("--slice-position", type=float, help="slice plane coordinate (default: the centre)")
    how.add_argument(
        progressive,
        type=int,
        dest="progressive_frames",
        help="progressive frames averaged (jittered, with independent stochastic draws; default 1)",
    )
    how.add_argument("--seed", type=int, help="random seed of the jitter and of the stochastic draws")
    how.add_argument("--device", default="auto", help="auto (default: cuda:0 if present), cpu, cuda:N")
    how.add_argument(
        "--memory-budget",
        metavar="SIZE",
        help="the most host memory this process may use, e.g. 2.5G or 800M (each rank's under mpirun: data "
        "one rank cannot hold renders over more ranks); what does not fit is refused in one line before it "
        "is read or allocated. Default: $FIELDSCOPE_MEMORY_BUDGET, else the memory available",
    )


def _camera_arguments(cam) -> None:
    cam.add_argument("--width", type=int, help="image width in pixels (default 512)")
    cam.add_argument("--height", type=int, help="image height in pixels (default 512)")
    cam.add_argument(
        "--camera",
        choices=["perspective", "ortho", "fisheye", "equirect", "stereo"],
        help="projection (default: perspective for dvr, ortho otherwise): fisheye is equidistant (a dome master "
        "at --fov 180), equirect a 2:1 360° panorama from the eye (default: the data's centre), stereo a "
        "side-by-side perspective pair (see --stereo)",
    )
    cam.add_argument(
        "--eye", metavar="X,Y,Z", help="eye position in the file's length units, inside the data or out (default: "
        "on the orbit about the target; fisheye and equirect: at the target)"
    )  # fmt: skip
    cam.add_argument("--target", metavar="X,Y,Z", help="the point looked at (default: the data's centre)")
    cam.add_argument(
        "--stereo",
        choices=["side-by-side", "top-bottom"],
        help="a stereo pair in one image, the left eye left or on top (perspective: parallel eyes meeting at the "
        "target's depth; equirect: omni-directional stereo, usually top-bottom)",
    )
    cam.add_argument(
        "--eye-separation", type=float, metavar="L", help="stereo eye distance in length units (default: 1/30 of "
        "the distance to the target)"
    )  # fmt: skip
    cam.add_argument("--camera-azimuth", type=float, metavar="DEG", help="orbit azimuth; 0 looks along -z")
    cam.add_argument("--camera-elevation", type=float, metavar="DEG", help="orbit elevation; 90 looks down -y")
    cam.add_argument(
        "--up",
        choices=["+x", "-x", "+y", "-y", "+z", "-z"],
        help="world axis shown up in the image (default +y; +z or -z for most CT volumes)",
    )
    cam.add_argument("--zoom", type=float, help="magnification of the auto-framed view (default 1)")
    cam.add_argument(
        "--fov", type=float, metavar="DEG", help="field of view: vertical for perspective (default 30), across the "
        "circle for fisheye (default 180, up to 360)"
    )  # fmt: skip


def _transfer_arguments(tf) -> None:
    tf.add_argument("--tf", metavar="COLORMAP", help="matplotlib colormap (default inferno)")
    tf.add_argument("--vmin", type=float, help="bottom of the value range (default: 1st percentile)")
    tf.add_argument("--vmax", type=float, help="top of the value range (default: 99th percentile)")
    axis = tf.add_mutually_exclusive_group()
    axis.add_argument("--log", action="store_true", help="logarithmic value axis")
    axis.add_argument(
        "--linear",
        action="store_true",
        help="linear value axis (default: log when the field spans more than 3 decades)",
    )
    tf.add_argument("--opacity", metavar="S:A,...", help="opacity control points on [0,1] (default 0:0,1:1)")
    tf.add_argument("--gaussian", action="append", metavar="C:W:H", help="add an opacity bump (repeatable)")
    tf.add_argument(
        "--unit-distance", type=float, help="length over which opacity 1 gives optical depth 1 (default: 4 voxels)"
    )
    tf.add_argument("--background", metavar="R,G,B", help="background colour in [0,1] (default 0,0,0)")


def _output_arguments(out) -> None:
    out.add_argument(
        "-o",
        "--output",
        required=True,
        help="image to write, its format by suffix: .png (the scene is embedded, so --session reproduces it), "
        ".jpg/.jpeg, .tif/.tiff, .webp (pixels only: no embedded session; add --save-session); missing folders "
        "are created",
    )
    out.add_argument(
        "--save-raw",
        metavar="OUT.npy",
        help="also save the linear float image: H x W x 4 premultiplied RGBA for dvr, H x W for the scalar modes "
        "(projection: the line integral, 0 where a ray misses, so sum x pixel area is the integral in view; mip "
        "and slice: NaN where a ray has no sample); its folder must exist",
    )
    out.add_argument(
        "--save-session", metavar="S.json", help="also save the resolved scene as JSON (its folder must exist)"
    )
    out.add_argument("--json", action="store_true", help="print timing and image facts as one JSON object")
    out.add_argument("--no-progress", action="store_true", help=NO_PROGRESS_HELP)


#: The help of ``--no-progress`` (render and resample).
NO_PROGRESS_HELP = (
    "draw no progress bars (shown on stderr when it is a terminal, for stages over 2 s: reading, mesh and "
    "table building, preparation; FIELDSCOPE_PROGRESS=1 forces them, 0 turns them off)"
)


def _given(**values) -> dict:
    return {k: v for k, v in values.items() if v is not None}


def scene_from_args(a):
    """The scene the arguments describe, over the ``--session``'s (one-line errors)."""
    from .scene import Scene

    scene = Scene.load(a.session) if a.session else Scene()
    data = _data_from_args(a, scene)
    # Framing and range saved in a session for other data no longer apply; for the same data they do.
    new_data = data.model_dump() != scene.data.model_dump()
    new_mode = a.mode is not None and a.mode != scene.render.mode
    r = _render_from_args(a, scene)
    try:
        return Scene.model_validate(
            {
                **scene.model_dump(),
                "data": data.model_dump(),
                "render": {**scene.render.model_dump(), **r},
                "camera": {**scene.camera.model_dump(), **_camera_from_args(a, new_data, new_mode, r)},
                "transfer": {**scene.transfer.model_dump(), **_transfer_from_args(a, new_data, new_mode)},
            }
        )
    except ValidationError as e:
        raise InvalidParameterError(one_line(e)) from None


def _data_from_args(a, scene):
    from .io import split_dataset_path
    from .scene import DataSource

    upd = {}
    if a.file and a.demo:
        raise InvalidParameterError("give a FILE or --demo, not both")
    if a.file:
        file, dataset = split_dataset_path(a.file)
        upd = dict(path=str(file.expanduser().resolve()) + (f":{dataset}" if dataset else ""), demo=None)
    elif a.demo:
        upd = dict(path=None, demo=a.demo)
    upd.update(_given(field=a.field, part=a.part))
    options = dict(scene.data.options)
    options.update(_given(kernel=a.kernel, lagrangian=a.lagrangian_ids))
    if a.physical:
        options["physical"] = True
    region = region_from_args(a, recentres=True)
    if region is not None:
        upd["region"] = region
    elif a.centre is not None:
        options["centre"] = numbers(a.centre, 3, "--centre")
    if options != scene.data.options:
        upd["options"] = options
    return DataSource(**{**scene.data.model_dump(), **upd})


def _render_from_args(a, scene) -> dict:
    r = _given(
        mode=a.mode,
        preset=a.preset,
        interpolation=a.interpolation,
        step=a.step,
        slice_axis=a.slice_axis,
        slice_position=a.slice_position,
        frames=a.progressive_frames,
        seed=a.seed,
        width=a.width,
        height=a.height,
    )
    if a.single_phase:
        r["multiphase"] = False
    if a.normalise or a.no_normalise:
        r["normalise"] = bool(a.normalise)
    if a.background:
        r["background"] = tuple(numbers(a.background, 3, "--background"))
    if a.preset is not None or a.mode is not None:
        r.setdefault("step", None)
    r["renderer"] = cli_renderers.renderer_spec(a, scene.render.renderer, a.preset is not None)
    return r


def _camera_from_args(a, new_data: bool, new_mode: bool, render: dict) -> dict:
    projection, stereo = a.camera, a.stereo
    if projection == "stereo":
        projection, stereo = "perspective", stereo or "side-by-side"
    c = _given(
        projection=projection, azimuth=a.camera_azimuth, elevation=a.camera_elevation, zoom=a.zoom, fov=a.fov,
        up=a.up, stereo=stereo, eye_separation=a.eye_separation,
        eye=tuple(numbers(a.eye, 3, "--eye")) if a.eye else None,
        target=tuple(numbers(a.target, 3, "--target")) if a.target else None,
    )  # fmt: skip
    if new_mode:  # the new mode's own view and colour range
        c.setdefault("projection", None)
        if a.mode == "slice":
            c.setdefault("azimuth", None)
            c.setdefault("elevation", None)
    reframed = {"zoom", "fov", "projection", "up", "eye", "target"}
    if new_data or reframed & c.keys() or {"width", "height"} & render.keys():
        c.update(distance=None, ortho_height=None)
    if "projection" in c and "fov" not in c:
        c["fov"] = None  # the new projection's own default
    if new_data and "target" not in c:
        c["target"] = None
    return c


def _transfer_from_args(a, new_data: bool, new_mode: bool) -> dict:
    t = _given(colormap=a.tf, vmin=a.vmin, vmax=a.vmax, unit_distance=a.unit_distance)
    if a.log or a.linear:
        t["scale"] = "log" if a.log else "linear"
    if a.opacity:
        t["opacity"] = _points(a.opacity, 2, "--opacity")
    if a.gaussian:
        t["gaussians"] = [p for g in a.gaussian for p in _points(g, 3, "--gaussian")]
    if new_data or a.log or a.linear or new_mode:
        t.setdefault("vmin", None)
        t.setdefault("vmax", None)
    if new_data:
        t.setdefault("unit_distance", None)
    return t


def _check_outputs(a) -> None:
    """Refuse, before any work, outputs that could not be written: a folder as ``-o``, an image format that is
    not supported, a ``--save-raw`` / ``--save-session`` into a folder that does not exist."""
    from .render.film import image_format

    out = Path(a.output)
    if out.is_dir():
        raise InvalidParameterError(f"-o {out}: is a folder; name the image file to write")
    image_format(out)
    parent = next(p for p in out.absolute().parents if p.exists())  # -o creates missing folders
    if not parent.is_dir():
        raise InvalidParameterError(f"-o {out}: {parent} is a file, not a folder")
    for option, value, suffix in (("--save-raw", a.save_raw, ".npy"), ("--save-session", a.save_session, ".json")):
        if value is None:
            continue
        path = Path(value)
        if path.suffix.lower() != suffix:
            raise InvalidParameterError(f"{option} {path}: the file must end in {suffix}")
        if path.is_dir():
            raise InvalidParameterError(f"{option} {path}: is a folder; name the file to write")
        if not path.absolute().parent.is_dir():
            raise InvalidParameterError(f"{option} {path}: folder {path.absolute().parent} does not exist")


def _write_outputs(a, result) -> None:
    """Write the image and the ``--save-raw`` / ``--save-session`` files: each one whole or not at all, and
    none of them if any fails (or the run is interrupted) part way."""
    from .render.film import atomic_write

    written = []
    outputs = [(Path(a.output), result.save)]
    if a.save_raw:
        outputs.append((Path(a.save_raw), lambda p: atomic_write(p, lambda tmp: save_npy(tmp, result.raw))))
    if a.save_session:
        outputs.append((Path(a.save_session), result.scene.save))
    try:
        for path, write in outputs:
            write(path)
            written.append(path)
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        raise


#: When this module was imported: the start of a command whose process start is not known.
_IMPORTED = time.perf_counter()


def process_age() -> float:
    """Wall-clock seconds since this process started (interpreter start-up and imports included, as a user
    waits for them; 10 ms resolution); without ``/proc``, since the command line was imported."""
    try:
        fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
        started = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22 of stat(5): start time after boot
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return max(uptime - started, 0.0)
    except (OSError, ValueError, IndexError):
        return time.perf_counter() - _IMPORTED


def save_npy(path: Path, array: np.ndarray) -> None:
    with open(path, "wb") as f:  # a file object: np.save would append .npy to the temporary name
        np.save(f, array)


def _apply_memory_budget(a) -> None:
    """``--memory-budget``: checked, then set for this process as :data:`~fieldscope.render.memory.BUDGET_VARIABLE`
    (which every memory check reads)."""
    from .render.memory import BUDGET_VARIABLE, parse_size

    if getattr(a, "memory_budget", None) is not None:
        parse_size(a.memory_budget)
        os.environ[BUDGET_VARIABLE] = a.memory_budget


def cmd_render(a, cancel=None, started: float | None = None) -> int:
    """Render the scene the arguments describe; ``cancel`` is asked between rounds of the work, and
    ``started`` (a :func:`time.perf_counter` value) is when the command began, for ``total_seconds``."""
    started = time.perf_counter() if started is None else started
    from .distributed import world
    from .render.film import image_format
    from .render.renderer import render

    _check_outputs(a)
    _apply_memory_budget(a)
    scene = scene_from_args(a)
    comm = world()  # one of several MPI ranks: each draws its box, rank 0 writes the image
    timings = progress.Timings()
    with progress.reporting(timings):
        result = render(scene, device=a.device, cancel=cancel, comm=comm)
    if result is None:
        return 0
    _write_outputs(a, result)
    embedded = image_format(a.output) == "PNG"
    if a.json:
        stages = {**timings.seconds, **result.extra.get("stages", {})}  # the ranks' render and composite
        facts = {**result.info(), "stages": stages, "total_seconds": time.perf_counter() - started}
        print(json.dumps({**facts, "output": str(a.output), "session_embedded": embedded}))
    else:
        r = result.scene.render
        note = "" if embedded else " (no embedded session: only .png carries one)"
        print(
            f"wrote {a.output}: {r.width}x{r.height} {r.mode} of '{result.field_name}', {r.frames} frame(s) "
            f"in {result.seconds:.2f} s on {result.device}{note}"
        )
    return 0

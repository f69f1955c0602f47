"""``fieldscope movie``: a camera path over a field, a session or a time series, written as an MP4."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from . import cli_render
from .errors import InvalidParameterError

EPILOG = """examples:
  fieldscope movie --demo bubble --renderer stochastic --path orbit --frames 120 -o orbit.mp4
  fieldscope movie head.raw --path orbit --elevation 20 --frames 90 --fps 30 --frames-dir frames/ -o head.mp4
  fieldscope movie 'snap_*.hdf5' --part dm --renderer psea --path orbit --frames-per-snapshot 30 -o series.mp4
  fieldscope movie --session view.json --path zoom --zoom-to 8 --frames 60 -o zoom.mp4
  fieldscope movie FILE --path flythrough --through 0,0,0:5,5,5:10,0,10 --frames 200 -o fly.mp4

A stopped movie keeps the frames it drew (in --frames-dir, or a folder beside the movie); run the same
command with --resume to draw only the rest. A session's saved path (its "path", e.g. from the explorer's
keyframes) is used when --path is not given.
"""


def add_parser(sub) -> None:
    """Add the ``movie`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "movie",
        help="render a camera path (or a time series) to an MP4",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Render a movie along a camera path: an orbit, a flythrough, a zoom or the keyframes of a "
        "session, over one field or a time series of snapshots ('snap_*.hdf5', ordered by header time).",
    )
    cli_render.scene_arguments(p, progressive="--samples")
    m = p.add_argument_group("movie")
    m.add_argument(
        "--path",
        choices=["orbit", "flythrough", "zoom", "keyframes"],
        help="camera path (default: the session's path, else orbit); keyframes: the session's keyframes",
    )
    m.add_argument(
        "--frames", type=int, help="frames in all (default 120; a series: snapshots x --frames-per-snapshot)"
    )
    m.add_argument("--fps", type=float, help="frames per second (default 30)")
    m.add_argument("--turns", type=float, help="orbit: full turns about the target (default 1)")
    m.add_argument("--elevation", type=float, metavar="DEG", help="orbit: elevation (default: the camera's)")
    m.add_argument("--through", metavar="X,Y,Z:X,Y,Z:...", help="flythrough: the points the eye passes through")
    m.add_argument("--zoom-to", type=float, metavar="Z", help="zoom: the last frame's magnification (default 4)")
    m.add_argument(
        "--frames-per-snapshot", type=int, default=1, metavar="K", help="a series: hold each snapshot for K frames"
    )
    m.add_argument("--jobs", type=int, default=1, metavar="N", help="processes drawing frames at once (default 1)")
    m.add_argument("--frames-dir", metavar="DIR", help="also keep the PNG frames here (each with its session)")
    m.add_argument("--resume", action="store_true", help="keep the frames already drawn for this movie")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", required=True, help="the .mp4 to write (H.264)")
    o.add_argument("--json", action="store_true", help="print the movie's facts as one JSON object")
    o.add_argument("--no-progress", action="store_true", help=cli_render.NO_PROGRESS_HELP)


def path_from_args(a, scene):
    """The camera path the arguments (over the session's) describe."""
    from pydantic import TypeAdapter, ValidationError

    from .models import one_line
    from .render.camera_path import CameraPath

    saved = scene.path.model_dump() if scene.path is not None else None
    kind = a.path or (saved["kind"] if saved else "orbit")
    spec = dict(saved) if saved and saved["kind"] == kind else {"kind": kind}
    if kind == "keyframes" and not saved:
        raise InvalidParameterError("--path keyframes: the session has no keyframes (add them in the explorer)")
    given = dict(frames=a.frames, fps=a.fps)
    if kind == "orbit":
        given.update(turns=a.turns, elevation=a.elevation)
    elif kind == "zoom":
        given.update(start=scene.camera.zoom, end=a.zoom_to)
    elif kind == "flythrough" and a.through:
        given["points"] = [tuple(cli_render.numbers(p, 3, "--through")) for p in a.through.split(":")]
    spec.update({k: v for k, v in given.items() if v is not None})
    try:
        return TypeAdapter(CameraPath).validate_python(spec)
    except ValidationError as e:
        raise InvalidParameterError(one_line(e, "path")) from None


def cmd_movie(a) -> int:
    """Render the movie the arguments describe."""
    from .distributed import world
    from .movie import is_pattern, make_movie, series_files

    files = None
    if is_pattern(a.file):
        files = series_files(a.file)
        a.file = str(files[-1])
    if a.frames_per_snapshot < 1:
        raise InvalidParameterError(f"--frames-per-snapshot must be at least 1 (got {a.frames_per_snapshot})")
    scene = cli_render.scene_from_args(a)
    path = path_from_args(a, scene)
    result = make_movie(scene, path, a.output, a.frames_dir, a.resume, files, a.frames_per_snapshot, a.device,
                        a.jobs, world())  # fmt: skip
    if result is None:
        return 0
    if a.json:
        facts = dict(output=str(result.output), frames=result.frames, fps=result.fps, drawn=result.drawn,
                     kept=result.kept, seconds=result.seconds, frames_per_second=result.frames / result.seconds,
                     frames_dir=None if result.frames_dir is None else str(result.frames_dir))  # fmt: skip
        print(json.dumps(facts))
    else:
        kept = f" ({result.kept} kept from before)" if result.kept else ""
        print(
            f"wrote {Path(result.output)}: {result.frames} frames at {result.fps:g} fps in {result.seconds:.1f} s{kept}"
        )
    return 0

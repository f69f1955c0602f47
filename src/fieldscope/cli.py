"""The ``fieldscope`` command line: render, info, compare (the contract is in DESIGN.md).

Every failure a user can fix prints one line, ``fieldscope: error: ...``, on stderr and exits with 2.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import cli_compress, cli_movie, cli_render, cli_renderers, progress
from .errors import FieldscopeError, InvalidParameterError


def cmd_resample(a) -> int:
    from .io import load
    from .render.film import atomic_write
    from .resample import grid_of

    out = Path(a.output)
    if out.suffix.lower() != ".npy":
        raise InvalidParameterError(f"-o {out}: the output must be a .npy file")
    if out.is_dir():
        raise InvalidParameterError(f"-o {out}: is a folder; name the .npy file to write")
    extra = {"part": a.part} if a.part else {}
    if a.kernel:
        extra["kernel"] = a.kernel
    region = cli_render.region_from_args(a)
    if region is not None:
        extra["region"] = region
    field = load(a.file, field=a.field, **extra)
    method = a.method or "exact"
    try:
        grid = grid_of(field, a.grid, method, a.device)
    except InvalidParameterError as e:
        raise InvalidParameterError(f"{a.file}: {e}") from None
    out.parent.mkdir(parents=True, exist_ok=True)
    sidecar = {
        **grid.sidecar(),
        "method": method,
        "source": str(a.file),
        **({"region": region} if region is not None else {}),
    }
    side = out.with_suffix(".json")
    atomic_write(out, lambda tmp: cli_render.save_npy(tmp, grid.values))
    try:
        atomic_write(side, lambda tmp: tmp.write_text(json.dumps(sidecar, indent=2)))
    except BaseException:  # the grid without its sidecar would load with the wrong spacing
        out.unlink(missing_ok=True)
        raise
    total = float(grid.values.astype(np.float64).sum() * np.prod(grid.spacing))
    summary = {"output": str(out), "dims": [int(x) for x in grid.dims], **sidecar}
    masses = field.masses if field.kind == "sph" else getattr(field, "attributes", {}).get("masses")  # or cells'
    if grid.name == "density" and masses is not None and region is None:
        summary.update(mass_grid=total, mass_particles=float(masses.sum()))
    if "bytes_read" in getattr(field, "meta", {}):
        summary["bytes_read"] = field.meta["bytes_read"]
    print(json.dumps(summary) if a.json else f"wrote {out}: {'x'.join(map(str, grid.dims))} {method} {grid.name}")
    return 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text!r}")
    return value


def cmd_info(a) -> int:
    from .io import describe

    region = cli_render.region_from_args(a)
    d = describe(a.file) if region is None else describe(a.file, region=region)
    if a.ranks is not None:
        from . import io
        from .distributed.run import split

        field = io.load(a.file) if region is None else io.load(a.file, region=region)
        d["ranks"] = split(field, a.ranks)
    if a.json:
        print(json.dumps(d))
    else:
        for k, v in d.items():
            if k == "ranks":
                print(f"split over {len(v)} ranks:")
                for r in v:
                    ghosts = f", {r['ghosts']:,} ghosts" if "ghosts" in r else ""
                    box = " – ".join("(" + ", ".join(f"{x:.4g}" for x in r[c]) + ")" for c in ("lo", "hi"))
                    print(f"  rank {r['rank']}: {r['elements']:,} elements{ghosts}, box {box}")
            elif isinstance(v, dict):
                print(f"{k}:")
                for kk, vv in v.items():
                    print(f"  {kk}: {vv}")
            else:
                print(f"{k}: {v}")
    return 0


def cmd_compare(a) -> int:
    from .metrics import compare
    from .neural.quality import compare_volumes, is_volume_file

    volumes = [is_volume_file(x) for x in (a.a, a.b)]
    if any(volumes):
        if not all(volumes):
            raise InvalidParameterError(f"{a.a}, {a.b}: compare takes two images or two volumes, not one of each")
        if a.error_map:
            raise InvalidParameterError("--error-map applies to images; two volumes are compared by their numbers")
        m = compare_volumes(a.a, a.b, device=a.device)
        if a.json:
            print(json.dumps(m))
        else:
            print(f"volume PSNR: {m['volume_psnr']:.2f} dB (on the reference's range)")
            print(f"max error: {m['max_error']:.6g}, RMSE: {m['rmse']:.6g}")
            print(f"DVR image PSNR: {m['image_psnr']:.2f} dB, SSIM: {m['image_ssim']:.5f}")
        return 0
    m = compare(a.a, a.b, error_image=a.error_map)
    if a.json:
        print(json.dumps(m))
    else:
        if m["rmse_255"] is not None:
            print(f"RMSE (0-255): {m['rmse_255']:.4f}")
        print(f"RMSE (linear): {m['rmse_linear']:.6g}")
        print(f"PSNR: {m['psnr']:.2f} dB")
        print(f"SSIM: {m['ssim']:.5f}")
        if a.error_map:
            print(f"error map: {a.error_map}")
    return 0


def cmd_explore(a) -> int:
    from .app.server import explore
    from .distributed import world

    comm = world()  # under mpirun: rank 0 serves the page, every rank draws its box of each frame
    if comm is not None and comm.rank != 0:
        from .distributed.service import serve

        serve(comm)
        return 0
    explore(
        a.file,
        demo=a.demo,
        field=a.field,
        part=a.part,
        region=cli_render.region_from_args(a),
        session=a.session,
        host=a.host,
        port=a.port,
        data_root=a.data_root,
        device=a.device,
        open_browser=not a.no_browser,
        token=not a.no_token,
        max_clients=a.max_clients,
        comm=comm,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fieldscope",
        description="Volume rendering of scalar fields on and off grids (CPU and NVIDIA GPU, one Warp source).",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    cli_render.add_parser(sub)
    cli_movie.add_parser(sub)
    cli_compress.add_parsers(sub)
    rs = sub.add_parser(
        "resample",
        help="resample SPH particles or Voronoi cells onto a regular grid (.npy + JSON sidecar)",
        description="Resample an SPH field onto a regular grid: 'exact' integrates each particle's kernel over "
        "every voxel (mass conserved), 'point' samples voxel centres; Arepo gas as Voronoi cells with "
        "voronoi-nearest / voronoi-linear (voxel centres) or voronoi-mean (volume-weighted voxel means). The "
        ".npy (indexed [x, y, z]) and its .json sidecar load back with fieldscope render.",
    )
    rs.add_argument("file", help="particle file")
    rs.add_argument("--grid", type=int, required=True, metavar="N", help="voxels along the longest side")
    rs.add_argument(
        "--method",
        choices=["exact", "point", "voronoi-nearest", "voronoi-linear", "voronoi-mean"],
        help="particles: exact (default, mass-conserving kernel integrals) or point; Voronoi cells (Arepo gas): "
        "voronoi-nearest or voronoi-linear at voxel centres, voronoi-mean (mass-conserving voxel means)",
    )
    rs.add_argument("--field", help="field to resample (default density)")
    rs.add_argument("--part", help="particle type: gas (default), dm, stars; Phantom also dust, sinks, all")
    rs.add_argument("--kernel", help="SPH kernel (default: the file's code's)")
    cli_render.region_arguments(rs)
    rs.add_argument("--device", default="auto", help="auto, cpu, cuda:N")
    rs.add_argument("--json", action="store_true", help="print one JSON object")
    rs.add_argument("--no-progress", action="store_true", help=cli_render.NO_PROGRESS_HELP)
    rs.add_argument("-o", "--output", required=True, help="output .npy")
    e = sub.add_parser(
        "explore",
        help="explore a field in the browser (orbit, transfer-function editor, progressive refinement)",
        description="Serve the explorer for a file or a demo: open the printed address in a browser. The "
        "renderer runs here (on the GPU when present); while you drag, frames come small and fast, then "
        "refine progressively. Files opened from the page must lie under --data-root. The page must come from "
        "the printed address, which carries a random token; other web pages and other host names are refused.",
    )
    e.add_argument("file", nargs="?", help="data file to start with")
    e.add_argument("--demo", help="built-in demo instead of a file (default shells)")
    e.add_argument("--session", metavar="S", help="start from a saved scene (.json, or a fieldscope PNG)")
    e.add_argument("--field", help="field to draw")
    e.add_argument("--part", help="particle type or PySPH array")
    cli_render.region_arguments(e)
    e.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    e.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    e.add_argument(
        "--data-root",
        help="directory the page may open files under (default: the directory of the file, or of the session's file)",
    )
    e.add_argument("--device", default="auto", help="auto, cpu, cuda:N")
    e.add_argument("--no-browser", action="store_true", help="do not open the page in a browser")
    e.add_argument(
        "--no-token",
        action="store_true",
        help="serve without the token (anyone who can reach the address may connect; other web pages and host "
        "names are still refused)",
    )
    e.add_argument("--max-clients", type=int, default=16, metavar="N", help="pages served at once (default 16)")
    i = sub.add_parser(
        "info",
        help="describe a data file: kind, dimensions, fields, units, bounds",
        description="Describe a data file: kind, dimensions, fields, units, bounds, value range.",
    )
    i.add_argument("file", help="data file (or file.h5 to list its datasets)")
    cli_render.region_arguments(i)
    i.add_argument("--json", action="store_true", help="print one JSON object")
    i.add_argument(
        "--ranks",
        type=_positive_int,
        metavar="N",
        help="how the data would be split over N MPI ranks: each rank's box, the elements it owns and its ghosts",
    )
    rl = sub.add_parser(
        "renderers",
        help="list the renderers: the field kinds and modes each draws, its options",
        description="List the renderers, the field kinds and image modes each draws (and the kinds it draws "
        "once converted), and their options with defaults.",
    )
    rl.add_argument("--json", action="store_true", help="print one JSON list")
    c = sub.add_parser(
        "compare",
        help="RMSE, PSNR and SSIM between two images, or two volumes",
        description="Compare image A against reference B (PNG, or .npy from --save-raw): RMSE on the 0-255 "
        "scale and linear, PSNR, SSIM. Two volumes (any grid files: .raw, .npy with its sidecar, NRRD, NIfTI, "
        "HDF5, compressed fields) give the volume PSNR on B's range, the largest and RMS error, and the PSNR "
        "and SSIM of A's DVR image against B's at B's default camera and transfer function.",
    )
    c.add_argument("a", help="image or volume to assess")
    c.add_argument("b", help="reference image or volume")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.add_argument("--error-map", metavar="OUT.png", help="write |A-B| as a colour image (images)")
    c.add_argument("--device", default="auto", help="auto, cpu, cuda:N (the volumes' DVR images)")
    return p


#: Set when SIGINT or SIGTERM arrives; the render's launches ask it between rounds, so the work stops within
#: one round of a frame.
_INTERRUPTED = threading.Event()


class Interrupted(BaseException):
    """SIGINT or SIGTERM during a command (a BaseException, as KeyboardInterrupt is: no handler swallows it)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _interrupt(signum, frame) -> None:
    if _INTERRUPTED.is_set():  # a second signal while the first unwinds: let the cleanup finish
        return
    _INTERRUPTED.set()
    raise Interrupted(signum)


@contextmanager
def _signals_stop_the_work():
    """SIGINT and SIGTERM raise :class:`Interrupted` in the main thread (temporary files go with the
    unwinding); the previous handlers come back afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _INTERRUPTED.clear()
    previous = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv=None) -> int:
    """Run the command line; the exit status: 0, 2 for bad input, 128 + the signal's number (130 for
    SIGINT, 143 for SIGTERM) when interrupted."""
    # The command's whole time (--json total_seconds): from the process's start when this process runs it
    # (the console script), from here when a caller passes its arguments.
    started = time.perf_counter() - (cli_render.process_age() if argv is None else 0.0)
    args = build_parser().parse_args(argv)
    if argv is None:  # this process is the command: what it frees goes back to the system
        from .render.memory import return_freed_memory

        return_freed_memory()
    code = _run(args, started)
    if argv is None and args.command != "explore":
        # This process is the command and its outputs are written: tearing the interpreter down (freeing
        # every array, Warp's shutdown) would keep the user waiting another second for nothing.
        sys.stdout.flush()
        sys.stderr.flush()
        from .distributed import finalize

        finalize()
        os._exit(code)
    return code


def _run(args, started: float) -> int:
    handler = {
        "render": functools.partial(cli_render.cmd_render, cancel=_INTERRUPTED.is_set, started=started),
        "info": cmd_info,
        "compare": cmd_compare,
        "resample": cmd_resample,
        "explore": cmd_explore,
        "renderers": cli_renderers.cmd_renderers,
        "movie": cli_movie.cmd_movie,
        "compress": cli_compress.cmd_compress,
        "decompress": cli_compress.cmd_decompress,
    }[args.command]
    try:
        if args.command == "explore":  # the server handles its own signals
            return handler(args)
        bars = progress.bars_wanted() and not getattr(args, "no_progress", False)
        with _signals_stop_the_work(), progress.reporting(*([progress.Bars()] if bars else [])):
            return handler(args)
    except FieldscopeError as e:
        print(f"fieldscope: error: {e}", file=sys.stderr)
        return 2
    except MemoryError:
        print("fieldscope: error: out of memory (try a smaller image or a smaller dataset)", file=sys.stderr)
        return 2
    except Interrupted as e:
        print(f"fieldscope: interrupted ({signal.Signals(e.signum).name})", file=sys.stderr)
        return 128 + e.signum
    except BrokenPipeError:
        # The reader of our output has gone (`fieldscope info f | head`): exit as a program stopped by SIGPIPE
        # would, without a traceback, and with stdout pointed away so that the flush at exit cannot fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

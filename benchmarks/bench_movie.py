"""Movies and cameras (issue 20): what a user waits for, and what the non-linear cameras cost.

``movies``
    The whole ``fieldscope movie … --path orbit`` command, in a fresh process (start-up, reading, the
    field's preparation, every frame, the MP4), for a ``--frames``-frame ``--size``² orbit of the Visible
    Male CT (grid DVR), the 10⁶-particle bubble (``--renderer stochastic --preset quality``) and the Arepo
    z = 0 dark matter as a sheet (psea): seconds and frames per second, medians of ``--runs``.
``cameras``
    One warm frame of each of the same scenes with the perspective, fisheye (180°) and equirect (360°)
    cameras, the eye where each frames it (fisheye and equirect: at the data's centre, inside it), at the
    same pixel count (equirect 2:1): seconds and the ratio against perspective, medians of ``--runs``.

    python benchmarks/bench_movie.py [--frames 120] [--size 512] [--runs 3] [--only movies,cameras]
        [--cases grid,bubble,psea] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import fieldscope as fs

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
#: name -> (the CLI's data arguments, the scene's render settings)
CASES = {
    "Visible Male CT (grid)": (
        [str(SHARED / "grid" / "vis_male_128x256x256_uint8.raw"), "--up=-z"],
        dict(),
    ),
    "bubble 10⁶ SPH (stochastic quality)": (
        ["--demo", "bubble", "--renderer", "stochastic", "--preset", "quality"],
        dict(renderer="stochastic", preset="quality"),
    ),
    "Arepo z = 0 sheet (psea)": (
        [str(SHARED / "darkmatter" / "arepo_dm_L50n32_snap_007.hdf5"), "--renderer", "psea"],
        dict(renderer="psea"),
    ),
}


def chosen(a) -> dict:
    """The cases whose names hold one of ``--cases``' words."""
    words = a.cases.split(",")
    return {name: case for name, case in CASES.items() if any(w in name for w in words)}


def movies(a) -> list[tuple]:
    rows = []
    for name, (args, _) in chosen(a).items():
        times = []
        for _ in range(a.runs):
            with tempfile.TemporaryDirectory() as tmp:
                command = [sys.executable, "-m", "fieldscope.cli", "movie", *args, "--path", "orbit", "--frames",
                           str(a.frames), "--width", str(a.size), "--height", str(a.size), "--no-progress",
                           "-o", str(Path(tmp) / "m.mp4")]  # fmt: skip
                t = time.perf_counter()
                subprocess.run(command, check=True, capture_output=True)
                times.append(time.perf_counter() - t)
        s = statistics.median(times)
        rows.append((name, s, a.frames / s))
        print(f"  {name}: {s:.1f} s, {a.frames / s:.2f} frames/s (runs: {', '.join(f'{t:.1f}' for t in times)})",
              flush=True)  # fmt: skip
    return rows


def cameras(a) -> list[tuple]:
    rows = []
    for name, (args, render) in chosen(a).items():
        data = fs.DataSource(demo=args[1]) if args[0] == "--demo" else fs.DataSource(path=args[0])
        scene = fs.Scene(data=data, render=fs.RenderSettings(**render))  # loaded once: later frames reuse it
        up = "-z" if "--up=-z" in args else "+y"
        side = a.size
        wide = int(round(side * math.sqrt(2))) // 2 * 2
        base = None
        for projection, (w, h) in (("perspective", (side, side)), ("fisheye", (side, side)),
                                   ("equirect", (wide, wide // 2))):  # fmt: skip
            size = scene.render.model_copy(update=dict(width=w, height=h))
            view = scene.model_copy(update=dict(camera=fs.Camera(projection=projection, up=up), render=size))
            fs.render(view, device="cpu")
            t = statistics.median(fs.render(view, device="cpu").seconds for _ in range(a.runs))
            base = base or t
            rows.append((name, projection, f"{w}x{h}", t, t / base))
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--only", default="movies,cameras")
    ap.add_argument("--cases", default="grid,bubble,psea", help="cases whose names hold one of these words")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    out = {}
    if "movies" in a.only:
        out["movies"] = movies(a)
        print(f"\norbit movies, {a.frames} frames at {a.size}², whole command (median of {a.runs}), CPU")
        print(f"{'data':40s} {'seconds':>9s} {'frames/s':>9s}")
        for name, s, fps in out["movies"]:
            print(f"{name:40s} {s:9.1f} {fps:9.2f}")
    if "cameras" in a.only:
        out["cameras"] = cameras(a)
        print(f"\none warm frame per camera (median of {a.runs}), CPU")
        print(f"{'data':40s} {'camera':12s} {'pixels':>10s} {'seconds':>9s} {'÷ persp.':>9s}")
        for name, cam, px, s, ratio in out["cameras"]:
            print(f"{name:40s} {cam:12s} {px:>10s} {s:9.3f} {ratio:9.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

"""The README's movies: an orbit of the Arepo z = 0 dark matter (psea DVR) and the z = 2 → z = 0 time series
(its column density, each snapshot held while the camera moves on), each as an MP4 and an animated preview.

    python examples/movies.py [--size 256] [--frames 48] [--out docs/gallery]

Each movie is one ``fieldscope movie`` command (printed as it runs); the preview is its frames as an
animated WebP, which a README shows inline.
"""

from __future__ import annotations

import argparse
import shlex
import tempfile
from pathlib import Path

from PIL import Image

from fieldscope.cli import main as fieldscope

ROOT = Path(__file__).resolve().parents[1]
DM = ROOT.parent / "shared" / "data" / "darkmatter"


def movie(args: list[str], out: Path, fps: float) -> Path:
    """Run ``fieldscope movie ARGS -o OUT.mp4`` and write OUT.webp from its frames."""
    with tempfile.TemporaryDirectory() as frames:
        shown = ["movie", *args, "--fps", f"{fps:g}", "-o", out.name]
        print("fieldscope", shlex.join(shown).replace(str(DM) + "/", "../shared/data/darkmatter/"))
        if fieldscope([*shown[:-2], "--frames-dir", frames, "--no-progress", "-o", str(out)]) != 0:
            raise SystemExit(f"fieldscope movie failed for {out.name}")
        images = [Image.open(p).convert("RGB") for p in sorted(Path(frames).glob("frame_*.png"))]
    preview = out.with_suffix(".webp")
    images[0].save(preview, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0, quality=80)
    return preview


def main(argv=None) -> list[Path]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "gallery")
    ap.add_argument("--device", default="auto", help="auto, cpu or cuda:N")
    a = ap.parse_args(argv)
    size = ["--width", str(a.size), "--height", str(a.size), "--device", a.device]
    # The gallery's opaque transfer function (unit distance 1/250 of the 50 Mpc/h box): the nearest caustics.
    orbit = ["--part", "dm", "--renderer", "psea", "--log", "--opacity", "0:0,0.5:0.05,1:1", "--unit-distance",
             "200", "--zoom", "1.3", "--path", "orbit", "--elevation", "20", "--frames", str(a.frames)]  # fmt: skip
    orbit += size
    series = [str(DM / "arepo_dm_L50n32_snap_00[47].hdf5"), "--part", "dm", "--renderer", "psea", "--mode",
              "projection", "--log", "--tf", "magma", "--path", "orbit", "--turns", "0.25", "--frames-per-snapshot",
              str(max(1, a.frames // 4)), *size]  # fmt: skip
    return [
        movie([str(DM / "arepo_dm_L50n32_snap_007.hdf5"), *orbit], a.out / "dm_orbit.mp4", 24),
        movie(series, a.out / "dm_series.mp4", 12),
    ]


if __name__ == "__main__":
    main()

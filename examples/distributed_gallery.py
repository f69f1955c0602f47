"""The README's "Past one machine" picture: real files drawn by one process and by 4 MPI ranks, side by side.

    python examples/distributed_gallery.py [--ranks 4] [--size 384] [--out docs/gallery/distributed.png]

Each row runs the same ``fieldscope render`` command twice, as a plain process and under
``mpirun -n RANKS`` (each rank draws one box of the k-d tree; rank 0 composites), and shows the two
images and their difference, amplified. Rows: the Visible Male CT head (a grid: each rank keeps its
sub-block); an Arepo periodic box's Voronoi cells (read in shares: each rank builds the mesh of its cells
and those its box needs); and,
as no real SPH file in ../shared/data has both real smoothing lengths and densities in HDF5, the
end-to-end benchmark's generated 10⁶-particle Gadget snapshot, read in shares (each rank reads 1/N of
the file and keeps its domain's particles and their ghosts).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
sys.path.insert(0, str(ROOT / "benchmarks"))
from snapshots import gadget_snapshot  # noqa: E402 - the end-to-end benchmark's generated snapshots

#: The difference is drawn xAMPLIFY (8-bit levels; 255 = white).
AMPLIFY = 32


def commands(size: int) -> dict[str, list[str]]:
    square = ["--width", str(size), "--height", str(size)]
    head = ROOT / "examples" / "sessions" / "vis_male_bone_skin.json"
    cells = str(DATA / "voronoi" / "arepo_sfbox_L8n32_z15.hdf5")
    return {
        "Visible Male CT, DVR (grid sub-blocks)": ["--session", str(head), *square],
        "Arepo box, Voronoi cell walk, column density": [
            cells, "--mode", "projection", "--tf", "magma", "--camera-azimuth", "30", "--camera-elevation", "20",
            *square,
        ],
        "generated 10^6-particle snapshot, exact projection (read in shares)": [
            str(gadget_snapshot(1_000_000, True, log=lambda s: print(s, file=sys.stderr))), "--mode", "projection",
            "--tf", "inferno", *square,
        ],
    }  # fmt: skip


def render(args: list[str], out: Path, ranks: int, device: str) -> dict:
    exe = str(Path(sys.executable).parent / "fieldscope")
    cmd = [exe, "render", *args, "-o", str(out), "--json", "--no-progress", "--device", device]
    if ranks > 1:
        mpirun = str(Path(sys.executable).parent / "mpirun")
        cmd = [mpirun, "--allow-run-as-root", "--oversubscribe", "-n", str(ranks), *cmd]
    done = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads([line for line in done.stdout.splitlines() if line.startswith("{")][-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ranks", type=int, default=4)
    p.add_argument("--size", type=int, default=384)
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "gallery" / "distributed.png")
    p.add_argument("--device", default="auto", help="each rank's device (auto, cpu, cuda:N)")
    a = p.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (title, args) in enumerate(commands(a.size).items()):
            one, many = Path(tmp) / f"{k}-1.png", Path(tmp) / f"{k}-n.png"
            render(args, one, 1, a.device)
            facts = render(args, many, a.ranks, a.device)
            x, y = (np.asarray(Image.open(f).convert("RGB"), np.int16) for f in (one, many))
            diff = np.abs(x - y).max(axis=2)
            print(f"{title}: largest difference {diff.max()} levels, {np.mean(diff > 0):.2%} of pixels differ; "
                  f"{facts['ranks']} ranks, read in shares: {facts['read_in_shares']}")  # fmt: skip
            shown = np.clip(diff * AMPLIFY, 0, 255).astype(np.uint8)
            rows.append((title, x.astype(np.uint8), y.astype(np.uint8), shown, int(diff.max())))
    s, pad, head = a.size, 8, 22
    sheet = Image.new("RGB", (3 * s + 4 * pad, len(rows) * (s + head + pad) + pad), "white")
    draw = ImageDraw.Draw(sheet)
    for r, (title, x, y, d, worst) in enumerate(rows):
        top = pad + r * (s + head + pad)
        labels = ["1 process", f"{a.ranks} MPI ranks", f"|difference| x{AMPLIFY} (largest {worst} levels)"]
        for c, (image, label) in enumerate(zip((x, y, np.stack([d] * 3, axis=2)), labels, strict=True)):
            left = pad + c * (s + pad)
            draw.text((left, top), f"{title}: {label}" if c == 0 else label, fill="black")
            sheet.paste(Image.fromarray(image), (left, top + head))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

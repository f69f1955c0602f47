"""The Python API in a few lines: load a real CT scan, render it two ways, compare the images.

python examples/quickstart.py [--size 256] [--out out/quickstart]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import fieldscope as fs

ROOT = Path(__file__).resolve().parents[1]
CT = ROOT.parent / "shared" / "data" / "grid" / "vis_male_128x256x256_uint8.raw"


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--device", default="auto", help="auto (default: cuda:0 if present), cpu or cuda:N")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "quickstart")
    a = ap.parse_args(argv)

    head = fs.load(CT)  # dims, dtype and voxel spacing from the file name and its JSON sidecar
    print(fs.describe(CT)["dims"], head.spacing)
    scene = fs.Scene(
        transfer=fs.TransferFunction(colormap="bone", vmin=40, vmax=255, opacity=[(0, 0), (0.3, 0.02), (1, 1)]),
        camera=fs.Camera(up="-z", azimuth=90, elevation=10),
        render=fs.RenderSettings(width=a.size, height=a.size),
    )

    def at(preset: str) -> fs.Scene:
        return scene.model_copy(update=dict(render=scene.render.model_copy(update=dict(preset=preset))))

    exact = fs.render(at("exact"), field=head, device=a.device)
    fast = fs.render(at("fast"), field=head, device=a.device)
    exact.save(a.out / "head_exact.png")
    fast.save(a.out / "head_fast.png")
    metrics = fs.compare(fast.rgb8(), exact.rgb8())
    print(
        f"exact {exact.seconds:.2f} s, fast {fast.seconds:.2f} s, RMSE {metrics['rmse_255']:.2f}, "
        f"SSIM {metrics['ssim']:.4f}"
    )
    return metrics


if __name__ == "__main__":
    main()

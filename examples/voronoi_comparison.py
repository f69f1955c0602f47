"""Side by side: the reconstructions of Voronoi gas cells (nearest, linear, exact walk) and yt's SPH proxy.

    python examples/voronoi_comparison.py [FILE] [--field density] [--mode projection] [--size 256] [-o OUT.png]

Renders one Arepo file (default ``../shared/data/voronoi/arepo_auriga_cosmo.hdf5``) four ways from the same
orthographic camera and the walk's transfer-function range — ``voronoi-nearest`` and ``voronoi-linear`` ray
marching, the exact ``voronoi-walk`` and ``sph-proxy`` (cells as SPH particles with H = 2 (3V/4π)^(1/3),
yt's convention) — and writes the four panels in a row with their names, seconds and RMSE (0–255) against
the walk (the proxy's panel shows its own range).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from PIL import Image, ImageDraw

import fieldscope as fs
from fieldscope.render import renderers

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT.parent / "shared" / "data" / "voronoi" / "arepo_auriga_cosmo.hdf5"
RENDERERS = ("voronoi-nearest", "voronoi-linear", "voronoi-walk", "sph-proxy")


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("file", nargs="?", default=str(DEFAULT))
    p.add_argument("--field", default="density")
    p.add_argument("--mode", default="projection", choices=["projection", "dvr", "mip"])
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--device", default="auto", help="auto (default: cuda:0 if present), cpu or cuda:N")
    p.add_argument("-o", "--output", default=str(ROOT / "docs" / "gallery" / "voronoi_comparison.png"))
    a = p.parse_args(argv)

    cells = fs.load(a.file, field=a.field)
    base = fs.Scene(
        transfer=fs.TransferFunction(colormap="magma", scale="log"),
        camera=fs.Camera(projection="ortho", azimuth=30, elevation=20),
        render=fs.RenderSettings(mode=a.mode, width=a.size, height=a.size),
    )

    def draw(name: str, transfer: fs.TransferFunction):
        scene = base.model_copy(
            update=dict(
                transfer=transfer, render=base.render.model_copy(update=dict(renderer=renderers.get(name).options()))
            )
        )
        return fs.render(scene, field=cells, device=a.device)

    walk = draw("voronoi-walk", base.transfer)
    results = {name: walk if name == "voronoi-walk" else draw(name, walk.scene.transfer) for name in RENDERERS}
    figure = Image.new("RGB", (a.size * len(RENDERERS), a.size + 18))
    pen = ImageDraw.Draw(figure)
    rmse = {}
    for k, (name, result) in enumerate(results.items()):
        rmse[name] = fs.compare(result.rgb8(), walk.rgb8())["rmse_255"]
        # The proxy spreads each cell's mass over a kernel instead of over its (re-tessellated) cell, so its
        # values differ in scale for a sparse cutout: it is shown on its own automatic range.
        shown = draw(name, base.transfer) if name == "sph-proxy" else result
        figure.paste(Image.fromarray(shown.rgb8()), (k * a.size, 18))
        label = f"{name}  {result.seconds:.2f} s" + ("" if name == "voronoi-walk" else f"  RMSE {rmse[name]:.1f}")
        pen.text((k * a.size + 4, 3), label, fill=(230, 230, 230))
    out = Path(a.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.save(out)
    print(f"wrote {out}; RMSE (0-255) against the walk: " + ", ".join(f"{k} {v:.2f}" for k, v in rmse.items()))
    return {"output": out, "rmse": rmse}


if __name__ == "__main__":
    main()

"""Dark matter as a phase-space sheet, three ways: absorption DVR, additive column density, stream count.

    python examples/dm_caustics.py [FILE] [--size 384] [-o OUT.png]

Reads the dark matter of an N-body snapshot (default the Arepo 32³ box at z = 0,
``../shared/data/darkmatter/arepo_dm_L50n32_snap_007.hdf5``), maps the particles by ID onto their Lagrangian
grid and draws its tetrahedra from one orthographic camera: emission–absorption DVR with Kaehler's k-buffer
(``--renderer psea``, k = 16, log density axis), the exact PSI-style column density (``--mode projection``),
and the mean number of streams along each line of sight (the ``streams`` field's column ÷ the box side).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from PIL import Image, ImageDraw

import fieldscope as fs
from fieldscope.fields.convert import convert

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT.parent / "shared" / "data" / "darkmatter" / "arepo_dm_L50n32_snap_007.hdf5"


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("file", nargs="?", default=str(DEFAULT))
    p.add_argument("--size", type=int, default=384)
    p.add_argument("--device", default="auto", help="auto (default: cuda:0 if present), cpu or cuda:N")
    p.add_argument("-o", "--output", default=str(ROOT / "docs" / "gallery" / "dm_caustics.png"))
    a = p.parse_args(argv)

    sheet = convert(fs.load(a.file, part="dm"), ("sheet",))
    camera = fs.Camera(projection="ortho", azimuth=0, elevation=0, zoom=1.7)  # along z: lines cross one box side

    def draw(mode: str, transfer: fs.TransferFunction, field: str = "density"):
        scene = fs.Scene(
            camera=camera,
            transfer=transfer,
            render=fs.RenderSettings(mode=mode, renderer="psea", width=a.size, height=a.size),
        )
        return fs.render(scene, field=sheet.select(field), device=a.device)

    # Opaque enough that the nearest caustics hide the ones behind: opacity rises over the upper half of the
    # log density axis, one unit of optical depth per 1/100 of the box.
    absorbing = fs.TransferFunction(
        colormap="inferno", scale="log", opacity=[(0, 0), (0.5, 0.05), (1, 1)], unit_distance=sheet.box / 100
    )
    panels = {
        "absorption DVR (k = 16)": draw("dvr", absorbing),
        "column density": draw("projection", fs.TransferFunction(colormap="magma", scale="log")),
        "streams along the line (mean)": draw(
            "projection", fs.TransferFunction(colormap="cubehelix", scale="log"), "streams"
        ),
    }
    sheet.select("density")
    figure = Image.new("RGB", (a.size * len(panels), a.size + 18))
    pen = ImageDraw.Draw(figure)
    seconds = {}
    for k, (label, result) in enumerate(panels.items()):
        figure.paste(Image.fromarray(result.rgb8()), (k * a.size, 18))
        pen.text((k * a.size + 4, 3), f"{label}  {result.seconds:.2f} s", fill=(230, 230, 230))
        seconds[label] = result.seconds
    Path(a.output).parent.mkdir(parents=True, exist_ok=True)
    figure.save(a.output)
    print(f"wrote {a.output}: " + ", ".join(f"{k} {v:.2f} s" for k, v in seconds.items()))
    return {"output": a.output, "seconds": seconds, "panels": panels}


if __name__ == "__main__":
    main()

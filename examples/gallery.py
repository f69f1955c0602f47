"""Render the README gallery from the real files in ../shared/data.

    python examples/gallery.py [--size 512] [--out docs/gallery] [--device auto] [--only NAME,...]

Each image embeds its scene: ``fieldscope render --session docs/gallery/NAME.png -o copy.png`` redraws it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import fieldscope as fs

ROOT = Path(__file__).resolve().parents[1]
GRID = ROOT.parent / "shared" / "data" / "grid"
SPH = ROOT.parent / "shared" / "data" / "sph"
DM = ROOT.parent / "shared" / "data" / "darkmatter" / "arepo_dm_L50n32_snap_007.hdf5"


def scenes(size: int) -> dict[str, fs.Scene]:
    head = fs.Scene.load(ROOT / "examples" / "sessions" / "vis_male_bone_skin.json")
    square = dict(width=size, height=size)
    return {
        "vis_male_dvr": head.model_copy(update=dict(render=head.render.model_copy(update=square))),
        "tooth_dvr": fs.Scene(
            data=fs.DataSource(path=str(GRID / "tooth_103x94x161_uint8.raw")),
            transfer=fs.TransferFunction(colormap="bone", opacity=[(0, 0), (0.35, 0), (0.5, 0.3), (1, 1)]),
            camera=fs.Camera(up="-z", azimuth=30, elevation=20, zoom=1.3),
            render=fs.RenderSettings(frames=4, **square),
        ),
        "headsq_mip": fs.Scene(
            data=fs.DataSource(path=str(GRID / "headsq" / "quarter.nhdr")),
            transfer=fs.TransferFunction(colormap="gray"),
            camera=fs.Camera(up="-z", azimuth=0, zoom=1.4),
            render=fs.RenderSettings(mode="mip", frames=2, **square),
        ),
        "colin27_slice": fs.Scene(
            data=fs.DataSource(path=str(GRID / "colin27_t1_ch2.nii.gz")),
            transfer=fs.TransferFunction(colormap="magma"),
            render=fs.RenderSettings(mode="slice", slice_axis="z", **square),
        ),
        "gadget2_projection": fs.Scene(
            data=fs.DataSource(path=str(SPH / "gadget2_cosmo_z00.dat")),
            transfer=fs.TransferFunction(colormap="magma", scale="log", vmin=1e-10, vmax=1e-6),
            camera=fs.Camera(zoom=1.1),
            render=fs.RenderSettings(mode="projection", **square),
        ),
        "phantom_projection": fs.Scene(
            data=fs.DataSource(path=str(SPH / "phantom_hydro32_00020")),
            transfer=fs.TransferFunction(colormap="magma", scale="log"),
            render=fs.RenderSettings(mode="projection", **square),
        ),
        "dam_break_dvr": fs.Scene(
            data=fs.DataSource(path=str(SPH / "pysph_dam_break_3d_00891.hdf5"), field="velocities"),
            transfer=fs.TransferFunction(colormap="viridis", opacity=[(0, 0), (0.1, 0.3), (1, 1)]),
            camera=fs.Camera(up="+z", azimuth=-30, elevation=30, zoom=1.1),
            render=fs.RenderSettings(frames=2, **square),
        ),
        "dam_break_phases": fs.Scene(
            data=fs.DataSource(path=str(SPH / "pysph_dam_break_3d_00891.hdf5"), part="all"),
            # Phases in the file's order: a faint grey tank (boundary), blue water (fluid), an orange obstacle.
            phases=[
                fs.TransferFunction(colors=[(0, 0.5, 0.5, 0.55), (1, 0.8, 0.8, 0.85)], opacity=[(0, 0), (1, 0.04)]),
                fs.TransferFunction(colors=[(0, 0.05, 0.2, 0.5), (1, 0.3, 0.65, 1.0)], opacity=[(0, 0), (1, 1.0)]),
                fs.TransferFunction(colors=[(0, 0.6, 0.25, 0.0), (1, 1.0, 0.6, 0.1)], opacity=[(0, 0), (1, 0.5)]),
            ],
            camera=fs.Camera(up="+z", azimuth=-30, elevation=30, zoom=1.1),
            render=fs.RenderSettings(renderer="stochastic", preset="quality", frames=4, **square),
        ),
        "arepo_box_projection": fs.Scene(
            data=fs.DataSource(path=str(ROOT.parent / "shared" / "data" / "voronoi" / "arepo_sfbox_L8n32_z15.hdf5")),
            transfer=fs.TransferFunction(colormap="inferno"),
            camera=fs.Camera(azimuth=30, elevation=20),
            render=fs.RenderSettings(mode="projection", renderer="exact", **square),  # the cells as SPH particles
        ),
        # From inside the box: the whole sky of the cosmic web (2:1), and a 180° dome looking along -z.
        "dm_sky_equirect": fs.Scene(
            data=fs.DataSource(path=str(DM), part="dm"),
            transfer=fs.TransferFunction(colormap="inferno", scale="log"),
            camera=fs.Camera(projection="equirect"),
            render=fs.RenderSettings(mode="projection", renderer="psea", width=size, height=size // 2),
        ),
        "dm_dome_fisheye": fs.Scene(
            data=fs.DataSource(path=str(DM), part="dm"),
            transfer=fs.TransferFunction(scale="log", opacity=[(0, 0), (0.5, 0.05), (1, 1)]),
            camera=fs.Camera(projection="fisheye", fov=180),
            render=fs.RenderSettings(renderer="psea", **square),
        ),
        "demo_shells": fs.Scene(
            camera=fs.Camera(azimuth=20, elevation=20, zoom=1.5), render=fs.RenderSettings(frames=4, **square)
        ),
    }


def main(argv=None) -> list[Path]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "gallery")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--only", help="comma-separated names of the images to render (default: all)")
    a = ap.parse_args(argv)
    written = []
    for name, scene in scenes(a.size).items():
        if a.only and name not in a.only.split(","):
            continue
        result = fs.render(scene, device=a.device)
        written.append(result.save(a.out / f"{name}.png", relative_data=True))
        print(f"{name}: {result.seconds:.2f} s on {result.device}")
    return written


if __name__ == "__main__":
    main()

"""Grid DVR speed: fieldscope (with and without empty-space skipping) against yt's volume renderer.

Renders the Visible Male CT head (128×256×256, ../shared/data/grid) at 512×512, orthographic, looking
along −x, with two bone/skin transfer functions: the translucent one of
``examples/sessions/vis_male_bone_skin.json`` (few rays terminate early) and one with opaque bone.
Both renderers take the same number of steps per ray: yt samples each cell ``sub_samples`` times (its
default, 5), so fieldscope's step is the x voxel size / 5. Prints seconds per frame (median of ``--runs``),
CPU-seconds per wall-second, and the ratio yt / fieldscope, all measured in this run.

    python benchmarks/bench_grid.py [--runs 3] [--size 512] [--device cpu] [--no-yt] [--out DIR]

yt is a benchmark-only dependency: ``pip install -e '.[bench]'``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

import fieldscope as fs
from fieldscope.render.film import write_png

ROOT = Path(__file__).resolve().parents[1]
SESSION = ROOT / "examples" / "sessions" / "vis_male_bone_skin.json"
SUB_SAMPLES = 5


def transfer_functions() -> dict[str, fs.TransferFunction]:
    """The gallery's translucent bone/skin TF, and the same colours with bone opaque within a voxel or two."""
    translucent = fs.Scene.load(SESSION).transfer
    opaque = translucent.model_copy(
        update=dict(
            opacity=[(0, 0), (0.2, 0), (0.25, 0.08), (0.33, 0.02), (0.4, 0), (0.45, 0.6), (0.6, 1), (1, 1)],
            unit_distance=1.0,
        )
    )
    return {"translucent": translucent, "opaque-bone": opaque}


def fieldscope_scene(tf: fs.TransferFunction, size: int, spacing_x: float, skip: bool, height: float) -> fs.Scene:
    cam = fs.Camera(projection="ortho", up="-z", azimuth=90, elevation=0, ortho_height=height)
    settings = fs.RenderSettings(width=size, height=size, step=spacing_x / SUB_SAMPLES, skip_empty=skip)
    return fs.Scene(transfer=tf, camera=cam, render=settings)


def time_fieldscope(field, scene, device: str, runs: int):
    fs.render(scene, field=field, device=device)  # compile and upload once
    walls, ratios, result = [], [], None
    for _ in range(runs):
        result = fs.render(scene, field=field, device=device)
        walls.append(result.seconds)
        ratios.append(result.cpu_seconds / result.seconds)
    return statistics.median(walls), statistics.median(ratios), result


def time_yt(field, tf: fs.TransferFunction, size: int, height: float, runs: int):
    import yt

    yt.set_log_level(40)
    lo, hi = field.bounds
    ds = yt.load_uniform_grid(
        {"density": (field.values.astype(np.float64), "")},
        field.values.shape,
        bbox=np.stack([lo, hi], axis=1),
        nprocs=1,
    )
    sc = yt.create_scene(ds, ("stream", "density"))
    source = sc[0]
    source.set_log(False)
    source.set_use_ghost_zones(False)
    # yt's grey-opacity model is dI = (ε − σ I) dt with the colour tables weighted by the alpha table
    # (ε = c·σ, as ours). Its ray parameter runs over [0, 1] across the camera's depth, so σ is given
    # per depth width.
    depth = float(hi[0] - lo[0])
    ytf = yt.ColorTransferFunction((tf.vmin, tf.vmax), nbins=tf.resolution, grey_opacity=True)
    s = np.linspace(0, 1, tf.resolution)
    sigma = tf.opacity_at(s) / tf.unit_distance * depth
    for channel, values in zip((ytf.red, ytf.green, ytf.blue), tf.colour(s).T, strict=True):
        channel.y[:] = values
    ytf.alpha.y[:] = sigma
    source.set_transfer_function(ytf)
    cam = sc.camera
    cam.resolution = (size, size)
    centre = 0.5 * (lo + hi)
    cam.set_width(ds.arr([height, height, hi[0] - lo[0]], "code_length"))
    cam.set_position(ds.arr(centre + [2 * (hi[0] - lo[0]), 0, 0], "code_length"), north_vector=[0, 0, -1])
    cam.focus = ds.arr(centre, "code_length")
    cam.lens.sub_samples = SUB_SAMPLES
    sc.render()  # builds the kd-tree once
    walls, ratios = [], []
    for _ in range(runs):
        t, c = time.perf_counter(), time.process_time()
        image = sc.render()
        w = time.perf_counter() - t
        walls.append(w)
        ratios.append((time.process_time() - c) / w)
    # yt's image is indexed (x, y) of the image plane: transpose to rows × columns.
    return statistics.median(walls), statistics.median(ratios), np.asarray(image).transpose(1, 0, 2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--no-yt", action="store_true", help="skip the yt comparison")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_grid")
    ap.add_argument("--json", action="store_true", help="also print the rows as JSON")
    a = ap.parse_args()

    field = fs.load(fs.Scene.load(SESSION).data.path)
    height = 1.02 * float(max(field.bounds[1][1:] - field.bounds[0][1:]))
    a.out.mkdir(parents=True, exist_ok=True)
    rows, notes = [], []
    for tf_name, tf in transfer_functions().items():
        first = None
        for skip in (True, False):
            scene = fieldscope_scene(tf, a.size, field.spacing[0], skip, height)
            wall, ratio, result = time_fieldscope(field, scene, a.device, a.runs)
            name = f"fieldscope {'+' if skip else '-'}ESS ({result.device})"
            rows.append(dict(tf=tf_name, renderer=name, seconds=wall, cpu_per_wall=ratio))
            result.save(a.out / f"fieldscope_{tf_name}_{'ess' if skip else 'noess'}.png")
            first = first or result
        if not a.no_yt:
            import yt

            wall, ratio, yt_image = time_yt(field, first.scene.transfer, a.size, height, a.runs)
            rows.append(dict(tf=tf_name, renderer=f"yt {yt.__version__} (cpu)", seconds=wall, cpu_per_wall=ratio))
            yt_rgb8 = np.clip(np.rint(yt_image[..., :3] * 255), 0, 255).astype(np.uint8)
            write_png(a.out / f"yt_{tf_name}.png", yt_rgb8)
            agree = fs.compare(first.rgb8(), yt_rgb8)
            notes.append(
                f"{tf_name}: yt / fieldscope (+ESS) = {wall / rows[-3]['seconds']:.1f}x; images agree to "
                f"RMSE {agree['rmse_255']:.2f} (0-255), SSIM {agree['ssim']:.3f}"
            )

    print(
        f"Visible Male CT {tuple(int(d) for d in field.dims)}, {a.size}x{a.size} DVR, "
        f"{SUB_SAMPLES} samples per cell, median of {a.runs}"
    )
    print(f"{'transfer function':<18} {'renderer':<28} {'s/frame':>9} {'CPU-s/wall':>11} {'vs fieldscope +ESS':>19}")
    for r in rows:
        base = next(x for x in rows if x["tf"] == r["tf"])["seconds"]
        print(
            f"{r['tf']:<18} {r['renderer']:<28} {r['seconds']:>9.3f} {r['cpu_per_wall']:>11.2f} "
            f"{r['seconds'] / base:>18.1f}x"
        )
    for note in notes:
        print(note)
    if a.json:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()

"""Phase-space sheet DVR (Kaehler 2018): the k-buffer + log-depth slices against the exact sorted reference.

For the Zel'dovich demo at 64³ and 128³ particles (1.6 M and 12.6 M tetrahedra) and the Arepo 32³ dark-matter
box at z = 0 (``../shared/data/darkmatter``): ``--size``² DVR frames with the default camera and transfer
function by ``psea-exact`` (every event of every pixel sorted) and by ``psea`` with k = 4, 8, 16, 32 at the
default 254 depth slices and with N = 64, 128, 256, 512 slices at k = 16; seconds per frame (medians of
``--runs``), RMSE (0–255) against psea-exact, and the buffers each holds (k-buffer + slices and their
layout; the exact reference's event lists, by bands of tile rows). Then the speed-up of per-tile block
culling (culling off: every block visits every tile) and of the level of detail (at the default view and
zoomed out 8×, where blocks shrink under a pixel), at k = 16.

    python benchmarks/bench_psea.py [--size 512] [--runs 3] [--cases z0,64,128] [--opaque] [--options] [--json]

``--opaque`` uses the README gallery's transfer function instead (opacity rising over the upper half of the
log axis, unit distance 1/100 of the box), under which the nearest caustics hide those behind them.

``--options`` adds the depth-slice designs weighed for issue 19 (:mod:`psea_slice_model`: the plain slices of
Kaehler 2018, a layout per pixel, each slice's nearest and farthest event, the spacing), drawn by a numpy
model of the resolve from the exact reference's event lists at 256² (the model reproduces the kernels'
RMSE to 0.01).
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import psea_slice_model

import fieldscope as fs
from fieldscope.datasets import sheet
from fieldscope.fields.convert import convert
from fieldscope.render.integrators.psea_plan import EXACT_BAND_BYTES, kbuffer_bytes
from fieldscope.render.renderers.psea import PseaOptions

ROOT = Path(__file__).resolve().parents[1]
Z0 = ROOT.parent / "shared" / "data" / "darkmatter" / "arepo_dm_L50n32_snap_007.hdf5"
KS = (4, 8, 16, 32)
SLICES = (64, 128, 256, 512)


def cases(names):
    for name in names:
        if name == "z0":
            yield "Arepo 32³ z=0", convert(fs.load(str(Z0), part="dm"), ("sheet",))
        else:
            yield f"Zel'dovich {name}³", sheet(n=int(name))


def bench(field, size: int, runs: int, device: str, opaque: bool = False) -> dict:
    base = fs.Scene(render=fs.RenderSettings(width=size, height=size))
    if opaque:  # the README gallery's: the nearest caustics hide those behind them
        tf = fs.TransferFunction(scale="log", opacity=[(0, 0), (0.5, 0.05), (1, 1)], unit_distance=field.box / 100)
        base = base.model_copy(update=dict(transfer=tf))

    def frame(renderer: str, **options):
        # The renderer's own options: flat ones equal to an old default would be dropped (scene.LEGACY_OPTIONS).
        render = fs.RenderSettings(width=size, height=size, renderer={"name": renderer, **options})
        return fs.render(base.model_copy(update=dict(render=render)), field=field, device=device)

    def timed(renderer: str, **options):
        frame(renderer, **options)  # compile, upload, block bounds
        results = [frame(renderer, **options) for _ in range(runs)]
        return results[-1], statistics.median(r.seconds for r in results), [r.seconds for r in results]

    exact, exact_s, exact_runs = timed("psea-exact")
    base = base.model_copy(update=dict(transfer=exact.scene.transfer))  # one colour scale for every image
    pixels = size * size
    rows = {
        "psea-exact": {
            "seconds": exact_s,
            "runs": exact_runs,
            "rmse": 0.0,
            "buffer_mib": min(8 * exact.extra["events"], EXACT_BAND_BYTES) / 2**20,
            "events_per_pixel": exact.extra["events"] / pixels,
        }
    }
    default_slices = PseaOptions().voxel_slices
    for k, slices in [(k, default_slices) for k in KS] + [(16, n) for n in SLICES if n != default_slices]:
        r, s, runs_s = timed("psea", k=k, voxel_slices=slices)
        rows[f"psea k={k} N={slices}"] = {
            "seconds": s,
            "runs": runs_s,
            "rmse": fs.compare(r.rgb8(), exact.rgb8())["rmse_255"],
            "buffer_mib": kbuffer_bytes(size, size, k, slices) / 2**20,
            "speedup": exact_s / s,
        }
    speedups = {}
    on = rows[f"psea k=16 N={default_slices}"]["seconds"]
    _, off, _ = timed("psea", cull=False)
    speedups["culling"] = off / on
    _, lod_off, _ = timed("psea", lod=False)
    speedups["lod"] = lod_off / on
    base = base.model_copy(update=dict(camera=base.camera.model_copy(update=dict(zoom=0.125))))
    far_on, far_s, _ = timed("psea")
    _, far_off, _ = timed("psea", lod=False)
    speedups["lod zoomed out 8x"] = far_off / far_s
    speedups["coarse blocks zoomed out"] = far_on.extra["coarse_blocks"]
    return {"tetrahedra": field.tet_count, "rows": rows, "speedups": speedups}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--cases", default="z0,64,128", help="comma-separated: z0 and lattice sizes n")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--opaque", action="store_true", help="a more opaque transfer function (the gallery's)")
    ap.add_argument("--options", action="store_true", help="the depth-slice designs of issue 19, modelled at 256²")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    device = fs.device.resolve(a.device)
    report = {"device": device, "size": a.size, "runs": a.runs, "cases": {}}
    for name, field in cases(a.cases.split(",")):
        report["cases"][name] = out = bench(field, a.size, a.runs, device, a.opaque)
        if a.options:
            out["options"] = psea_slice_model.options(field, device, a.opaque)
        tf = "opaque" if a.opaque else "default"
        print(f"\n{name}: {out['tetrahedra']:,} tetrahedra, {a.size}² DVR ({tf} TF) on {device}, medians of {a.runs}")
        ev = out["rows"]["psea-exact"]["events_per_pixel"]
        print(f"{'renderer':20s} {'s/frame':>8s} {'vs exact':>9s} {'RMSE 0-255':>11s} {'buffers MiB':>12s}")
        for label, row in out["rows"].items():
            speed = f"{row.get('speedup', 1.0):8.2f}x"
            print(f"{label:20s} {row['seconds']:8.2f} {speed:>9s} {row['rmse']:11.3f} {row['buffer_mib']:12.0f}")
        sp = out["speedups"]
        print(
            f"events per pixel {ev:.0f}; speed-up at k=16 from culling {sp['culling']:.2f}x, from LOD "
            f"{sp['lod']:.2f}x (zoomed out 8x: {sp['lod zoomed out 8x']:.2f}x, "
            f"{sp['coarse blocks zoomed out']} coarse blocks)"
        )
        if a.options:
            print(f"depth-slice designs at k=16, modelled at {psea_slice_model.SIZE}² (RMSE 0-255 against psea-exact):")
            for label, rmse in out["options"].items():
                print(f"  {label:58s} {rmse:6.3f}")
    if a.json:
        print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

"""Compression of regular grids (issue 18): PSNR against ratio for SZ3, ZFP and the neural field, with the
DVR image's SSIM, on CT and MRI scans and two float32 scientific fields.

Volumes: the Visible Male head and the tooth CT (uint8), the Colin27 T1 MRI (NIfTI), the SWIFT cosmological
zoom's density resampled to 256³ by the exact kernel integrals (and its log10), and the Arepo Noh
snapshot's cell means at 256³. Codecs: SZ3 over error bounds of 10⁻¹ … 10⁻⁴ of the data's range, ZFP in
fixed-accuracy mode over the same tolerances and in fixed-rate mode at 0.25 … 8 bits a value; the neural
field (``fieldscope compress --codec neural``, default training) at ratios 30 … 1000 with fp16 weights and
300 with int8 tables, each written to a file and read back as a user would. Each point
prints the ratio against float32 and against the stored dtype, the volume PSNR (on the data's range), the
largest error, the DVR image's PSNR and SSIM against the raw grid's (default camera and transfer function,
256²), and the compression and decompression seconds (medians of ``--runs``; a neural point is trained
once, its training seconds being its compression). The plot (``--plot docs/gallery/compression.png``) draws
PSNR against ratio, one panel per volume.

The issue's targets follow, per volume: each neural point against SZ3 at the same ratio (SZ3's ``--ratio``
search: its best encoding within the neural payload's bytes), the DVR SSIM, the training seconds at ratio
300 (median of ``--runs`` trainings for the float32 fields) and the 512² frame drawn from the network
against the raw grid's (median of ``--runs`` warm frames, same scene and machine).

    python benchmarks/bench_compress.py [--runs 3] [--volumes tooth,vis_male] [--plot OUT.png] [--no-neural]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
CACHE = Path("/tmp/fieldscope-bench/compress")

#: Error bounds (fractions of the data's range) for SZ3 and ZFP's fixed accuracy; ZFP's fixed rates (bits).
BOUNDS = [1e-1, 3e-2, 1e-2, 3e-3, 1e-3, 1e-4]
RATES = [0.25, 0.5, 1.0, 2.0, 4.0, 8.0]
#: The neural field's sizes: (ratio against float32, weight form).
NEURAL = [(30, "fp16"), (100, "fp16"), (300, "fp16"), (1000, "fp16"), (300, "int8")]
#: The volumes whose ratio-300 training is timed ``--runs`` times (the issue's float32 fields).
FLOAT_FIELDS = ("zoom", "noh")


def volumes(names: list[str], device: str, data: Path = DATA) -> dict:
    """The benchmark's grids by name (the resampled ones cached as .npy with their sidecars)."""
    import fieldscope as fs
    from fieldscope.fields import GridField
    from fieldscope.neural.compress import source_grid

    out = {}
    files = {
        "vis_male": data / "grid/vis_male_128x256x256_uint8.raw",
        "tooth": data / "grid/tooth_103x94x161_uint8.raw",
        "colin27": data / "grid/colin27_t1_ch2.nii.gz",
    }
    for name in names:
        if name in files:
            out[name] = fs.load(files[name])
            continue
        CACHE.mkdir(parents=True, exist_ok=True)
        source, method = {
            "zoom": (data / "sph/swift_cosmo_zoom_small.hdf5", "exact"),
            "zoom_log10": (data / "sph/swift_cosmo_zoom_small.hdf5", "exact"),
            "noh": (data / "voronoi/arepo_noh3d_snap_004.hdf5", "exact"),
        }[name]
        cached = CACHE / f"{name.removesuffix('_log10')}_256.npy"
        if not cached.exists():
            grid = source_grid(source, grid=256, method=method, device=device)
            np.save(cached, grid.values.astype(np.float32))
            sidecar = {"spacing": list(map(float, grid.spacing)), "origin": list(map(float, grid.origin))}
            sidecar.update(field=grid.name, units=grid.units)
            cached.with_suffix(".json").write_text(json.dumps(sidecar))
        grid = fs.load(cached)
        if name == "zoom_log10":
            floor = float(grid.values[grid.values > 0].min())
            values = np.log10(np.maximum(grid.values, floor)).astype(np.float32)
            grid = GridField(values, grid.spacing, grid.origin, "log10 density", "", grid.length_units, grid.source)
        out[name] = grid
    return out


def points(grid, runs: int, device: str) -> list[dict]:
    """Every codec setting on ``grid``: one row each."""
    from fieldscope.neural import codecs
    from fieldscope.neural.quality import volume_quality

    span = float(np.ptp(grid.values)) or 1.0
    settings = [("sz3", "error_bound", b * span) for b in BOUNDS]
    settings += [("zfp", "error_bound", b * span) for b in BOUNDS]
    settings += [("zfp", "rate", r) for r in RATES]
    rows = []
    for name, kind, value in settings:
        c = codecs.codec(name)
        times, back = [], []
        for _ in range(runs):
            t0 = time.perf_counter()
            encoded = c.encode_bound(grid.values, value) if kind == "error_bound" else c.encode_rate(grid.values, value)
            t1 = time.perf_counter()
            decoded = c.decode(encoded.payload, encoded.params, grid.dims)
            times.append(t1 - t0)
            back.append(time.perf_counter() - t1)
        q = volume_quality(grid, decoded, device)
        n = len(encoded.payload)
        rows.append(
            dict(
                codec=name if kind == "error_bound" or name == "sz3" else "zfp-rate",
                setting=f"{value / span:.0e} of range" if kind == "error_bound" else f"{value:g} bits",
                ratio_f32=4.0 * grid.values.size / n,
                ratio_stored=grid.values.nbytes / n,
                psnr=q["volume_psnr"],
                max_error=q["max_error"],
                image_psnr=q["image_psnr"],
                ssim=q["image_ssim"],
                compress_s=statistics.median(times),
                decompress_s=statistics.median(back),
            )
        )
    return rows


def table(name: str, grid, rows: list[dict]) -> str:
    head = f"\n{name}: {'×'.join(map(str, grid.dims))} {grid.values.dtype}\n"
    cols = "| codec | setting | ratio (float32) | ratio (stored) | volume PSNR dB | max error | image PSNR dB | SSIM"
    cols += " | compress s | decompress s |"
    lines = [head, cols, "|" + "---|" * 10]
    for r in rows:
        lines.append(
            f"| {r['codec']} | {r['setting']} | {r['ratio_f32']:.1f} | {r['ratio_stored']:.1f} | {r['psnr']:.2f} | "
            f"{r['max_error']:.3g} | {r['image_psnr']:.2f} | {r['ssim']:.4f} | {r['compress_s']:.3f} | "
            f"{r['decompress_s']:.3f} |"
        )
    return "\n".join(lines)


def neural_points(name: str, grid, runs: int, device: str, work: Path, steps: int | None = None):
    """The neural field at each :data:`NEURAL` size on ``grid``: its rows, and the target rows (against SZ3 at
    the same ratio, the training and the frame time)."""
    import fieldscope as fs
    from fieldscope.neural import codecs
    from fieldscope.neural.compress import compress
    from fieldscope.neural.quality import volume_quality

    rows, targets = [], []
    for ratio, form in NEURAL:
        out = work / f"{name}_{ratio}_{form}.h5"
        trainings = runs if name in FLOAT_FIELDS and (ratio, form) == (300, "fp16") else 1
        headers = [
            compress(grid, out, "neural", ratio=ratio, device=device, weights=form, steps=steps)
            for _ in range(trainings)
        ]
        h = headers[-1]
        q = h["quality"]
        train_s = statistics.median(x["quality"]["compress_seconds"] for x in headers)
        rows.append(
            dict(
                codec=f"neural-{form}",
                setting=f"T={h['codec_params']['table']}",
                ratio_f32=h["ratio_float32"],
                ratio_stored=h["ratio_stored"],
                psnr=q["volume_psnr"],
                max_error=q["max_error"],
                image_psnr=q["image_psnr"],
                ssim=q["image_ssim"],
                compress_s=train_s,
                decompress_s=q["decompress_seconds"],
            )
        )
        sz3 = codecs.encode("sz3", grid.values, ratio=h["ratio_float32"])
        decoded = codecs.codec("sz3").decode(sz3.payload, sz3.params, grid.dims)
        s = volume_quality(grid, decoded, device)
        target = dict(codec=f"neural-{form}", ratio=h["ratio_float32"], psnr=q["volume_psnr"], ssim=q["image_ssim"],
                      sz3_ratio=4.0 * grid.values.size / len(sz3.payload), sz3_psnr=s["volume_psnr"],
                      sz3_ssim=s["image_ssim"], train_s=train_s, trainings=trainings)  # fmt: skip
        if (ratio, form) == (300, "fp16"):
            target.update(frames(grid, fs.load(out), runs, device))
        targets.append(target)
    return rows, targets


def frames(grid, neural, runs: int, device: str) -> dict:
    """Warm 512² frames of the raw grid and of the neural field at the grid's default scene (medians)."""
    from fieldscope.render.renderer import render
    from fieldscope.scene import RenderSettings, Scene

    scene = render(Scene(render=RenderSettings(mode="dvr", width=512, height=512)), field=grid, device=device).scene
    out = {}
    for key, field in (("grid_frame_s", grid), ("neural_frame_s", neural)):
        render(scene, field=field, device=device)  # compiled and uploaded
        out[key] = statistics.median(render(scene, field=field, device=device).seconds for _ in range(runs))
    return out


def target_table(name: str, targets: list[dict]) -> str:
    lines = [
        f"\n{name}: the neural field against SZ3 at its ratio",
        "| weights | ratio | neural PSNR dB | SZ3 PSNR dB (ratio) | gap dB | DVR SSIM neural / SZ3 | train s "
        "| frame 512² grid / neural s (×) |",
        "|" + "---|" * 8,
    ]
    for t in targets:
        frame = ""
        if "neural_frame_s" in t:
            frame = (
                f"{t['grid_frame_s']:.3f} / {t['neural_frame_s']:.3f} ({t['neural_frame_s'] / t['grid_frame_s']:.1f}×)"
            )
        train = f"{t['train_s']:.1f}" + (f" (median of {t['trainings']})" if t["trainings"] > 1 else "")
        lines.append(
            f"| {t['codec']} | {t['ratio']:.0f} | {t['psnr']:.2f} | {t['sz3_psnr']:.2f} ({t['sz3_ratio']:.0f}) | "
            f"{t['psnr'] - t['sz3_psnr']:+.2f} | {t['ssim']:.4f} / {t['sz3_ssim']:.4f} | {train} | {frame} |"
        )
    return "\n".join(lines)


def plot(results: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(3.6 * len(results), 3.4), squeeze=False)
    for ax, (name, rows) in zip(axes[0], results.items(), strict=True):
        for codec, style in (("sz3", "o-"), ("zfp", "s-"), ("zfp-rate", "^--"), ("neural-fp16", "D-"),
                             ("neural-int8", "v:")):  # fmt: skip
            pts = sorted((r["ratio_f32"], r["psnr"]) for r in rows if r["codec"] == codec and np.isfinite(r["psnr"]))
            if pts:
                ax.semilogx(*zip(*pts, strict=True), style, label=codec, ms=4)
        ax.set_title(name)
        ax.set_xlabel("ratio against float32")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("volume PSNR (dB)")
    axes[0][0].legend()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--volumes", default="vis_male,tooth,colin27,zoom,zoom_log10,noh")
    p.add_argument("--device", default="auto")
    p.add_argument("--plot", type=Path)
    p.add_argument("--data", type=Path, default=DATA, help="the shared data folder (default ../shared/data)")
    p.add_argument("--no-neural", action="store_true", help="SZ3 and ZFP only")
    p.add_argument("--steps", type=int, help="neural training steps (default: the codec's)")
    a = p.parse_args(argv)
    results = {}
    work = CACHE / "neural"
    work.mkdir(parents=True, exist_ok=True)
    for name, grid in volumes(a.volumes.split(","), a.device, a.data).items():
        results[name] = points(grid, a.runs, a.device)
        targets = []
        if not a.no_neural:
            rows, targets = neural_points(name, grid, a.runs, a.device, work, a.steps)
            results[name] += rows
        print(table(name, grid, results[name]), flush=True)
        if targets:
            print(target_table(name, targets), flush=True)
    if a.plot:
        plot(results, a.plot)
        print(f"\nplot: {a.plot}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

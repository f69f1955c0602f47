"""Compression of regular grids (issue 18): PSNR against ratio for SZ3 and ZFP (the neural field joins them
when it lands), with the DVR image's SSIM, on CT and MRI scans and two float32 scientific fields.

Volumes: the Visible Male head and the tooth CT (uint8), the Colin27 T1 MRI (NIfTI), the SWIFT cosmological
zoom's density resampled to 256³ by the exact kernel integrals (and its log10), and the Arepo Noh
snapshot's cell means at 256³. Codecs: SZ3 over error bounds of 10⁻¹ … 10⁻⁴ of the data's range, ZFP in
fixed-accuracy mode over the same tolerances and in fixed-rate mode at 0.25 … 8 bits a value. Each point
prints the ratio against float32 and against the stored dtype, the volume PSNR (on the data's range), the
largest error, the DVR image's PSNR and SSIM against the raw grid's (default camera and transfer function,
256²), and the compression and decompression seconds (medians of ``--runs``). The plot
(``--plot docs/gallery/compression.png``) draws PSNR against ratio, one panel per volume.

    python benchmarks/bench_compress.py [--runs 3] [--volumes tooth,vis_male] [--plot OUT.png]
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


def plot(results: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(3.6 * len(results), 3.4), squeeze=False)
    for ax, (name, rows) in zip(axes[0], results.items(), strict=True):
        for codec, style in (("sz3", "o-"), ("zfp", "s-"), ("zfp-rate", "^--")):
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
    a = p.parse_args(argv)
    results = {}
    for name, grid in volumes(a.volumes.split(","), a.device, a.data).items():
        results[name] = points(grid, a.runs, a.device)
        print(table(name, grid, results[name]), flush=True)
    if a.plot:
        plot(results, a.plot)
        print(f"\nplot: {a.plot}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""SPH benchmarks, all on the CPU, each peer measured in the same run as fieldscope.

Sections (``--only`` picks some):

``projection``
    Column density on ``--size``² pixels of the ``sph_clumps`` demo (``--n`` Plummer clumps in a
    background, supports spanning two decades); ``real`` does the same for a real file (the Gadget-2
    cosmological run's gas, 9,160 particles): fieldscope's ``quality`` and ``fast`` presets
    against swiftsimio ``project_pixel_grid`` (backends ``fast`` and ``subsampled``, parallel; 2-D Wendland
    C2, h = H / 1.897367) and sarracen ``interpolate_3d_proj`` (cubic, h = H / 2, ``normalize=False``: the
    plain column; with and without ``exact``). Errors are relative L1 distances to fieldscope's ``exact``
    preset (every particle's exact pixel integral) with the peer's kernel.
``resample``
    The demo onto 256³ voxels: fieldscope ``exact`` (kernel volume integrals) against swiftsimio
    ``render_voxel_grid``'s parallel scatter (voxel-centre samples); seconds and the total-mass error.
``dvr``
    Exact DVR of the demo at 512²: seconds, kernel evaluations per second, CPU-seconds per wall second.
``scaling``
    Exact DVR at 128² for N = 1e5, 1e6, 1e7 (each in a fresh process): seconds, the log–log slope, and
    the peak resident memory per particle between the two largest N.
``decades``
    Exact DVR at 128² of 1e6 particles whose supports span three decades (a ρ ∝ r^-2.4 cusp) against 1e6
    with near-uniform supports (a uniform cube): the time ratio.

    python benchmarks/bench_sph.py [--n 1000000] [--size 1024] [--runs 3] [--only projection,resample]

The peers are benchmark-only: ``pip install swiftsimio sarracen scikit-learn``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import fieldscope as fs
from fieldscope.datasets import sph_clumps
from fieldscope.fields import SphField
from fieldscope.render.integrators.sph_projection import project

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "sph"
GAMMA_WC2_2D = 1.897367  # swiftsimio's projection kernel: H = γ h (Wendland C2 in 2-D)
GAMMA_WC2_3D = 1.936492  # its voxel scatter (Wendland C2 in 3-D)


def timed(fn, runs):
    fn()  # warm-up: JIT compilation (numba, Warp), cached tables
    out, times = None, []
    for _ in range(runs):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def l1(img, ref):
    return float(np.abs(img - ref).sum() / np.abs(ref).sum())


def top_camera(lo, side):
    """Orthographic camera looking down z at the square [lo, lo + side]² (x right, y up)."""
    centre = (lo[0] + side / 2, lo[1] + side / 2, lo[2] + side / 2)
    return fs.Camera(projection="ortho", azimuth=0, elevation=0, target=centre, ortho_height=side, distance=2 * side)


def table(title, header, rows):
    print(f"\n{title}")
    print("  ".join(f"{h:>{w}}" if i else f"{h:<{w}}" for i, (h, w) in enumerate(header)))
    for row in rows:
        cells = []
        for i, ((_, w), v) in enumerate(zip(header, row, strict=True)):
            text = v if isinstance(v, str) else ("—" if v != v else f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}")
            cells.append(f"{text:>{w}}" if i else f"{text:<{w}}")
        print("  ".join(cells))


# ------------------------------------------------------------------------------------------- projection
def projection_rows(field, lo, side, size, runs, box=None, peers=("swiftsimio", "sarracen")):
    """(name, seconds, L1 error) of every renderer on ``field`` seen down z over [lo, lo + side]²."""
    from swiftsimio.visualisation.projection_backends import backends_parallel

    cam = top_camera(lo, side)
    rows, refs, base = [], {}, {}
    for kernel in ("wendland_c2", "cubic"):
        field.kernel = kernel
        refs[kernel] = project(field, cam, size, size, "cpu", preset="exact")
        for preset in ("quality", "fast"):
            t, img = timed(lambda p=preset: project(field, cam, size, size, "cpu", preset=p), runs)
            rows.append((f"fieldscope {preset} ({kernel})", t, l1(img, refs[kernel])))
            base[(kernel, preset)] = t
    x = (field.positions[:, 0] - lo[0]) / side
    y = (field.positions[:, 1] - lo[1]) / side
    H = field.support / side
    m = field.masses.astype(np.float32)
    periodic = 0.0 if box is None else box / side
    for backend in ("fast", "subsampled"):

        def run(b=backend):
            h = (H / GAMMA_WC2_2D).astype(np.float32)
            img = backends_parallel[b](x, y, m, h, size, periodic, periodic)
            return np.asarray(img, dtype=np.float64).T[::-1] / side**2  # [x, y] -> rows from the top

        t, img = timed(run, runs)
        rows.append((f"swiftsimio {backend} (wendland_c2 2-D)", t, l1(img, refs["wendland_c2"])))

    out = []
    for name, t, err in rows:
        kernel = "cubic" if "cubic" in name else "wendland_c2"
        out.append((name, t, err, t / base[(kernel, "fast")], t / base[(kernel, "quality")]))
    if "sarracen" not in peers:
        return out
    rows = []
    import pandas as pd
    import sarracen

    field.kernel = "cubic"
    rho = field.summed_densities("cpu")
    z = field.positions[:, 2]
    df = pd.DataFrame({"x": field.positions[:, 0], "y": field.positions[:, 1], "z": z})
    df = df.assign(h=field.support / 2.0, m=field.masses, rho=rho)
    sdf = sarracen.SarracenDataFrame(df, params={})
    lim = ((lo[0], lo[0] + side), (lo[1], lo[1] + side))
    for exact in (False, True):

        def run(e=exact):
            img = sarracen.interpolate_3d_proj(
                sdf, "rho", x_pixels=size, y_pixels=size, xlim=lim[0], ylim=lim[1], exact=e, normalize=False
            )
            return np.asarray(img, dtype=np.float64)[::-1]  # [y, x] with y up -> rows from the top

        name = f"sarracen {'exact' if exact else 'default'} (cubic)"
        try:
            t, img = timed(run, 1 if exact else runs)
        except Exception as e:  # a peer's failure is a result, not a crash of the benchmark
            rows.append((f"{name}: failed ({type(e).__name__})", float("nan"), float("nan")))
            continue
        rows.append((name, t, l1(img, refs["cubic"])))
    for name, t, err in rows:
        kernel = "cubic" if "cubic" in name else "wendland_c2"
        out.append((name, t, err, t / base[(kernel, "fast")], t / base[(kernel, "quality")]))
    return out


def bench_projection(a, results):
    header = [("renderer", 40), ("seconds", 9), ("L1 error", 9), ("÷ fs fast", 9), ("÷ fs quality", 12)]
    field = sph_clumps(a.n)
    rows = projection_rows(field, np.zeros(3), 1.0, a.size, a.runs)
    table(f"projection {a.size}² of sph_clumps N={a.n:,} (median of {a.runs})", header, rows)
    results["projection_clumps"] = rows


def bench_real(a, results):
    header = [("renderer", 40), ("seconds", 9), ("L1 error", 9), ("÷ fs fast", 9), ("÷ fs quality", 12)]
    gadget = fs.load(SHARED / "gadget2_cosmo_z00.dat", part="gas")
    # The file stores a recentred cut-out (coordinates around 0 in a 1e5 box): framed, not wrapped.
    lo, hi = gadget.bounds
    side = float((hi - lo)[:2].max())
    rows = projection_rows(gadget, lo, side, a.size, a.runs, peers=("swiftsimio", "sarracen"))
    table(f"projection {a.size}² of gadget2_cosmo_z00.dat gas ({len(gadget.positions):,})", header, rows)
    results["projection_gadget"] = rows


# --------------------------------------------------------------------------------------------- resample
def bench_resample(a, results):
    from swiftsimio.visualisation.volume_render_backends import backends_parallel

    from fieldscope.resample.sph_grid import resample

    field = sph_clumps(a.n)
    field.kernel = "wendland_c2"
    mass = field.masses.sum()
    t_fs, grid = timed(lambda: resample(field, 256, "exact", "cpu"), a.runs)
    err_fs = abs(grid.values.astype(np.float64).sum() * grid.spacing[0] ** 3 / mass - 1)
    x, y, z = (field.positions[:, i].astype(np.float64) for i in range(3))
    h = (field.support / GAMMA_WC2_3D).astype(np.float32)
    t_sw, img = timed(lambda: backends_parallel["scatter"](x, y, z, field.masses.astype(np.float32), h, 256), a.runs)
    err_sw = abs(np.asarray(img, dtype=np.float64).sum() / 256**3 / mass - 1)
    rows = [("fieldscope exact", t_fs, err_fs, 1.0), ("swiftsimio render_voxel_grid", t_sw, err_sw, t_sw / t_fs)]
    header = [("resampler", 30), ("seconds", 9), ("mass error", 11), ("÷ fieldscope", 13)]
    table(f"resampling sph_clumps N={a.n:,} to 256³ (median of {a.runs})", header, rows)
    results["resample"] = rows


# -------------------------------------------------------------------------------------------------- dvr
def dvr_once(field, size):
    scene = fs.Scene(render=fs.RenderSettings(mode="dvr", width=size, height=size))
    return fs.render(scene, field=field, device="cpu")


def bench_dvr(a, results):
    field = sph_clumps(a.n)
    dvr_once(field, 32)  # builds the neighbour grids and compiles
    runs = [dvr_once(field, 512) for _ in range(a.runs)]
    r = sorted(runs, key=lambda x: x.seconds)[len(runs) // 2]
    evals = r.extra["kernel_evaluations"]
    rows = [("fieldscope exact DVR", r.seconds, evals / r.seconds, r.cpu_seconds / r.seconds)]
    header = [("renderer", 24), ("seconds", 9), ("kernel evals / s", 17), ("CPU s / wall s", 15)]
    table(f"exact DVR 512² of sph_clumps N={a.n:,} (median of {a.runs})", header, rows)
    results["dvr"] = rows


def child_dvr(kind: str, n: int, size: int, runs: int) -> dict:
    """Build one set and time ``runs`` DVRs of it in this process (the scaling sections run it in a fresh
    interpreter, so its peak memory is the set's own)."""
    import resource

    if kind == "clumps":
        field = sph_clumps(n)
    else:
        rng = np.random.default_rng(3)
        if kind == "uniform":
            pos = rng.uniform(0.0, 1.0, (n, 3))
        else:  # a ρ ∝ r^-2.4 cusp from r = 1e-4 to 0.5: supports span three decades
            r = np.clip(0.5 * rng.uniform(0.0, 1.0, n) ** (1 / 0.6), 1e-4, None)
            v = rng.normal(size=(n, 3))
            pos = 0.5 + r[:, None] * v / np.linalg.norm(v, axis=1, keepdims=True)
        field = SphField(pos, None, np.full(n, 1.0 / n), kernel="wendland_c2")
    dvr_once(field, 16)
    done = sorted((dvr_once(field, size) for _ in range(runs)), key=lambda x: x.seconds)
    r = done[len(done) // 2]
    return {
        "seconds": r.seconds,
        "evals": r.extra["kernel_evaluations"],
        "decades": float(np.log10(field.support.max() / field.support.min())),
        "rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    }


def in_child(kind, n, size, runs):
    code = f"import json, bench_sph; print(json.dumps(bench_sph.child_dvr({kind!r}, {n}, {size}, {runs})))"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_scaling(a, results):
    sizes = [100_000, 1_000_000, 10_000_000]
    runs = {n: in_child("clumps", n, 128, a.runs) for n in sizes}
    t = {n: runs[n]["seconds"] for n in sizes}
    slope = float(np.polyfit(np.log10(sizes), np.log10([t[n] for n in sizes]), 1)[0])
    rss = {n: runs[n]["rss_bytes"] for n in sizes}
    per_particle = (rss[sizes[-1]] - rss[sizes[-2]]) / (sizes[-1] - sizes[-2])
    rows = [(f"N = {n:,}", t[n], runs[n]["evals"] / t[n], rss[n] / 2**20) for n in sizes]
    header = [("set", 16), ("seconds", 9), ("kernel evals / s", 17), ("peak RSS MiB", 13)]
    table(
        f"exact DVR 128² scaling (median of {a.runs}); log–log slope {slope:.2f}; "
        f"{per_particle:.0f} bytes per particle",
        header,
        rows,
    )
    results["scaling"] = {"rows": rows, "slope": slope, "bytes_per_particle": per_particle}


def bench_decades(a, results):
    n = 1_000_000
    uniform = in_child("uniform", n, 128, a.runs)
    cusp = in_child("cusp", n, 128, a.runs)
    tu, tc = uniform["seconds"], cusp["seconds"]
    rows = [
        (f"uniform cube ({uniform['decades']:.1f} decades of H)", tu, uniform["evals"] / tu, 1.0),
        (f"ρ ∝ r^-2.4 cusp ({cusp['decades']:.1f} decades of H)", tc, cusp["evals"] / tc, tc / tu),
    ]
    header = [("set (N = 1e6)", 36), ("seconds", 9), ("kernel evals / s", 17), ("÷ uniform", 10)]
    table(f"exact DVR 128²: supports spanning decades against uniform (median of {a.runs})", header, rows)
    results["decades"] = rows


SECTIONS = {
    "projection": bench_projection,
    "real": bench_real,
    "resample": bench_resample,
    "dvr": bench_dvr,
    "scaling": bench_scaling,
    "decades": bench_decades,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--only", default=",".join(SECTIONS), help=f"comma-separated sections ({', '.join(SECTIONS)})")
    ap.add_argument("--json", type=Path, help="also write the results here")
    a = ap.parse_args()
    results = {}
    print(f"fieldscope SPH benchmarks, CPU ({os.cpu_count()} cores)")
    for name in a.only.split(","):
        SECTIONS[name.strip()](a, results)
    if a.json:
        a.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()

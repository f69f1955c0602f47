"""SPH projection speed and accuracy: fieldscope's exact pixel-averaged projection against swiftsimio and
sarracen, all on the CPU, in one run.

Data: the ``sph_clumps`` demo (Plummer clumps in a background, supports spanning two decades) in the unit
cube, projected along z onto ``--size``² pixels covering the cube. Every renderer gets the same particles
and support radii H:

* swiftsimio ``project_pixel_grid`` backends ``fast`` and ``subsampled`` (parallel), which smooth with the
  2-D Wendland C2 kernel (h = H / 1.897367);
* sarracen ``interpolate_3d_proj`` (cubic spline line integrals, h = H / 2), with and without ``exact``;
* fieldscope ``exact`` with the kernel of each peer's comparison.

Errors are the relative L1 distance to a reference: fieldscope's exact projection at twice the resolution,
2 × 2 block-averaged (4× finer sub-pixel quadrature), with the matching kernel. Prints seconds (median of
``--runs``) and errors, and the ratios against fieldscope.

    python benchmarks/bench_sph.py [--n 1000000] [--size 1024] [--runs 3]

The peers are benchmark-only: ``pip install swiftsimio sarracen``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import fieldscope as fs
from fieldscope.datasets import sph_clumps


def timed(fn, runs):
    fn()  # warm-up: JIT compilation (numba, Warp)
    out, times = None, []
    for _ in range(runs):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def fieldscope_projection(field, kernel, size):
    field.kernel = kernel
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, target=(0.5, 0.5, 0.5), ortho_height=1.0, distance=2.0)
    scene = fs.Scene(camera=cam, render=fs.RenderSettings(mode="projection", width=size, height=size))
    return fs.render(scene, field=field, device="cpu").raw.astype(np.float64)


def l1(img, ref):
    return float(np.abs(img - ref).sum() / np.abs(ref).sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()

    field = sph_clumps(a.n)
    x, y, z = (field.positions[:, i].astype(np.float64) for i in range(3))
    H = field.support
    m = field.masses
    rows = []
    refs = {}
    for kernel in ("wendland_c2", "cubic"):
        ref = fieldscope_projection(field, kernel, 2 * a.size)
        refs[kernel] = ref.reshape(a.size, 2, a.size, 2).mean(axis=(1, 3))
        t, img = timed(lambda k=kernel: fieldscope_projection(field, k, a.size), a.runs)
        rows.append((f"fieldscope exact ({kernel})", t, l1(img, refs[kernel])))

    from swiftsimio.visualisation.projection_backends import backends_parallel

    gamma = 1.897367
    for backend in ("fast", "subsampled"):

        def run(b=backend):
            img = backends_parallel[b](x, y, m.astype(np.float32), (H / gamma).astype(np.float32), a.size, 0.0, 0.0)
            return np.asarray(img, dtype=np.float64).T[::-1]  # [x, y] -> rows from the top

        t, img = timed(run, a.runs)
        rows.append((f"swiftsimio {backend} (wendland_c2 2-D)", t, l1(img, refs["wendland_c2"])))

    import pandas as pd
    import sarracen

    rho = field.summed_densities("cpu")
    df = pd.DataFrame({"x": x, "y": y, "z": z, "h": H / 2.0, "m": m, "rho": rho})
    sdf = sarracen.SarracenDataFrame(df, params={})
    for exact in (False, True):

        def run(e=exact):
            img = sarracen.interpolate_3d_proj(
                sdf, "rho", x_pixels=a.size, y_pixels=a.size, xlim=(0, 1), ylim=(0, 1), exact=e
            )
            return np.asarray(img, dtype=np.float64)[::-1]  # [y, x] with y up -> rows from the top

        name = f"sarracen {'exact' if exact else 'default'} (cubic)"
        try:
            t, img = timed(run, 1 if exact else a.runs)
        except Exception as e:  # a peer's failure is a result, not a crash of the benchmark
            rows.append((f"{name}: failed ({type(e).__name__})", float("nan"), float("nan")))
            continue
        rows.append((name, t, l1(img, refs["cubic"])))

    base = {k: next(r[1] for r in rows if r[0] == f"fieldscope exact ({k})") for k in ("wendland_c2", "cubic")}
    print(f"sph_clumps N={a.n:,}, projection {a.size}x{a.size}, CPU (2 cores), median of {a.runs}")
    print(f"{'renderer':<44} {'seconds':>9} {'L1 error':>10} {'time / fieldscope':>18}")
    for name, t, err in rows:
        ref_t = base["cubic"] if "cubic" in name else base["wendland_c2"]
        print(f"{name:<44} {t:>9.3f} {err:>10.2e} {t / ref_t:>17.1f}x")


if __name__ == "__main__":
    main()

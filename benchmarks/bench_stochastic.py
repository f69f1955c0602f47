"""Stochastic SPH volume rendering: Piochowiak, Rapp & Dachsbacher's (CGF 2020) table, measured here.

The two-phase bubble demo (``--n`` particles on a jittered lattice, a gas bubble in a liquid, one transfer
function per phase, Shepard-normalised phase fields) at ``--size``², on the CPU. Columns, as in the paper:
particles; preprocessing (fieldscope's per-cell entropy importance; the dense cell tables are built once
per data set and reported beside it); ``fast`` and ``quality`` frame seconds and RMSE; the no-sampling
frame (every particle, p = 1: the exact image every RMSE is measured against, on the 0–255 scale); and the
volume-resampling baseline (the SPH issue's exact kernel-volume resampling to ``--grid``³, then one grid
DVR frame). Every time is the median of ``--runs`` runs.

The paper's Figure 8 experiment follows: uniform subsampling (constant p, no p_t or p_i, no per-cell
preprocessing) at the same frame time as each preset (RMSE interpolated in time between the uniform
runs of a grid of p that brackets it), and the ratio of the RMSEs. For reference, the ``exact`` renderer
draws the bubble's density as one field (one transfer function, unnormalised) next to the stochastic
renderer at p = 1 (the same cell-table walk since issue 15 retired the hash-grid integrator, which this
line compared against; benchmarks/bench_sph_exact.py measures the two).

    python benchmarks/bench_stochastic.py [--n 1000000] [--size 512] [--runs 3] [--json out.json]
        [--strip docs/gallery/stochastic_strip.png] [--demo sph_clumps --normalise]

``--demo sph_clumps`` runs the same table on the clustered one-phase demo (supports over two decades),
``--normalise`` with Shepard-normalised interpolation.

Targets (issue 4): fast ≥ 10× faster than no sampling at RMSE ≤ 4.4; at equal time, RMSE ≤ 0.5× uniform's;
importance preprocessing ≤ 5 % of one exact frame.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

import fieldscope as fs
from fieldscope.datasets import bubble, sph_clumps
from fieldscope.metrics import rmse


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--demo", choices=["bubble", "sph_clumps"], default="bubble", help="data (default bubble)")
    ap.add_argument("--normalise", action="store_true", help="Shepard-normalised one-phase fields too")
    ap.add_argument("--n", type=int, default=1_000_000, help="particles (default 1e6)")
    ap.add_argument("--size", type=int, default=512, help="image side in pixels (default 512)")
    ap.add_argument("--runs", type=int, default=3, help="runs per timing, the median is reported (default 3)")
    ap.add_argument("--grid", type=int, default=256, help="resampling baseline voxels per side (default 256)")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--json", help="also write the results as JSON")
    ap.add_argument("--strip", help="write the image strip exact / quality / fast / uniform / error maps here")
    a = ap.parse_args()

    t0 = time.perf_counter()
    field = {"bubble": bubble, "sph_clumps": sph_clumps}[a.demo](n=a.n)
    print(f"{a.demo}: {len(field.positions):,} particles ({time.perf_counter() - t0:.1f} s to make)")
    settings = dict(width=a.size, height=a.size, **({"normalise": True} if a.normalise else {}))
    base = fs.Scene(data=fs.DataSource(demo=a.demo), render=fs.RenderSettings(**settings))

    def render(**settings):
        # Validated, so that renderer options given flat (sampling, p_max, resample_grid) reach the renderer.
        r = fs.RenderSettings.model_validate({**base.render.model_dump(exclude_none=True), **settings})
        return fs.render(base.model_copy(update=dict(render=r)), field=field, device=a.device)

    def timed(**settings):
        results = [render(**settings) for _ in range(a.runs)]
        timed.importance = max(r.extra.get("importance_seconds", 0.0) for r in results)  # computed once, then kept
        return statistics.median(r.seconds for r in results), results[-1]

    exact_s, exact = timed(renderer="stochastic", preset="exact")  # no sampling: every particle, p = 1
    reference = exact.rgb8()
    # The exact frame draws with importance sampling at p = 1: the importance is computed there, first.
    table_s, importance_s = exact.extra["cell_table_seconds"], timed.importance
    rows = {}
    for preset in ("fast", "quality"):
        seconds, res = timed(renderer="stochastic", preset=preset)
        importance_s = max(importance_s or 0.0, timed.importance)
        rows[preset] = dict(
            seconds=seconds,
            rmse=rmse(res.rgb8(), reference),
            p=(res.scene.render.renderer.p_min, res.scene.render.renderer.p_max),
            evaluations=res.extra["kernel_evaluations"] / exact.extra["kernel_evaluations"],
            image=res.rgb8(),
        )

    # Figure 8: uniform subsampling at each preset's frame time. Uniform runs on a grid of p around each
    # preset's evaluation fraction, bracketing its time; RMSE is interpolated in log–log against time,
    # along the runs ordered by p (times made non-decreasing, so timing noise cannot fold the curve).
    factors = (0.35, 0.6, 1.0, 1.6, 2.5)
    grid = sorted({round(float(r["evaluations"]) * f, 5) for r in rows.values() for f in factors})
    uniform = []
    for p in grid:
        seconds, res = timed(renderer="stochastic", sampling="uniform", p_max=min(p, 1.0))
        uniform.append((p, seconds, rmse(res.rgb8(), reference), res.rgb8()))
    log_t = np.log(np.maximum.accumulate([u[1] for u in uniform]))
    log_p, log_e = np.log([u[0] for u in uniform]), np.log([u[2] for u in uniform])
    for row in rows.values():
        at = np.log(row["seconds"])
        row.update(
            uniform_p=float(np.exp(np.interp(at, log_t, log_p))),
            uniform_rmse=float(np.exp(np.interp(at, log_t, log_e))),
            uniform_image=min(uniform, key=lambda u: abs(np.log(u[1] / row["seconds"])))[3],
        )
    uniform_table = [(p, s_, e) for p, s_, e, _ in uniform]

    # Volume resampling baseline: exact kernel-volume resampling, then grid DVR frames.
    t = time.perf_counter()
    first = render(renderer="resampled", resample_grid=a.grid)
    resample_s = time.perf_counter() - t - first.seconds
    grid_frame_s, _ = timed(renderer="resampled", resample_grid=a.grid)

    # The exact renderer on the bubble's density as one field, beside the stochastic walk at p = 1.
    one = dict(multiphase=False, normalise=False)
    march_s, _ = timed(renderer="exact", **one)
    walk_s, _ = timed(renderer="stochastic", preset="exact", **one)

    f, q = rows["fast"], rows["quality"]
    print()
    print(
        f"{'particles':>10} | {'preproc s':>9} | {'fast s':>7} {'RMSE':>5} | {'quality s':>9} {'RMSE':>5} | "
        f"{'exact s':>7} | {'resampling s + frame s':>22}"
    )
    print(
        f"{len(field.positions):>10,} | {importance_s:>9.3f} | {f['seconds']:>7.3f} {f['rmse']:>5.2f} | "
        f"{q['seconds']:>9.3f} {q['rmse']:>5.2f} | {exact_s:>7.2f} | {resample_s:>12.2f} + {grid_frame_s:>7.3f}"
    )
    print("(paper, GPU, 4.35 M: 0.010–0.029 | 0.993 8.28 | 5.050 4.36 | 10.27 | 143.2 + 0.124)")
    print()
    print(
        f"cell tables (once per data set): {table_s:.3f} s; importance: {importance_s:.3f} s = "
        f"{100 * importance_s / exact_s:.2f} % of an exact frame (target ≤ 5 %)"
    )
    for name, row in rows.items():
        print(
            f"{name:>8}: p ∈ [{row['p'][0]:g}, {row['p'][1]:g}], {exact_s / row['seconds']:.1f}× faster than exact, "
            f"{100 * row['evaluations']:.1f} % of its kernel evaluations, RMSE {row['rmse']:.2f}"
        )
    print()
    print("Figure 8 — equal time: importance + view sampling against uniform subsampling")
    print("uniform runs: " + ", ".join(f"p {p:.4f} {s_:.3f} s RMSE {e:.2f}" for p, s_, e in uniform_table))
    print(f"{'preset':>8} | {'s':>6} {'RMSE':>6} | {'uniform p at that time':>22} {'RMSE':>6} | ratio (target ≤ 0.5)")
    for name, row in rows.items():
        print(
            f"{name:>8} | {row['seconds']:>6.3f} {row['rmse']:>6.2f} | {row['uniform_p']:>22.4f} "
            f"{row['uniform_rmse']:>6.2f} | {row['rmse'] / row['uniform_rmse']:.2f}"
        )
    print()
    print(
        f"one field (density, unnormalised): exact renderer {march_s:.2f} s, stochastic walk with p = 1 {walk_s:.2f} s"
    )
    fast_ok = exact_s / f["seconds"] >= 10 and f["rmse"] <= 4.4
    eq_ok = all(r["rmse"] <= 0.5 * r["uniform_rmse"] for r in rows.values())
    pre_ok = importance_s <= 0.05 * exact_s
    print(
        f"targets: fast ≥10× at RMSE ≤ 4.4: {'met' if fast_ok else 'NOT met'}; equal-time ≤ 0.5×: "
        f"{'met' if eq_ok else 'NOT met'}; preprocessing ≤ 5 %: {'met' if pre_ok else 'NOT met'}"
    )

    if a.strip:
        from PIL import Image

        def err(img):
            e = np.abs(img.astype(float) - reference.astype(float)).mean(axis=2) * 8
            return np.repeat(np.clip(e, 0, 255)[..., None], 3, axis=2).astype(np.uint8)

        tiles = [reference, q["image"], f["image"], f["uniform_image"], err(f["image"]), err(f["uniform_image"])]
        Image.fromarray(np.concatenate(tiles, axis=1)).save(a.strip)
        print(
            f"wrote {a.strip}: exact | quality | fast | uniform at fast's time | |fast − exact|×8 | |uniform − exact|×8"
        )
    if a.json:
        out = dict(
            particles=len(field.positions),
            size=a.size,
            runs=a.runs,
            cell_table_seconds=table_s,
            importance_seconds=importance_s,
            exact_seconds=exact_s,
            resample_seconds=resample_s,
            resampled_frame_seconds=grid_frame_s,
            hash_grid_exact_one_field_seconds=march_s,
            cell_walk_exact_one_field_seconds=walk_s,
            presets={k: {kk: vv for kk, vv in v.items() if "image" not in kk} for k, v in rows.items()},
            uniform=[dict(p=p, seconds=s_, rmse=e) for p, s_, e in uniform_table],
        )
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()

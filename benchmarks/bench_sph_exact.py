"""Exact SPH DVR: time and memory of one integrator on 10⁷ particles, or on supports spanning 3.5 decades.

Issue 15 retired the hash-grid exact integrator (``sph_march``) for the stochastic renderer's cell-table
walk at p = 1 after this measurement. One run of this script measures the ``exact`` renderer as the
checkout on ``PYTHONPATH`` draws it, in its own process (so the peak RSS is that integrator's): run it
on a checkout before the retirement (commit 4f24968) for the hash-grid numbers, on this one for the walk.
``--renderer stochastic --preset exact`` draws the walk at p = 1 on either.

Data (deterministic):

* ``uniform``: ``--n`` particles uniform in [0, 1]³, one support H = (50 / (4/3 π n))^(1/3) (50 neighbours).
* ``decades``: ``--n`` particles around three centres, radii log-uniform over 3.5 decades (n ∝ r⁻³),
  H = η r with η = (150 ln K / n)^(1/3) (≈ 50 neighbours at every radius): the supports span 3.5 decades.

Printed: the setup seconds (first render minus a frame: neighbour structures + compile), the median frame
seconds over ``--runs``, the peak host RSS, the RSS of the data alone, and the bytes of the integrator's
device structures (the arrays of the cached cell tables or hash grids; Warp's hash grid counted as its
cell starts/ends and four int32 arrays per particle).

    python benchmarks/bench_sph_exact.py --data uniform --n 10000000 --size 256 --runs 3 [--renderer exact]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import time

import numpy as np
import warp as wp

import fieldscope as fs
from fieldscope.fields import SphField


def uniform(n: int, seed: int = 0) -> tuple[SphField, fs.TransferFunction]:
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3))
    h = (50.0 / (4.0 / 3.0 * np.pi * n)) ** (1.0 / 3.0)
    field = SphField(pos, np.full(n, h), np.full(n, 1.0 / n), densities=np.ones(n), kernel="cubic")
    tf = fs.TransferFunction(colormap="viridis", scale="linear", vmin=0.5, vmax=1.5, unit_distance=1.0)
    return field, tf


def decades(n: int, seed: int = 0, span: float = 10**3.5) -> tuple[SphField, fs.TransferFunction]:
    rng = np.random.default_rng(seed)
    r_max = 0.3
    r = r_max * np.exp(-rng.random(n) * np.log(span))
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    centres = np.array([[0.35, 0.4, 0.45], [0.65, 0.55, 0.5], [0.5, 0.7, 0.6]])
    pos = centres[rng.integers(0, 3, n)] + direction * r[:, None]
    h = (150.0 * np.log(span) / n) ** (1.0 / 3.0) * r
    # n(r) = (n/3) / (4π r³ ln K) per centre: ρ = m n(r) with m = 1/n.
    rho = 1.0 / (3.0 * 4.0 * np.pi * r**3 * np.log(span))
    field = SphField(pos, h, np.full(n, 1.0 / n), densities=rho, kernel="cubic")
    tf = fs.TransferFunction(colormap="inferno", scale="log", vmin=1.0, vmax=1e8, unit_distance=0.3)
    return field, tf


def arrays_bytes(obj, seen: set) -> int:
    """Bytes of the Warp arrays reachable from ``obj``'s attributes (structs, lists, dicts, tuples)."""
    if id(obj) in seen:
        return 0
    seen.add(id(obj))
    if isinstance(obj, wp.array):
        return int(obj.capacity)
    if isinstance(obj, wp.HashGrid):
        return 0  # counted by hash_grid_bytes
    if isinstance(obj, dict):
        return sum(arrays_bytes(v, seen) for v in obj.values())
    if isinstance(obj, list | tuple):
        return sum(arrays_bytes(v, seen) for v in obj)
    names = getattr(obj, "__dict__", None)
    if names is None or isinstance(obj, np.ndarray | type):
        return 0
    return sum(arrays_bytes(v, seen) for k, v in names.items() if not k.startswith("__"))


def device_bytes(field: SphField) -> dict:
    out = {}
    seen: set = set()
    if "_grids" in field.__dict__:
        pg = next(iter(field._grids.values()))
        cells = sum(8 * g._dim_x * g._dim_y * g._dim_z for g in pg.grids)  # cell starts and ends, int32
        # Per particle: points (12 B, in arrays_bytes), inv_h, a, w of SphData (12 B), the grid's ids (16 B).
        out["hash_grid"] = arrays_bytes(pg, seen) + cells + 28 * len(field.positions)
    if "_cell_data" in field.__dict__:
        out["cell_tables"] = arrays_bytes(field._cell_data, seen)
    if "_importance" in field.__dict__:
        out["importance"] = arrays_bytes(field._importance, seen)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", choices=["uniform", "decades"], default="uniform")
    ap.add_argument("--n", type=int, default=10_000_000)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--renderer", default="exact")
    ap.add_argument("--preset", default="quality")
    ap.add_argument("--step", type=float, default=None, help="step (default the field's quality step)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", help="append the result as one JSON line to this file")
    a = ap.parse_args()

    t = time.perf_counter()
    field, tf = {"uniform": uniform, "decades": decades}[a.data](a.n)
    data_s = time.perf_counter() - t
    data_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    settings = dict(width=a.size, height=a.size, renderer=a.renderer, preset=a.preset, normalise=False)
    if a.step:
        settings["step"] = a.step
    sc = fs.Scene(transfer=tf, render=fs.RenderSettings(multiphase=False, **settings))
    t = time.perf_counter()
    first = fs.render(sc, field=field, device=a.device)
    first_s = time.perf_counter() - t
    frames = [first.seconds] + [fs.render(sc, field=field, device=a.device).seconds for _ in range(a.runs - 1)]
    frame_s = statistics.median(frames)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    dev = device_bytes(field)
    h = field.support
    row = dict(
        data=a.data,
        particles=len(h),
        h_range=[float(h.min()), float(h.max())],
        size=a.size,
        renderer=a.renderer,
        preset=a.preset,
        step=first.scene.render.step,
        data_seconds=data_s,
        setup_seconds=first_s - first.seconds,
        frame_seconds=frame_s,
        frames=frames,
        peak_rss_gib=peak,
        data_rss_gib=data_rss,
        device_bytes=dev,
        alpha_max=float(first.raw[..., 3].max()),
        evaluations=first.extra.get("kernel_evaluations"),
    )
    print(
        f"{a.data} {len(h):,} particles, H {h.min():.3g}–{h.max():.3g} ({np.log10(h.max() / h.min()):.2f} decades), "
        f"{a.size}², renderer {a.renderer} ({a.preset}): setup {row['setup_seconds']:.1f} s, frame {frame_s:.2f} s "
        f"(runs {', '.join(f'{x:.2f}' for x in frames)}), peak RSS {peak:.2f} GiB (data {data_rss:.2f} GiB), "
        f"device structures {', '.join(f'{k} {v / 2**20:.0f} MiB' for k, v in dev.items())}, "
        f"evaluations {row['evaluations']}, max α {row['alpha_max']:.3f}"
    )
    if a.json:
        with open(a.json, "a") as fh:
            fh.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()

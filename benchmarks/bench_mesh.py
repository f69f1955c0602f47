"""The Voronoi mesh of the ``voronoi_cloud`` demo: build and cached-load seconds, bytes per cell.

Each measurement is a fresh process (imports and the cloud's generation not counted: 1–2 s) that builds the
periodic mesh — boundary images, Delaunay adjacency, seed grid — into an empty cache directory, then another
that reads the same mesh back from that directory (:mod:`fieldscope.fields.delaunay`); medians of
``--runs``. Columns: cells; Qhull's build (``scipy.spatial.Delaunay``, the build before TetGen; only up to
``--qhull-max`` cells, it takes ~75 s at 10⁶); the default build (TetGen where installed); the cached load
(wall seconds, and the process's CPU seconds, which another load on the machine changes less);
the mesh's bytes per cell (its arrays: generators with images, centres, owners, CSR adjacency, seed grid);
and the process's peak resident memory above what it held before the build, per cell.

    python benchmarks/bench_mesh.py [--n 100000 1000000] [--runs 3] [--qhull-max 100000] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

# What one fresh process runs: build (or read back) the mesh of the cloud and report seconds and memory.
CHILD = """
import json, resource, sys, time
import scipy.spatial
from fieldscope.datasets import voronoi_cloud
from fieldscope.fields import delaunay, voronoi
n, using = int(sys.argv[1]), sys.argv[2]
cells = voronoi_cloud(n=n)
if using != "default":
    delaunay.backend = lambda: using
elif delaunay.backend() == "tetgen":
    import tetgen
before = int(open("/proc/self/statm").read().split()[1]) * resource.getpagesize()
t, c = time.perf_counter(), time.process_time()
mesh = voronoi.VoronoiMesh(cells.positions, cells.volumes, cells.box, cells.boundary)
seconds, cpu = time.perf_counter() - t, time.process_time() - c
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
arrays = (mesh.points, mesh.centres, mesh.owner, mesh.nbr_start, mesh.nbr, mesh.seed)
print(json.dumps(dict(seconds=seconds, cpu=cpu, built_by=mesh.built_by, bytes=sum(a.nbytes for a in arrays),
                      peak_above=peak - before)))
"""


def run(n: int, using: str, cache: str) -> dict:
    env = {**os.environ, "FIELDSCOPE_CACHE_DIR": cache}
    out = subprocess.run([sys.executable, "-c", CHILD, str(n), using], env=env, capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(out.stderr)
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench(n: int, runs: int, qhull_max: int) -> dict:
    row = {"cells": n}
    cases = [("qhull", "qhull")] if n <= qhull_max else []
    cases.append(("build", "default"))
    for name, using in cases:
        builds, loads = [], []
        for _ in range(runs):
            with tempfile.TemporaryDirectory() as cache:
                builds.append(run(n, using, cache))
                if name == "build":
                    loads.append(run(n, using, cache))
        row[name] = statistics.median(b["seconds"] for b in builds)
        row[f"{name}_cpu"] = statistics.median(b["cpu"] for b in builds)
        row[f"{name}_runs"] = [b["seconds"] for b in builds]
        if name == "build":
            row["built_by"] = builds[0]["built_by"]
            row["cached"] = statistics.median(b["seconds"] for b in loads)
            assert all(b["built_by"] == "cache" for b in loads)
            row["bytes_per_cell"] = builds[0]["bytes"] / n
            row["peak_bytes_per_cell"] = statistics.median(b["peak_above"] for b in builds) / n
    return row


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--qhull-max", type=int, default=100_000)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    rows = [bench(n, a.runs, a.qhull_max) for n in a.n]
    if a.json:
        print(json.dumps(rows, indent=1))
        return rows
    print("| cells | Qhull build | build (by) | cached load | mesh bytes/cell | build peak bytes/cell |")
    print("|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        qhull = f"{r['qhull']:.2f} s (CPU {r['qhull_cpu']:.2f} s)" if "qhull" in r else "—"
        print(
            f"| {r['cells']:,} | {qhull} | {r['build']:.2f} s (CPU {r['build_cpu']:.2f} s, {r['built_by']}) "
            f"| {r['cached']:.2f} s "
            f"| {r['bytes_per_cell']:.0f} | {r['peak_bytes_per_cell']:.0f} |"
        )
    return rows


if __name__ == "__main__":
    main()

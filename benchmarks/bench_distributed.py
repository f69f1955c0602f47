"""Data-parallel rendering over MPI (issue 17): the same command at 1, 2 and 4 ranks, oversubscribed on this
machine's cores, with each rank's stages, peak memory and share of the particles.

Files are the end-to-end benchmark's generated Gadget HDF5 snapshots (:mod:`snapshots`: clustered gas in a
periodic box, with densities), read in shares (:mod:`fieldscope.distributed.load`): each rank reads about
1/N of the file and keeps its domain's particles and their ghosts. One rank is a plain process (no
``mpirun``: at N = 1 nothing changes). The command is an exact SPH projection at ``--size``² pixels; each
configuration runs ``--repeat`` times and the table gives medians, with the slowest rank's stage seconds,
the largest peak RSS of a rank, the ghost fraction (ghosts over owned particles, over all ranks) and the
compositing seconds per megapixel.

    python benchmarks/bench_distributed.py [--n 1e6] [--ranks 1,2,4] [--size 1024] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from snapshots import DEFAULT_DIR, gadget_snapshot


def mpirun() -> str:
    here = Path(sys.executable).parent / "mpirun"
    return str(here) if here.exists() else (shutil.which("mpirun") or "mpirun")


def run(ranks: int, file: Path, size: int, out: Path) -> dict:
    fs = str(Path(sys.executable).parent / "fieldscope")
    args = ["render", str(file), "--mode", "projection", "--width", str(size), "--height", str(size), "--json"]
    cmd = [fs, *args, "-o", str(out), "--no-progress"]
    if ranks > 1:
        cmd = [mpirun(), "--allow-run-as-root", "--oversubscribe", "-n", str(ranks), *cmd]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{ranks} ranks failed: {done.stderr.strip().splitlines()[-1:]}")
    info = json.loads([line for line in done.stdout.splitlines() if line.startswith("{")][-1])
    return {"wall": wall, **info}


def summary(ranks: int, runs: list[dict], size: int) -> dict:
    def med(f):
        return statistics.median(f(r) for r in runs)

    row = {"ranks": ranks, "wall": med(lambda r: r["wall"]), "frames": med(lambda r: r["seconds"])}
    if ranks > 1:
        row.update(
            read=med(lambda r: r["stages"]["read"]),
            render=med(lambda r: r["stages"]["render"]),
            composite=med(lambda r: r["stages"]["composite"]),
            peak_mib=med(lambda r: max(p["peak_rss"] for p in r["per_rank"])) / 2**20,
            ghosts=med(lambda r: sum(p["ghosts"] for p in r["per_rank"]) / sum(p["elements"] for p in r["per_rank"])),
            shares=all(r["read_in_shares"] for r in runs),
        )
        row["composite_per_mpx"] = row["composite"] / (size * size / 1e6)
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=float, default=1e6, help="particles (default 1e6)")
    p.add_argument("--ranks", default="1,2,4", help="rank counts, comma-separated")
    p.add_argument("--size", type=int, default=1024, help="image side in pixels")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--data-dir", type=Path, default=DEFAULT_DIR)
    a = p.parse_args(argv)
    file = gadget_snapshot(int(a.n), True, a.data_dir, log=lambda s: print(s, file=sys.stderr))
    rows = []
    for ranks in (int(x) for x in a.ranks.split(",")):
        runs = [run(ranks, file, a.size, a.data_dir / f"distributed_{ranks}.png") for _ in range(a.repeat)]
        rows.append(summary(ranks, runs, a.size))
        print(f"{ranks} ranks: {rows[-1]}", file=sys.stderr)
    one = rows[0]["wall"] if rows and rows[0]["ranks"] == 1 else None
    head = f"{int(a.n):,} particles, exact projection {a.size}², medians of {a.repeat}"
    print(f"\n{head} (this machine's cores oversubscribed)\n")
    columns = ["ranks", "wall s (÷ 1 rank)", "frames s", "read s", "render s", "composite s (per Mpx)"]
    columns += ["peak MiB a rank", "ghosts / owned", "read in shares"]
    print("| " + " | ".join(columns) + " |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ratio = f" ({one / r['wall']:.2f}×)" if one else ""
        if r["ranks"] == 1:
            print(f"| 1 | {r['wall']:.2f}{ratio} | {r['frames']:.2f} | — | — | — | — | — | — |")
            continue
        print(
            f"| {r['ranks']} | {r['wall']:.2f}{ratio} | {r['frames']:.2f} | {r['read']:.2f} | {r['render']:.2f} | "
            f"{r['composite']:.3f} ({r['composite_per_mpx']:.3f}) | {r['peak_mib']:.0f} | {r['ghosts']:.2f} | "
            f"{'yes' if r['shares'] else 'no'} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

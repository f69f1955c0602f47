"""Data-parallel rendering over MPI (issue 17): the same command at 1, 2 and 4 ranks, oversubscribed on this
machine's cores, with each rank's stages, peak memory and share of the elements.

Files are the end-to-end benchmark's generated snapshots (:mod:`snapshots`). ``--kind sph``: clustered gas in
a periodic box as Gadget HDF5 with densities, read in shares (:mod:`fieldscope.distributed.load`: each rank
reads about 1/N of the file and keeps its domain's particles and their ghosts), drawn as an exact SPH
projection. ``--kind voronoi``: Arepo cells in a periodic box drawn by the exact cell walk
(``voronoi-walk``), read in shares too: each rank builds the mesh of its cells and those its box needs
(from an empty mesh cache each run, as the end-to-end benchmark's cold runs). One rank is a plain process
(no ``mpirun``: at N = 1 nothing changes). Each configuration runs ``--repeat`` times on a fresh process;
the table gives medians: the wall time of the whole command, the slowest rank's stage seconds, the largest peak RSS of a
rank (of the process at one rank) and its bytes per element held, the ghost fraction (ghosts over owned
elements, over all ranks) and the compositing seconds per megapixel. Memory is also given above the floor of
a process at that rank count (the same command on a snapshot of :data:`FLOOR_ELEMENTS`: Python, NumPy, Warp,
h5py, mpi4py and Open MPI, the kernels and the image), as a share of one rank's above its own floor, beside
the issue's target 1/N · (1 + ghosts / owned).

``--kind sheet``: dark matter of an ``--n``³ Zel'dovich sheet drawn as a phase-space sheet (``psea``
column density), read by its Lagrangian blocks (:mod:`fieldscope.distributed.sheets`).

``--no-densities`` reads the SPH snapshot written without densities: one process sums them over the whole
file, each rank over its domain and ghosts (the ghosts' sums come back from their owners).

``--budget SIZE`` runs each configuration with ``--memory-budget SIZE`` (each rank's) and reports a refusal
(exit 2, its one-line message) instead of failing: the data one rank cannot hold, rendered by several.

    python benchmarks/bench_distributed.py [--kind sph] [--n 1e6] [--ranks 1,2,4] [--size 1024] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from snapshots import DEFAULT_DIR, arepo_cells, dark_matter, gadget_snapshot

#: Elements of the snapshot whose run measures the process floor at each rank count.
FLOOR_ELEMENTS = 10_000


def mpirun() -> str:
    here = Path(sys.executable).parent / "mpirun"
    return str(here) if here.exists() else (shutil.which("mpirun") or "mpirun")


def command(kind: str, file: Path, size: int, out: Path, budget: str | None) -> list[str]:
    fs = str(Path(sys.executable).parent / "fieldscope")
    mode = {
        "sph": ["--mode", "projection"],
        "voronoi": ["--mode", "dvr", "--renderer", "voronoi-walk"],
        "sheet": ["--mode", "projection", "--renderer", "psea"],
    }[kind]
    cmd = [fs, "render", str(file), *mode, "--width", str(size), "--height", str(size), "--json"]
    cmd += ["-o", str(out), "--no-progress"]
    return cmd + (["--memory-budget", budget] if budget else [])


def run(ranks: int, cmd: list[str], cache: Path) -> dict:
    """One fresh run: wall seconds, the ``--json`` record (or the refusal) and the process's peak RSS."""
    if ranks > 1:
        cmd = [mpirun(), "--allow-run-as-root", "--oversubscribe", "-n", str(ranks), *cmd]
    shutil.rmtree(cache / "meshes", ignore_errors=True)  # every run builds its Voronoi mesh
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}  # as installed: .pyc kept
    env["FIELDSCOPE_CACHE_DIR"] = str(cache)
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        child = subprocess.Popen(cmd, stdout=out, stderr=err, env=env)
        _, status, usage = os.wait4(child.pid, 0)
        wall = time.perf_counter() - t0
        out.seek(0), err.seek(0)
        stdout, stderr = out.read(), err.read()
    code = os.waitstatus_to_exitcode(status)
    if code == 2:
        lines = [x for x in stderr.splitlines() if x.startswith("fieldscope: error:")]
        return {"wall": wall, "refused": lines[0] if lines else stderr.strip()[-300:]}
    if code != 0:
        raise SystemExit(f"{ranks} ranks failed: {stderr.strip().splitlines()[-1:]}")
    info = json.loads([line for line in stdout.splitlines() if line.startswith("{")][-1])
    return {"wall": wall, "peak_rss": usage.ru_maxrss * 1024, **info}


def summary(ranks: int, runs: list[dict], size: int, n: int) -> dict:
    if any("refused" in r for r in runs):
        return {"ranks": ranks, "wall": statistics.median(r["wall"] for r in runs), "refused": runs[0]["refused"]}

    def med(f):
        return statistics.median(f(r) for r in runs)

    row = {"ranks": ranks, "wall": med(lambda r: r["wall"]), "frames": med(lambda r: r["seconds"])}
    if ranks == 1:
        row.update(peak_mib=med(lambda r: r["peak_rss"]) / 2**20, bytes_per=med(lambda r: r["peak_rss"] / n))
        return row

    row.update(
        {
            f"{k}_s": med(lambda r, k=k: r["stages"].get(k, 0.0))
            for k in ("read", "ghosts", "redistribute", "prepare", "render", "composite")
        },
        peak_mib=med(lambda r: largest(r)["peak_rss"]) / 2**20,
        bytes_per=med(lambda r: largest(r)["peak_rss"] / max(1, largest(r)["elements"] + largest(r)["ghosts"])),
        ghosts=med(lambda r: sum(p["ghosts"] for p in r["per_rank"]) / sum(p["elements"] for p in r["per_rank"])),
        shares=all(r["read_in_shares"] for r in runs),
    )
    row["composite_per_mpx"] = row["composite_s"] / (size * size / 1e6)
    row["composite_share"] = row["composite_s"] / row["frames"]
    return row


def largest(r: dict) -> dict:
    """The rank of a run that peaked highest."""
    return max(r["per_rank"], key=lambda p: p["peak_rss"])


def floor_mib(ranks: int, cmd: list[str], cache: Path) -> float:
    """The peak RSS (MiB) of the largest rank of ``cmd`` on the floor snapshot: what a process holds at this
    rank count before the data."""
    r = run(ranks, cmd, cache)
    return (r["peak_rss"] if ranks == 1 else largest(r)["peak_rss"]) / 2**20


def with_floor(rows: list[dict], floors: dict[int, float]) -> None:
    """Each row's peak above its floor and its share of one rank's above one rank's floor."""
    one = next((r for r in rows if r["ranks"] == 1 and "peak_mib" in r), None)
    for r in rows:
        if "peak_mib" not in r:
            continue
        r["floor_mib"] = floors[r["ranks"]]
        r["above_mib"] = r["peak_mib"] - r["floor_mib"]
        if one is not None and r["ranks"] > 1:
            r["share"] = r["above_mib"] / one["above_mib"]
            r["target"] = (1.0 + r["ghosts"]) / r["ranks"]


def table(rows: list[dict], title: str) -> str:
    one = rows[0]["wall"] if rows and rows[0]["ranks"] == 1 and "refused" not in rows[0] else None
    columns = ["ranks", "wall s (÷ 1 rank)", "read s", "ghosts s", "redistribute s", "render s (prepare)"]
    columns += ["composite s (per Mpx, of frame)"]
    columns += ["peak MiB a rank (floor)", "above the floor ÷ 1 rank's (target)"]
    columns += ["B / element a rank", "ghosts / owned", "read in shares"]
    lines = [f"\n{title}\n", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        ratio = f" ({one / r['wall']:.2f}×)" if one else ""
        if "refused" in r:
            lines.append(f"| {r['ranks']} | refused after {r['wall']:.1f} s: {r['refused']} |" + " |" * 10)
        elif r["ranks"] == 1:
            lines.append(
                f"| 1 | {r['wall']:.2f}{ratio} | — | — | — | {r['frames']:.2f} | — | {r['peak_mib']:.0f} "
                f"({r['floor_mib']:.0f}) | — | {r['bytes_per']:.0f} | — | — |"
            )
        else:
            share = f"{r['share']:.2f} ({r['target']:.2f})" if "share" in r else "—"
            lines.append(
                f"| {r['ranks']} | {r['wall']:.2f}{ratio} | {r['read_s']:.2f} | {r['ghosts_s']:.2f} | "
                f"{r['redistribute_s']:.2f} | {r['render_s']:.2f} ({r['prepare_s']:.2f}) | {r['composite_s']:.3f} "
                f"({r['composite_per_mpx']:.3f}, {100 * r['composite_share']:.1f} %) | {r['peak_mib']:.0f} "
                f"({r['floor_mib']:.0f}) | {share} | {r['bytes_per']:.0f} | "
                f"{r['ghosts']:.2f} | {'yes' if r['shares'] else 'no'} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kind", choices=["sph", "voronoi", "sheet"], default="sph")
    p.add_argument("--n", type=float, default=1e6, help="particles or cells, or a sheet's side (default 1e6)")
    p.add_argument("--ranks", default="1,2,4", help="rank counts, comma-separated")
    p.add_argument("--size", type=int, default=1024, help="image side in pixels")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--budget", help="each rank's --memory-budget (e.g. 2.5G)")
    p.add_argument(
        "--no-densities", action="store_true", help="SPH: the snapshot without densities (each rank sums its own)"
    )
    p.add_argument("--data-dir", type=Path, default=DEFAULT_DIR)
    a = p.parse_args(argv)
    n = int(a.n)
    log = lambda s: print(s, file=sys.stderr)  # noqa: E731
    snapshot = {"sph": gadget_snapshot, "voronoi": arepo_cells, "sheet": dark_matter}[a.kind]
    args = (not a.no_densities,) if a.kind == "sph" else ()
    floor = round(FLOOR_ELEMENTS ** (1 / 3)) if a.kind == "sheet" else FLOOR_ELEMENTS
    file, floor_file = (snapshot(m, *args, a.data_dir, log=log) for m in (n, floor))
    rows, floors = [], {}
    elements = n**3 if a.kind == "sheet" else n
    for ranks in (int(x) for x in a.ranks.split(",")):
        out = a.data_dir / f"distributed_{a.kind}_{ranks}.png"
        floors[ranks] = floor_mib(ranks, command(a.kind, floor_file, a.size, out, None), a.data_dir / "cache")
        cmd = command(a.kind, file, a.size, out, a.budget)
        runs = [run(ranks, cmd, a.data_dir / "cache") for _ in range(a.repeat)]
        rows.append(summary(ranks, runs, a.size, elements))
        log(f"{ranks} ranks: {rows[-1]}")
    with_floor(rows, floors)
    what = {
        "sph": "particles, exact projection",
        "voronoi": "Voronoi cells, exact cell walk (DVR)",
        "sheet": "particles of a dark-matter sheet, column density of its tetrahedra (psea)",
    }[a.kind]
    what += ", densities summed" if a.no_densities else ""
    budget = f", memory budget {a.budget} a rank" if a.budget else ""
    title = f"{elements:,} {what} {a.size}², medians of {a.repeat}{budget} (this machine's cores oversubscribed)"
    print(table(rows, title))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

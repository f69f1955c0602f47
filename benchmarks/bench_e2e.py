"""End to end: whole ``fieldscope`` processes on generated snapshot files, wall time and peak memory, against
peers that read the same file and draw the same image, each in its own process, in the same run (issue 16).

Files (:mod:`snapshots`, cached in ``--data-dir``): clustered SPH gas as Gadget HDF5, with and without
densities, at each of ``--sizes`` particles; the Arepo-like Voronoi cloud of ``--cells`` cells.

Cases (``--only`` picks some):

``projection``
    ``fieldscope render FILE --mode projection --width 1024 --height 1024``; peers: swiftsimio's parallel
    ``fast`` projection (``peers/swiftsimio_projection.py``) and yt 4's ``ProjectionPlot`` saved with its
    colour bar (``peers/yt_projection.py``), both over the whole box, 1024².
``projection-nodens``
    The same command on the file without densities.
``dvr``
    ``fieldscope render FILE --mode dvr --renderer stochastic --preset fast --width 512 --height 512``.
``resample``
    ``fieldscope resample FILE --grid 256``; peer: swiftsimio's parallel voxel deposit at 256³ over the box
    (``peers/swiftsimio_voxels.py``).
``region``
    The projection of the 1/64 sub-box (a cell of the box's 4×4×4 grid: the one holding the median count
    of particles, so neither a void nor the densest clump) with ``--region x0,y0,z0,x1,y1,z1``, against the
    whole file's projection; skipped, with a note, where the CLI has no ``--region``.
``voronoi``
    ``fieldscope render CELLS --mode projection --width 1024 --height 1024``: the whole process, the
    Delaunay mesh included. Meshes are kept on disk keyed by the cells themselves (a copy of a file is the
    same key), so each cold run starts from an empty mesh cache (``FIELDSCOPE_CACHE_DIR`` is the benchmark's
    own, its ``meshes`` folder removed first); ``voronoi-again`` renders the same file a second time, its mesh
    read back.
``first-render``
    In one process through the Python API: ``fs.load``, then the same 1024² projection twice; the first
    call's seconds less its reported per-field preparation (``--json``'s ``prepare_seconds``, the sum of its
    ``prepare`` record, stage → seconds) against the second call's.
``huge`` (only with ``--huge``)
    5·10⁷ particles, projection and stochastic ``fast`` DVR at 1024²: whether they fit.

Measurement: each command is a fresh process (``subprocess.Popen``, reaped with ``os.wait4``): wall seconds by
``time.perf_counter`` around it (interpreter start and imports included), CPU seconds (user + system, all
threads) and peak resident memory from that child's own rusage (``ru_maxrss``): on a machine shared with
other work the wall time stretches, the CPU seconds far less. Python's bytecode cache is on for every
command (:func:`child_env`). Every case runs ``--repeat`` times; the table
gives medians, the JSON every run (yt's first run of a file builds its particle index, written beside the
file; swiftsimio compiles its numba kernels in every process, as it caches none). Files are read from the
page cache (they were just written or read).

Bytes per particle above the input arrays, with P(N) the peak resident bytes of the command on N particles
and I(N) the bytes of its input arrays as stored in the file (positions 3 × float32, masses, smoothing
lengths and, where present, densities, float32 each: 24 or 20 bytes per particle; for cells positions,
masses and densities; particle IDs are read but not counted)::

    B = (P(N) − P(N₀) − (I(N) − I(N₀))) / (N − N₀),    N₀ = 10⁴

— the same command on the 10⁴-particle file is the baseline process (interpreter, libraries, kernels,
images and tables that do not grow with N). A program that never holds all its input at once (yt reads and
deposits chunk by chunk) comes out below zero.

Image extents: fieldscope's ``--json`` ``extent`` (its camera's footprint), the peers' from their side
files; all are printed, so a framing that does not spend the pixels on the box shows.

    python benchmarks/bench_e2e.py [--sizes 1e6,1e7] [--repeat 3] [--only projection,dvr] [--cells 1e6]
                                   [--data-dir /tmp/fieldscope-bench] [--json out.json] [--huge]

The peers are benchmark-only: ``pip install swiftsimio yt``.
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
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import snapshots  # noqa: E402

PEERS = Path(__file__).resolve().parent / "peers"
FIELDSCOPE = str(Path(sys.executable).with_name("fieldscope"))
BASE_N = 10_000
HUGE_N = 50_000_000
PROJECTION = ("--mode", "projection", "--width", "1024", "--height", "1024")
DVR = ("--mode", "dvr", "--renderer", "stochastic", "--preset", "fast", "--width", "512", "--height", "512")
HUGE_DVR = ("--mode", "dvr", "--renderer", "stochastic", "--preset", "fast", "--width", "1024", "--height", "1024")
CASES = ("projection", "projection-nodens", "dvr", "resample", "region", "voronoi", "first-render")

#: The first-render case: load once, render the same projection twice, print both records as JSON.
API_SCRIPT = """
import json, sys, time
import fieldscope as fs
t = time.perf_counter()
field = fs.load(sys.argv[1])
load = time.perf_counter() - t
scene = fs.Scene(render=fs.RenderSettings(mode="projection", width=1024, height=1024))
renders = []
for _ in range(2):
    t = time.perf_counter()
    result = fs.render(scene, field=field, device=sys.argv[2])
    renders.append({"call_seconds": time.perf_counter() - t, **result.info()})
print(json.dumps({"load_seconds": load, "renders": renders}))
"""


@dataclass
class Run:
    """One whole process: wall seconds, CPU seconds (user + system, all threads), peak resident bytes, exit
    status, its JSON record and side file."""

    seconds: float
    cpu: float
    rss: int
    rc: int
    info: dict | None = None
    sidecar: dict | None = None
    error: str = ""


@dataclass
class Row:
    """One case at one size: fieldscope's runs, each peer's runs, and what the table shows."""

    case: str
    n: int
    runs: list = field(default_factory=list)
    peers: dict = field(default_factory=dict)
    bytes_per_particle: float | None = None
    peer_bytes: dict = field(default_factory=dict)
    note: str = ""
    target: str = "—"
    extra: dict = field(default_factory=dict)

    def seconds(self, runs=None) -> float:
        runs = self.runs if runs is None else runs
        ok = [r.seconds for r in runs if r.rc == 0]
        return statistics.median(ok) if ok and len(ok) == len(runs) else float("nan")

    def cpu(self, runs=None) -> float:
        runs = self.runs if runs is None else runs
        return statistics.median(r.cpu for r in runs) if runs else float("nan")

    def rss(self, runs=None) -> float:
        runs = self.runs if runs is None else runs
        return statistics.median(r.rss for r in runs) if runs else float("nan")


#: Runs the command from a small process and writes its rusage (peak RSS in KiB, CPU seconds) to a file. A
#: child forked straight from a large parent (a test session) carries the parent's pages into its peak RSS
#: until it execs (Linux keeps that high-water mark across exec); forked from this launcher, it starts small.
LAUNCHER = """
import json, os, sys
pid = os.fork()
if pid == 0:
    os.execvp(sys.argv[2], sys.argv[2:])
_, status, usage = os.wait4(pid, 0)  # this child's rusage alone, not the maximum over all
with open(sys.argv[1], "w") as f:
    json.dump([usage.ru_maxrss, usage.ru_utime + usage.ru_stime], f)
sys.exit(os.waitstatus_to_exitcode(status))
"""


def child_env() -> dict:
    """The commands' environment: this one, with Python's bytecode cache on for fieldscope's and the peers'
    alike, as an installed package has it (pip compiles it at install). A shell that sets
    ``PYTHONDONTWRITEBYTECODE`` (this sandbox's does) would make each process compile its modules' source
    again, 0.1–0.3 s of a start-up."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def measure(cmd: list[str], sidecar: Path | None = None) -> Run:
    """Run ``cmd`` as a fresh process: its wall time, its own peak RSS, and the last JSON line it printed."""
    if sidecar is not None:
        sidecar.unlink(missing_ok=True)
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err, tempfile.TemporaryDirectory() as tmp:
        usage_file = Path(tmp) / "usage.json"
        t0 = time.perf_counter()
        launch = [sys.executable, "-S", "-c", LAUNCHER, str(usage_file), *cmd]
        rc = subprocess.run(launch, stdout=out, stderr=err, env=child_env()).returncode
        seconds = time.perf_counter() - t0
        maxrss, cpu = json.loads(usage_file.read_text()) if usage_file.exists() else (0, 0.0)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read().decode(errors="replace"), err.read().decode(errors="replace")
    run = Run(seconds, cpu, maxrss * 1024, rc)
    lines = [line for line in stdout.splitlines() if line.startswith("{")]
    if lines:
        run.info = json.loads(lines[-1])
    if sidecar is not None and sidecar.exists():
        run.sidecar = json.loads(sidecar.read_text())
    if run.rc != 0:
        tail = [line for line in stderr.strip().splitlines() if line.strip()]
        run.error = tail[-1][:200] if tail else f"exit status {run.rc}"
    return run


def input_bytes(path: Path) -> int:
    """Bytes of the arrays a render takes as input, as the file stores them (IDs not counted)."""
    import h5py

    with h5py.File(path, "r") as h5:
        gas = h5["PartType0"]
        names = ("Coordinates", "Masses", "SmoothingLength", "Density")
        return sum(gas[k].size * gas[k].dtype.itemsize for k in names if k in gas)


def particle_count(path: Path) -> int:
    import h5py

    with h5py.File(path, "r") as h5:
        return int(h5["PartType0/Coordinates"].shape[0])


def median_region(path: Path, per_axis: int = 4, block: int = 1 << 22) -> tuple[str, float]:
    """The cell of the box's ``per_axis``³ grid holding the median particle count: ``--region`` text and the
    fraction of the particles in it."""
    import h5py

    with h5py.File(path, "r") as h5:
        box = float(np.ravel(h5["Header"].attrs["BoxSize"])[0])
        coords = h5["PartType0/Coordinates"]
        counts = np.zeros(per_axis**3, dtype=np.int64)
        for start in range(0, coords.shape[0], block):
            cell = np.clip((coords[start : start + block] / box * per_axis).astype(np.int64), 0, per_axis - 1)
            counts += np.bincount((cell[:, 0] * per_axis + cell[:, 1]) * per_axis + cell[:, 2], minlength=len(counts))
    pick = int(np.argsort(counts, kind="stable")[len(counts) // 2])
    ijk = np.array([pick // per_axis**2, (pick // per_axis) % per_axis, pick % per_axis])
    lo, hi = ijk * box / per_axis, (ijk + 1) * box / per_axis
    return ",".join(f"{v:g}" for v in (*lo, *hi)), float(counts[pick] / counts.sum())


class Bench:
    """The run: files, options, the rows measured so far and the baselines (per case and tool)."""

    def __init__(self, a):
        self.a = a
        self.dir = Path(a.data_dir)
        self.out = self.dir / "out"
        self.out.mkdir(parents=True, exist_ok=True)
        self.rows: list[Row] = []
        self.baselines: dict = {}
        self.device = ["--device", a.device] if a.device else []

    # -------------------------------------------------------------------------------------- commands
    def render(self, file: Path, out: Path, *args) -> list[str]:
        return [FIELDSCOPE, "render", str(file), *args, "-o", str(out), "--json", *self.device]

    def peer(self, script: str, file: Path, out: Path) -> list[str]:
        return [sys.executable, str(PEERS / script), str(file), str(out)]

    def particles(self, n: int, densities: bool = True) -> Path:
        return snapshots.gadget_snapshot(n, densities, self.dir, log=self.log)

    def log(self, text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def repeat(self, label: str, cmd: list[str], sidecar: Path | None = None, times: int | None = None) -> list[Run]:
        runs = []
        for k in range(times or self.a.repeat):
            runs.append(measure(cmd, sidecar))
            r = runs[-1]
            state = "ok" if r.rc == 0 else f"FAILED: {r.error}"
            self.log(f"  {label} run {k + 1}: {r.seconds:.2f} s ({r.cpu:.2f} CPU-s), {r.rss / 2**20:.0f} MiB, {state}")
        return runs

    def per_particle(self, key: str, make_cmd, densities: bool, runs: list[Run], n: int, sidecar=None):
        """Bytes per particle above the input (module docstring) of ``runs`` at ``n``; the baseline (the
        same command at :data:`BASE_N`) measured once per ``key``."""
        ok = [r for r in runs if r.rc == 0]
        if not ok or n <= BASE_N:
            return None
        if key not in self.baselines:
            base = self.particles(BASE_N, densities)
            run = measure(make_cmd(base), sidecar)
            self.baselines[key] = (run, input_bytes(base)) if run.rc == 0 else None
            self.log(f"  baseline {key} at N = {BASE_N:,}: {run.rss / 2**20:.0f} MiB")
        if self.baselines[key] is None:
            return None
        base, base_input = self.baselines[key]
        file = self.particles(n, densities)
        peak = statistics.median(r.rss for r in ok)
        return (peak - base.rss - (input_bytes(file) - base_input)) / (n - BASE_N)

    # ------------------------------------------------------------------------------------------ cases
    def case(self, name: str, n: int, densities: bool, args, suffix: str, peers: dict) -> Row:
        """A ``fieldscope`` command and its peers on the ``n``-particle file, with bytes per particle."""
        row = Row(name, n)
        file = self.particles(n, densities)
        out = self.out / f"{name}_{n}{suffix}"

        def fs_cmd(path, o=out):
            return args(path, o)

        self.log(f"{name}, N = {n:,}")
        row.runs = self.repeat("fieldscope", fs_cmd(file))
        row.bytes_per_particle = self.per_particle(("fs", name), fs_cmd, densities, row.runs, n)
        for peer, script in peers.items():
            o = self.out / f"{name}_{n}_{peer}{suffix}"
            side = Path(f"{o}.json")

            def peer_cmd(path, s=script, o=o):
                return self.peer(s, path, o)

            row.peers[peer] = self.repeat(peer, peer_cmd(file), side)
            row.peer_bytes[peer] = self.per_particle((peer, name), peer_cmd, densities, row.peers[peer], n, side)
        self.rows.append(row)
        return row

    def projection(self, n: int, densities: bool = True) -> Row:
        peers = {"swiftsimio": "swiftsimio_projection.py", "yt": "yt_projection.py"} if densities else {}
        name = "projection" if densities else "projection-nodens"
        return self.case(name, n, densities, lambda f, o: self.render(f, o, *PROJECTION), ".png", peers)

    def dvr(self, n: int) -> Row:
        return self.case("dvr", n, True, lambda f, o: self.render(f, o, *DVR), ".png", {})

    def resample(self, n: int) -> Row:
        def cmd(f, o):
            return [FIELDSCOPE, "resample", str(f), "--grid", "256", "-o", str(o), "--json", *self.device]

        return self.case("resample", n, True, cmd, ".npy", {"swiftsimio": "swiftsimio_voxels.py"})

    def region(self, n: int) -> Row:
        row = Row("region", n)
        file = self.particles(n)
        help_text = subprocess.run([FIELDSCOPE, "render", "--help"], capture_output=True, text=True).stdout
        if "--region" not in help_text:
            row.note = "skipped: this fieldscope's render has no --region"
            self.log(f"region, N = {n:,}: {row.note}")
            self.rows.append(row)
            return row
        box, share = median_region(file)
        row.extra.update(region=box, share=share)
        row.note = f"region {box} ({share:.1%} of the particles)"
        self.log(f"region, N = {n:,}: {row.note}")
        row.runs = self.repeat("fieldscope", self.render(file, self.out / "region.png", *PROJECTION, "--region", box))
        full = next((r for r in self.rows if r.case == "projection" and r.n == n), None)
        if full is None:  # the whole file's time, measured here when the projection case did not run
            full = Row(
                "projection", n, runs=self.repeat("whole file", self.render(file, self.out / "whole.png", *PROJECTION))
            )
        row.extra["full_seconds"] = full.seconds()
        self.rows.append(row)
        return row

    def voronoi(self, cells: int) -> None:
        file = snapshots.arepo_cells(cells, self.dir, log=self.log)
        cold, again = Row("voronoi", cells), Row("voronoi-again", cells)
        self.log(f"voronoi, {cells:,} cells")
        cache = self.dir / "cache"
        before = os.environ.get("FIELDSCOPE_CACHE_DIR")
        os.environ["FIELDSCOPE_CACHE_DIR"] = str(cache)  # the children's caches: never the user's meshes
        try:
            for k in range(self.a.repeat):
                copy = self.dir / f"voronoi-run-{os.getpid()}-{k}.hdf5"
                shutil.copyfile(file, copy)
                shutil.rmtree(cache / "meshes", ignore_errors=True)
                cmd = self.render(copy, self.out / "voronoi.png", *PROJECTION)
                try:
                    cold.runs += self.repeat("fieldscope, fresh file", cmd, times=1)
                    again.runs += self.repeat("fieldscope, same file again", cmd, times=1)
                finally:
                    copy.unlink(missing_ok=True)
        finally:
            if before is None:
                del os.environ["FIELDSCOPE_CACHE_DIR"]
            else:
                os.environ["FIELDSCOPE_CACHE_DIR"] = before
        self.rows += [cold, again]

    def first_render(self, n: int) -> Row:
        row = Row("first-render", n)
        file = self.particles(n)
        self.log(f"first-render, N = {n:,}")
        row.runs = self.repeat("fieldscope API", [sys.executable, "-c", API_SCRIPT, str(file), self.a.device or "auto"])
        self.rows.append(row)
        return row

    def huge(self) -> None:
        file = self.particles(HUGE_N)
        for name, args in (("huge-projection", PROJECTION), ("huge-dvr", HUGE_DVR)):
            row = Row(name, HUGE_N)
            self.log(f"{name}, N = {HUGE_N:,}")
            row.runs = self.repeat("fieldscope", self.render(file, self.out / f"{name}.png", *args), times=1)
            row.bytes_per_particle = self.per_particle(
                ("fs", name),
                lambda f, a=args, nm=name: self.render(f, self.out / f"{nm}.png", *a),
                True,
                row.runs,
                HUGE_N,
            )
            self.rows.append(row)


# ---------------------------------------------------------------------------------------------- targets
def preparation(info: dict) -> float:
    """Seconds of per-field preparation a render reports (``prepare_seconds``: its ``prepare`` record, stage →
    seconds, summed); 0 where it reports none."""
    if "prepare_seconds" in info:
        return float(info["prepare_seconds"])
    return float(sum((info.get("prepare") or {}).values()))


def mesh_seconds(info: dict | None) -> float | None:
    """The Voronoi mesh's seconds where the ``--json`` record names them, else ``None``."""
    if not info:
        return None
    for record in (info.get("prepare") or {}, info):
        for key, value in record.items():
            if "mesh" in key and isinstance(value, (int, float)):
                return float(value)
    return None


def verdict(ok: bool) -> str:
    return "**pass**" if ok else "**FAIL**"


def first_render_ratio(row: Row) -> tuple[float, float, float, float]:
    """Medians of the first call, its preparation, the second call, and (first − preparation) / second."""
    firsts, preps, seconds = [], [], []
    for r in row.runs:
        if r.rc == 0 and r.info:
            first, second = r.info["renders"]
            firsts.append(first["call_seconds"])
            preps.append(preparation(first))
            seconds.append(second["call_seconds"])
    if not firsts:
        return (float("nan"),) * 4
    ratios = [(f - p) / s for f, p, s in zip(firsts, preps, seconds, strict=True)]
    return statistics.median(firsts), statistics.median(preps), statistics.median(seconds), statistics.median(ratios)


def set_targets(rows: list[Row]) -> None:
    """The issue's targets, each on the row it speaks of (issue 16, "Targets on this CPU")."""

    def peer_ratio(row, peer):
        return row.seconds(row.peers[peer]) / row.seconds() if peer in row.peers else float("nan")

    for row in rows:
        t, checks = row.seconds(), []
        if row.case == "projection" and row.n == 1_000_000:
            checks += [f"≤ 1.5 s {verdict(t <= 1.5)}", f"≥ 3× yt {verdict(peer_ratio(row, 'yt') >= 3)}"]
            extent = next((r.info.get("extent") for r in row.runs if r.info), None)
            fills = extent is not None and np.allclose(extent, [0, snapshots.BOX] * 2, atol=0.01 * snapshots.BOX)
            checks.append(f"the box fills the image {verdict(fills)}")
        if row.case == "projection-nodens" and row.n == 1_000_000:
            checks.append(f"≤ 1.6 s {verdict(t <= 1.6)}")
        if row.case in ("projection", "projection-nodens", "dvr", "resample") and row.n == 10_000_000:
            b = row.bytes_per_particle
            checks.append(f"≤ 100 B/particle {verdict(b is not None and b <= 100)}")
        if row.case == "region" and row.runs and row.n == 10_000_000:
            ratio = t / row.extra["full_seconds"]
            checks.append(f"≤ 1/8 of the full file ({ratio:.3f}) {verdict(ratio <= 1 / 8)}")
        if row.case == "voronoi" and row.n == 1_000_000:
            mesh = [mesh_seconds(r.info) for r in row.runs]
            if all(m is not None for m in mesh) and mesh:
                checks.append(f"mesh {statistics.median(mesh):.1f} s ≤ 20 s {verdict(statistics.median(mesh) <= 20)}")
            else:  # the whole process bounds the mesh from above
                checks.append(f"whole process ≤ 20 s (mesh not reported) {verdict(t <= 20)}")
        if row.case == "first-render":
            *_, ratio = first_render_ratio(row)
            checks.append(f"first − preparation ≤ 1.2× repeated ({ratio:.2f}) {verdict(ratio <= 1.2)}")
        if row.case.startswith("huge"):
            checks.append(f"fits {verdict(bool(row.runs) and row.runs[0].rc == 0)}")
        if checks:
            row.target = "; ".join(checks)


# ---------------------------------------------------------------------------------------------- output
def num(x, fmt=".2f") -> str:
    return "—" if x is None or x != x else format(x, fmt)


def failed(runs: list[Run]) -> str | None:
    bad = [r for r in runs if r.rc != 0]
    return f"failed: {bad[0].error}" if bad else None


def markdown(rows: list[Row]) -> str:
    head = "| case | N | fieldscope s | CPU-s | peak MiB | B/particle | swiftsimio s (÷ fs) | yt s (÷ fs) | target |"
    lines = [head, "|---" * 9 + "|"]
    for row in rows:
        if not row.runs:
            lines.append(f"| {row.case} | {row.n:,} | {row.note} | | | | | | {row.target} |")
            continue
        t = row.seconds()
        if row.case == "first-render":
            first, prep, second, _ = first_render_ratio(row)
            t = first
        fs_cell = failed(row.runs) or num(t)
        peers = []
        for peer in ("swiftsimio", "yt"):
            runs = row.peers.get(peer)
            if not runs:
                peers.append("—")
                continue
            p = row.seconds(runs)
            mib, b = row.rss(runs) / 2**20, row.peer_bytes.get(peer)
            peers.append(
                failed(runs) or f"{p:.2f} ({p / t:.1f}×; {row.cpu(runs):.1f} CPU-s, {mib:.0f} MiB, {num(b, '.0f')} B/p)"
            )
        bpp = num(row.bytes_per_particle, ".0f")
        lines.append(
            f"| {row.case} | {row.n:,} | {fs_cell} | {num(row.cpu())} | {row.rss() / 2**20:.0f} | {bpp} "
            f"| {peers[0]} | {peers[1]} "
            f"| {row.target} |"
        )
    return "\n".join(lines)


def json_table(rows: list[Row]) -> str:
    """fieldscope's own ``--json`` seconds beside the process's: where the time goes."""
    head = "| case | N | process s | total_seconds | load_seconds | seconds (frames) | prepare_seconds | note |"
    lines = [head, "|---" * 8 + "|"]
    for row in rows:
        ok = [r for r in row.runs if r.rc == 0 and r.info]
        if not ok:
            continue
        if row.case == "first-render":
            first, prep, second, ratio = first_render_ratio(row)
            load = statistics.median(r.info["load_seconds"] for r in ok)
            frames = [statistics.median(r.info["renders"][i]["seconds"] for r in ok) for i in (0, 1)]
            note = f"calls {first:.2f} / {second:.2f} s, frames {frames[0]:.2f} / {frames[1]:.2f} s (first / repeated)"
            lines.append(
                f"| {row.case} | {row.n:,} | {num(row.seconds())} | — | {num(load)} | — | {num(prep)} | {note} |"
            )
            continue

        def med(key, runs=ok):
            values = [r.info.get(key) for r in runs]
            return statistics.median(values) if all(isinstance(v, (int, float)) for v in values) else None

        prep = statistics.median(preparation(r.info) for r in ok)
        stages = ok[-1].info.get("prepare") or {}
        note = ", ".join(f"{k} {v:.2f}" for k, v in stages.items()) or row.note
        lines.append(
            f"| {row.case} | {row.n:,} | {num(row.seconds())} | {num(med('total_seconds'))} "
            f"| {num(med('load_seconds'))} | {num(med('seconds'))} | {num(prep)} | {note} |"
        )
    return "\n".join(lines)


def extents(rows: list[Row]) -> str:
    """Each image's footprint, fieldscope's beside its peers' (field length units)."""
    lines = []
    for row in rows:
        ok = [r for r in row.runs if r.rc == 0 and r.info]
        if not ok or not row.peers:
            continue
        text = f"{row.case} N = {row.n:,}: fieldscope {fmt_extent(footprint(ok[-1].info))}"
        for peer, runs in row.peers.items():
            side = next((r.sidecar for r in reversed(runs) if r.sidecar), None)
            text += f"; {peer} {fmt_extent(side and side['extent'])}"
        lines.append(text)
    return "\n".join(lines)


def footprint(info: dict) -> list | None:
    """An image's ``extent``, or a resampled grid's [x0, x1, y0, y1, z0, z1] from its origin and spacing."""
    if "origin" in info:
        return [
            o + s for o, d, n in zip(info["origin"], info["spacing"], info["dims"], strict=True) for s in (0, d * n)
        ]
    return info.get("extent")


def fmt_extent(extent) -> str:
    if not extent:
        return "(not reported)"
    pairs = [f"[{extent[i]:.4g}, {extent[i + 1]:.4g}]" for i in range(0, len(extent), 2)]
    return " × ".join(pairs)


def sizes(text: str) -> list[int]:
    return [int(float(s)) for s in text.split(",") if s.strip()]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="1e6,1e7", help="particle counts, comma-separated (default 1e6,1e7)")
    p.add_argument("--cells", type=float, default=1e6, help="Voronoi cells (default 1e6)")
    p.add_argument("--repeat", type=int, default=3, help="runs of each command; the table gives medians")
    p.add_argument("--only", help=f"cases, comma-separated ({', '.join(CASES)})")
    p.add_argument("--huge", action="store_true", help=f"also {HUGE_N:.0e} particles: projection and DVR fit")
    p.add_argument("--data-dir", default=str(snapshots.DEFAULT_DIR), help="where generated files are cached")
    p.add_argument("--device", help="passed to fieldscope as --device (default: fieldscope's own, auto)")
    p.add_argument("--json", help="save every run's measurements here")
    a = p.parse_args(argv)
    only = CASES if a.only is None else tuple(s.strip() for s in a.only.split(","))
    unknown = set(only) - set(CASES)
    if unknown:
        p.error(f"unknown case(s) {', '.join(sorted(unknown))} (cases: {', '.join(CASES)})")
    bench = Bench(a)
    for n in sizes(a.sizes):
        if "projection" in only:
            bench.projection(n)
        if "projection-nodens" in only:
            bench.projection(n, densities=False)
        if "dvr" in only:
            bench.dvr(n)
        if "resample" in only:
            bench.resample(n)
        if "region" in only:
            bench.region(n)
        if "first-render" in only:
            bench.first_render(n)
    if "voronoi" in only:
        bench.voronoi(int(a.cells))
    if a.huge:
        bench.huge()
    set_targets(bench.rows)
    print(f"\nWhole processes, medians of {a.repeat} (this machine: {os.cpu_count()} cores)\n")
    print(markdown(bench.rows))
    print("\nfieldscope's --json records (medians)\n")
    print(json_table(bench.rows))
    print("\nImage extents\n")
    print(extents(bench.rows))
    print(f"\nBaselines (the same command at N = {BASE_N:,}): peak MiB\n")
    for (tool, case), base in bench.baselines.items():
        print(f"{case}, {tool}: " + ("failed" if base is None else f"{base[0].rss / 2**20:.0f}"))
    if a.json:
        baselines = {f"{case}/{tool}": base and asdict(base[0]) for (tool, case), base in bench.baselines.items()}
        record = {"argv": sys.argv[1:], "rows": [asdict(r) for r in bench.rows], "baselines": baselines}
        Path(a.json).write_text(json.dumps(record, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Cost of the shared ray prologue: CPU-seconds per frame of every integrator it serves, against a baseline.

Each frame is one untiled launch (one thread), timed by process CPU time. With ``--baseline SRC`` (the
``src`` folder of another checkout, e.g. a ``git worktree`` of the commit before the prologue) the
baseline's integrator modules are loaded beside this tree's and the renderer draws every case with the two
kernels in turn, frame by frame, in one process: both see the same load from whatever else shares the
cores, which a comparison of two separate runs on a busy machine does not.

    PYTHONPATH=src python benchmarks/bench_prologue.py [--baseline OLD/src] [--size 256] [--runs 7]
        [--cases TEXT] [--sph-n N] [--json]

Cases: grid DVR of the Visible Male CT head (../shared/data/grid, bench_grid's view and translucent TF,
x voxel / 5 steps) with and without empty-space skipping, trilinear and nearest; grid MIP and line integral;
the Voronoi walk and the linear march (``voronoi_cloud`` demo, 20,000 cells) in DVR and projection; the
stochastic SPH walk on the two-phase ``bubble`` demo (``--sph-n`` particles) at each preset, ``exact`` being
its p ≡ 1 walk (what the ``exact`` renderer draws), and the ``exact`` renderer on the one-phase ``sph_clumps``
(30,000 particles, supports over two decades: several levels of cells) in an orthographic view. Prints
the median over ``--runs`` of each case's CPU-seconds per frame and the ratio to the baseline.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import statistics
import sys
from pathlib import Path

import fieldscope as fs
from fieldscope import datasets
from fieldscope.render import renderers

ROOT = Path(__file__).resolve().parents[1]
SESSION = ROOT / "examples" / "sessions" / "vis_male_bone_skin.json"
#: The kernel factories the prologue serves, and the integrator modules that define them.
FACTORIES = {
    "grid_dvr_kernel": "grid_march",
    "scalar_kernel": "projection",
    "voronoi_kernel": "voronoi_march",
    "stochastic_dvr_kernel": "sph_stochastic",
}


@functools.cache
def head():
    """The CT head session and its grid (loaded once, and only for the cases that draw it)."""
    session = fs.Scene.load(SESSION)
    return session, fs.load(session.data.path)


def cases(size: int, sph_n: int):
    """(name, build) of each measured render: ``build()`` gives its (scene, field), the data loaded once."""
    cam = fs.Camera(projection="ortho", up="-z", azimuth=90, elevation=0)

    def grid(**render):
        session, ct = head()
        settings = fs.RenderSettings(width=size, height=size, step=float(ct.spacing[0]) / 5, **render)
        tf = {"transfer": session.transfer} if settings.mode == "dvr" else {}
        return fs.Scene(camera=cam, render=settings, **tf), ct

    for interpolation in ("trilinear", "nearest"):
        for skip in (True, False):
            march = {"name": "grid_march", "skip_empty": skip}
            name = f"grid dvr {interpolation} {'+' if skip else '-'}ESS"
            yield name, functools.partial(grid, renderer=march, interpolation=interpolation)
    for mode in ("mip", "projection"):
        yield f"grid {mode}", functools.partial(grid, mode=mode)
    cloud = functools.cache(lambda: datasets.load_demo("voronoi_cloud", n=20_000))
    view = fs.Camera(azimuth=30, elevation=20)
    for name in ("voronoi-walk", "voronoi-linear"):
        for mode in ("dvr", "projection"):
            render = fs.RenderSettings(width=size, height=size, mode=mode, renderer=name)
            yield f"{name} {mode}", functools.partial(lambda r: (fs.Scene(camera=view, render=r), cloud()), render)
    # The bubble's scene names its demo, so that its per-phase transfer functions apply (as in bench_stochastic).
    bubble = functools.cache(lambda: datasets.load_demo("bubble", n=sph_n))
    for preset in ("exact", "quality", "fast"):
        render = fs.RenderSettings(width=size, height=size, renderer="stochastic", preset=preset)
        scene = fs.Scene(data=fs.DataSource(demo="bubble"), render=render)
        yield f"stochastic {preset}", functools.partial(lambda s: (s, bubble()), scene)
    render = fs.RenderSettings(width=size, height=size, renderer="exact")
    scene = fs.Scene(camera=fs.Camera(projection="ortho", azimuth=30, elevation=20), render=render)
    yield "exact sph_clumps", lambda: (scene, datasets.load_demo("sph_clumps", n=30_000))


def baseline_factories(src: Path) -> dict:
    """The kernel factories of the checkout whose package is ``src/fieldscope``, loaded as extra modules of
    this tree's ``fieldscope.render.integrators`` (their relative imports resolve to this tree's helpers)."""
    found = {}
    folder = src / "fieldscope" / "render" / "integrators"
    for factory, module in FACTORIES.items():
        name = f"fieldscope.render.integrators._baseline_{module}"
        spec = importlib.util.spec_from_file_location(name, folder / f"{module}.py")
        loaded = importlib.util.module_from_spec(spec)
        sys.modules[name] = loaded
        spec.loader.exec_module(loaded)
        found[factory] = getattr(loaded, factory)
    return found


def plugins() -> list:
    """The renderer plugin modules that call the factories of :data:`FACTORIES`."""
    modules = {sys.modules[r.prepare.__module__] for r in renderers.REGISTRY.values()}
    return [m for m in modules if any(hasattr(m, name) for name in FACTORIES)]


def frame_seconds(scene: fs.Scene, field, factories: dict) -> float:
    """CPU seconds of one untiled frame drawn with ``factories`` (after a launch that compiles)."""
    for module in plugins():
        for name, factory in factories.items():
            if hasattr(module, name):
                setattr(module, name, factory)
    return fs.render(scene, field=field, device="cpu", tiled=False).cpu_seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", type=Path, help="src folder of the checkout to compare with")
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--cases", default="", help="only the cases whose name holds this text")
    ap.add_argument("--sph-n", type=int, default=200_000, help="particles of the stochastic cases' bubble")
    ap.add_argument("--json", action="store_true", help="also print the rows as JSON")
    a = ap.parse_args()

    folder = "fieldscope.render.integrators"
    trees = {"this": {name: getattr(sys.modules[f"{folder}.{module}"], name) for name, module in FACTORIES.items()}}
    if a.baseline:
        trees = {"baseline": baseline_factories(a.baseline.resolve()), **trees}
    rows = []
    for name, build in cases(a.size, a.sph_n):
        if a.cases not in name:
            continue
        scene, field = build()
        for factories in trees.values():
            frame_seconds(scene, field, factories)  # compile, upload, warm the caches
        times = {tree: [] for tree in trees}
        for _ in range(a.runs):  # the trees in turn, so that both meet the same load
            for tree, factories in trees.items():
                times[tree].append(frame_seconds(scene, field, factories))
        rows.append(dict(case=name, **{tree: statistics.median(t) for tree, t in times.items()}))
    print(f"CPU-seconds per frame, one thread, {a.size}x{a.size}, median of {a.runs}")
    head = "".join(f" {tree:>9}" for tree in trees) + (f" {'ratio':>7}" if a.baseline else "")
    print(f"{'case':<26}{head}")
    for r in rows:
        ratio = f" {r['this'] / r['baseline']:>7.3f}" if a.baseline else ""
        print(f"{r['case']:<26}" + "".join(f" {r[tree]:>9.4f}" for tree in trees) + ratio)
    if a.json:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()

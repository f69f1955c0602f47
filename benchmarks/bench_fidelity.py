"""Fidelity: each renderer's error at its defaults on every shared real file, against that kind's exact reference.

One row per (file, kind, renderer/mode at the defaults), with the peers' error on the same file and
reference where a peer draws it:

``sph`` (``shared/data/sph``)
    Column density (orthographic, looking down z at the bounds' xy square, as ``bench_sph.py``'s ``real``)
    by the ``quality`` and ``fast`` presets against the ``exact`` preset (every particle's exact pixel
    integral): relative L1 (``bench_sph.l1``), and the image's smallest and largest pixel. With the Wendland
    C2 kernel the peer is swiftsimio ``project_pixel_grid`` (backend ``fast``, parallel; h = H / 1.897367;
    periodic fields get their box); with the cubic kernel the peers are sarracen ``interpolate_3d_proj``
    (h = H / 2, ``normalize=False``, default and ``exact``) and yt's SPH projection (``ProjectionPlot`` of
    the summed density, its cubic kernel of support H), each against fieldscope's exact image with the
    peer's kernel.
``sheet`` (``shared/data/darkmatter``, Arepo 32³ DM at z = 2 and z = 0 as phase-space sheets)
    ``psea`` DVR at its defaults against ``psea-exact`` (every event sorted), default camera, the exact
    image's transfer function: RMSE on 0–255 (``fs.compare``), as ``bench_psea.py``.
``voronoi`` (``shared/data/voronoi``)
    ``voronoi-nearest``, ``voronoi-linear`` and ``sph-proxy`` DVR and column-density projection at their
    defaults against the exact ``voronoi-walk`` (the default for cells), default camera, the walk's
    transfer function: RMSE 0–255.
``grid`` (``shared/data/grid``)
    ``grid_march`` DVR at its defaults (empty-space skipping, the default step) against the
    ``--no-skip-empty`` march at a quarter of the default step, orthographic along −x as ``bench_grid.py``:
    RMSE 0–255; yt's volume renderer (5 samples per cell, the same transfer function) against the same
    reference, where ``import yt`` works.

    python benchmarks/bench_fidelity.py [--size 256] [--data DIR] [--only sph,voronoi,sheet,grid]
                                        [--json OUT] [--markdown] [--no-peers]

``--markdown`` also prints the table as Markdown (the README's fidelity table). Peers missing from the
environment print "—". All on the CPU; the default run takes a few minutes on two cores. The pinned
bounds are in ``tests/test_fidelity.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fieldscope as fs  # noqa: E402
from fieldscope.fields.convert import convert  # noqa: E402
from fieldscope.render import renderers  # noqa: E402
from fieldscope.render.integrators.sph_projection import project  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
SPH_FILES = (
    "gadget2_cosmo_z00.dat",
    "swift_MW_galaxy.hdf5",
    "swift_cosmo_zoom_small.hdf5",
    "pysph_dam_break_3d_00891.hdf5",
    "changa_shocktube.tipsy",
    "phantom_hydro32_00020",
)
SHEET_FILES = ("arepo_dm_L50n32_snap_004.hdf5", "arepo_dm_L50n32_snap_007.hdf5")
VORONOI_FILES = ("arepo_auriga_cosmo.hdf5", "arepo_noh3d_snap_004.hdf5", "arepo_sfbox_L8n32_z15.hdf5")
GRID_FILES = (
    "vis_male_128x256x256_uint8.raw",
    "tooth_103x94x161_uint8.raw",
    "headsq/quarter.nhdr",
    "colin27_t1_ch2.nii.gz",
)
VORONOI_RENDERERS = ("voronoi-nearest", "voronoi-linear", "sph-proxy")
GRID_FINE = 0.25  # the reference march's step, relative to the default step
PEERS = ("swiftsimio fast", "sarracen", "sarracen exact", "yt")
PEER_LIBS = ("swiftsimio", "sarracen", "yt")
NAN = float("nan")


def row(file, kind, renderer, metric, error, lo=NAN, hi=NAN, seconds=NAN, **peers) -> dict:
    return dict(
        file=file, kind=kind, renderer=renderer, metric=metric, error=float(error), min=float(lo), max=float(hi),
        seconds=float(seconds), peers={p: float(peers.get(p, NAN)) for p in PEERS},
    )  # fmt: skip


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


# ------------------------------------------------------------------------------------------------ SPH
def sph_frame(field):
    """(lo, side, periodic) of ``bench_sph``'s framing: the bounds' xy square, or the whole box if periodic."""
    if field.box is not None and field.periodic:  # the whole box, wrapped (swiftsimio's periodic = 1 frame)
        return np.zeros(3), float(field.box[0]), 1.0
    lo, hi = field.bounds
    return lo, float((hi - lo)[:2].max()), 0.0


def swiftsimio_fast(field, lo, side, box, size):
    from swiftsimio.visualisation.projection_backends import backends_parallel

    x = (field.positions[:, 0] - lo[0]) / side
    y = (field.positions[:, 1] - lo[1]) / side
    h = (field.support / side / 1.897367).astype(np.float32)  # bench_sph.GAMMA_WC2_2D
    img = backends_parallel["fast"](x, y, field.masses.astype(np.float32), h, size, box, box)
    return np.asarray(img, dtype=np.float64).T[::-1] / side**2  # [x, y] -> rows from the top


def sarracen_image(field, rho, lo, side, size, exact):
    import pandas as pd
    import sarracen

    p = field.positions
    df = pd.DataFrame({"x": p[:, 0], "y": p[:, 1], "z": p[:, 2]}).assign(h=field.support / 2.0, m=field.masses, rho=rho)
    sdf = sarracen.SarracenDataFrame(df, params={})
    lim = ((lo[0], lo[0] + side), (lo[1], lo[1] + side))
    img = sarracen.interpolate_3d_proj(
        sdf, "rho", x_pixels=size, y_pixels=size, xlim=lim[0], ylim=lim[1], exact=exact, normalize=False
    )
    return np.asarray(img, dtype=np.float64)[::-1]  # [y, x] with y up -> rows from the top


def yt_image(field, rho, lo, side, size):
    import yt

    yt.set_log_level(50)
    p = field.positions
    zlo, zhi = float(p[:, 2].min() - field.support.max()), float(p[:, 2].max() + field.support.max())
    pad = float(field.support.max())
    bbox = np.array([[lo[0] - pad, lo[0] + side + pad], [lo[1] - pad, lo[1] + side + pad], [zlo, zhi]])
    data = {
        "particle_position_x": p[:, 0].astype(np.float64),
        "particle_position_y": p[:, 1].astype(np.float64),
        "particle_position_z": p[:, 2].astype(np.float64),
        "particle_mass": field.masses.astype(np.float64),
        "smoothing_length": field.support.astype(np.float64),  # yt's cubic spline has support h
        "density": np.asarray(rho, dtype=np.float64),
    }
    ds = yt.load_particles(data, length_unit=1.0, mass_unit=1.0, bbox=bbox, periodicity=(False,) * 3)
    centre = [lo[0] + side / 2, lo[1] + side / 2, 0.5 * (zlo + zhi)]
    plot = yt.ProjectionPlot(ds, "z", ("io", "density"), center=centre, width=side, buff_size=(size, size))
    img = np.asarray(plot.frb[("io", "density")].d, dtype=np.float64)
    return img[::-1]  # rows from the bottom -> from the top


def peer(fn):
    """A peer's image, or None where it is not installed or fails (a peer's failure is a result, not a crash)."""
    try:
        return fn()
    except Exception as e:
        print(f"  (peer failed: {type(e).__name__}: {str(e).splitlines()[0][:100] if str(e) else ''})")
        return None


def sph_rows(path: Path, size: int, peers=PEER_LIBS, kernels=("wendland_c2", "cubic")) -> list[dict]:
    """Rows of ``quality`` and ``fast`` against ``exact``, with each kernel, and the named peers' errors."""
    from bench_sph import l1, top_camera

    field = fs.load(path)
    lo, side, box = sph_frame(field)
    cam = top_camera(lo, side)
    out = []
    for kernel in kernels:
        field.kernel = kernel
        ref = project(field, cam, size, size, "cpu", preset="exact")
        extra = {}
        if "swiftsimio" in peers and kernel == "wendland_c2":
            img = peer(lambda: swiftsimio_fast(field, lo, side, box, size))
            if img is not None:
                extra["swiftsimio fast"] = l1(img, ref)
        if kernel == "cubic" and {"sarracen", "yt"} & set(peers):
            rho = field.summed_densities("cpu")
            for name, fn in (
                ("sarracen", lambda r=rho: sarracen_image(field, r, lo, side, size, False)),
                ("sarracen exact", lambda r=rho: sarracen_image(field, r, lo, side, size, True)),
                ("yt", lambda r=rho: yt_image(field, r, lo, side, size)),
            ):
                if name.split()[0] not in peers:
                    continue
                img = peer(fn)
                if img is not None:
                    extra[name] = l1(img, ref)
        for preset in ("quality", "fast"):
            img, t = timed(lambda p=preset: project(field, cam, size, size, "cpu", preset=p))
            r = row(path.name, "sph", f"projection {preset} ({kernel})", "L1 vs exact", l1(img, ref), img.min(),
                    img.max(), t, **extra)  # fmt: skip
            out.append(r)
    return out


# ---------------------------------------------------------------------------------------------- scenes
def rendered(field, scene, renderer=None, **settings):
    """``fs.render`` of ``scene`` with renderer options and settings validated as flat render settings."""
    r = {**scene.render.model_dump(), **settings}
    if renderer is not None:
        r["renderer"] = renderers.get(renderer).options()
    scene = scene.model_copy(update=dict(render=fs.RenderSettings(**r)))
    return fs.render(scene, field=field, device="cpu")


def image_row(file, kind, name, result, ref, ref_name) -> dict:
    err = fs.compare(result.rgb8(), ref.rgb8())["rmse_255"]
    return row(file, kind, name, f"RMSE 0-255 vs {ref_name}", err, seconds=result.seconds)


def sheet_rows(path: Path, size: int) -> list[dict]:
    field = convert(fs.load(str(path), part="dm"), ("sheet",))
    scene = fs.Scene(render=fs.RenderSettings(width=size, height=size))
    ref = rendered(field, scene, "psea-exact")
    scene = scene.model_copy(update=dict(transfer=ref.scene.transfer))  # one colour scale for both
    return [image_row(path.name, "sheet", "psea dvr", rendered(field, scene, "psea"), ref, "psea-exact")]


def voronoi_rows(path: Path, size: int, modes=("dvr", "projection"), names=VORONOI_RENDERERS) -> list[dict]:
    cells = fs.load(str(path))
    out = []
    for mode in modes:
        scene = fs.Scene(render=fs.RenderSettings(mode=mode, width=size, height=size))
        ref = rendered(cells, scene, "voronoi-walk")
        scene = scene.model_copy(update=dict(transfer=ref.scene.transfer))
        for name in names:
            out.append(
                image_row(path.name, "voronoi", f"{name} {mode}", rendered(cells, scene, name), ref, "voronoi-walk")
            )
    return out


def grid_scene(field, size: int) -> fs.Scene:
    """``bench_grid``'s view: orthographic along −x, z down, framing the y–z extent."""
    lo, hi = field.bounds
    height = 1.02 * float(max(hi[1:] - lo[1:]))
    cam = fs.Camera(projection="ortho", up="-z", azimuth=90, elevation=0, ortho_height=height)
    return fs.Scene(camera=cam, render=fs.RenderSettings(width=size, height=size))


def yt_grid(field, tf, size, height):
    import bench_grid

    bench_grid.SUB_SAMPLES = 5
    _, _, img = bench_grid.time_yt(field, tf, size, height, 1)
    return np.clip(np.rint(img[..., :3] * 255), 0, 255).astype(np.uint8)


def grid_rows(path: Path, size: int, peers: bool = True) -> list[dict]:
    field = fs.load(str(path))
    scene = grid_scene(field, size)
    ref = rendered(field, scene, skip_empty=False, step=field.default_step() * GRID_FINE)
    scene = scene.model_copy(update=dict(transfer=ref.scene.transfer))
    res = rendered(field, scene)
    name = str(path.relative_to(path.parents[1])) if path.parent.name == "headsq" else path.name
    extra = {}
    if peers:
        img = peer(lambda: yt_grid(field, ref.scene.transfer, size, scene.camera.ortho_height))
        if img is not None:
            extra["yt"] = fs.compare(img, ref.rgb8())["rmse_255"]
    err = fs.compare(res.rgb8(), ref.rgb8())["rmse_255"]
    metric = f"RMSE 0-255 vs no-skip-empty, step x{GRID_FINE}"
    return [row(name, "grid", "grid_march dvr", metric, err, seconds=res.seconds, **extra)]


# ---------------------------------------------------------------------------------------------- output
def fmt(v) -> str:
    if isinstance(v, str):
        return v
    return "—" if v != v else f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"


COLUMNS = [("file", 30), ("kind", 7), ("renderer (defaults)", 34), ("metric", 42), ("error", 8), ("min", 9),
           ("max", 9)] + [(p, len(p) + 1) for p in PEERS]  # fmt: skip


def cells(r) -> list[str]:
    return [r["file"], r["kind"], r["renderer"], r["metric"]] + [
        fmt(r[k]) for k in ("error", "min", "max")
    ] + [fmt(r["peers"][p]) for p in PEERS]  # fmt: skip


def table(rows) -> None:
    print("  ".join(f"{h:>{w}}" if i > 3 else f"{h:<{w}}" for i, (h, w) in enumerate(COLUMNS)))
    for r in rows:
        pairs = enumerate(zip(cells(r), COLUMNS, strict=True))
        print("  ".join(f"{c:>{w}}" if i > 3 else f"{c:<{w}}" for i, (c, (_, w)) in pairs))


def short(v) -> str:
    """A README figure: two significant digits below 0.01, three above."""
    return "—" if v is None or v != v else f"{v:.2g}" if v < 0.01 else f"{v:.3g}"


def markdown(rows) -> None:
    """The README's fidelity tables: SPH files with their peers, Voronoi files by reconstruction, then the
    sheets and grids."""
    by = {}
    for r in rows:
        by.setdefault((r["file"], r["kind"]), {})[r["renderer"]] = r
    sph = [k for k in by if k[1] == "sph"]
    if sph:
        heads = ["SPH file", "`quality` / `fast` (Wendland C2)", "swiftsimio `fast`", "`quality` / `fast` (cubic)"]
        heads += ["sarracen", "sarracen `exact`", "yt", "smallest pixel"]
        print("| " + " | ".join(heads) + " |\n|" + "---|" * len(heads))
        for k in sph:
            d = by[k]
            qw, fw = d["projection quality (wendland_c2)"], d["projection fast (wendland_c2)"]
            qc, fc = d.get("projection quality (cubic)"), d.get("projection fast (cubic)")
            swift = qw["peers"]["swiftsimio fast"]
            ratio = f" ({max(qw['error'], fw['error']) / swift:.2f}×)" if swift == swift else ""
            cubic = f"{short(qc['error'])} / {short(fc['error'])}" if qc else "—"
            peers = [short(qc["peers"][p]) if qc else "—" for p in ("sarracen", "sarracen exact", "yt")]
            smallest = min(r["min"] for r in d.values())
            print(
                f"| `{k[0]}` | {short(qw['error'])} / {short(fw['error'])} | {short(swift)}{ratio} | {cubic} | ", end=""
            )
            print(" | ".join(peers) + f" | {smallest:.3g} |")
    voronoi = [k for k in by if k[1] == "voronoi"]
    if voronoi:
        names = [f"{n} {m}" for m in ("dvr", "projection") for n in VORONOI_RENDERERS]
        print("\n| Voronoi file | " + " | ".join(names) + " |\n|---" + "|---" * len(names) + "|")
        for k in voronoi:
            print(f"| `{k[0]}` | " + " | ".join(short(by[k][n]["error"]) if n in by[k] else "—" for n in names) + " |")
    others = [k for k in by if k[1] in ("sheet", "grid")]
    if others:
        print("\n| file | renderer at its defaults | reference | RMSE (0–255) | yt |\n|---|---|---|---|---|")
        for k in others:
            for name, r in by[k].items():
                reference = r["metric"].replace("RMSE 0-255 vs ", "")
                print(f"| `{k[0]}` | {name} | {reference} | {short(r['error'])} | {short(r['peers'].get('yt'))} |")


SECTIONS = {
    "sph": lambda d, a: [
        r for f in SPH_FILES for r in sph_rows(d / "sph" / f, a.size, () if a.no_peers else PEER_LIBS)
    ],
    "sheet": lambda d, a: [r for f in SHEET_FILES for r in sheet_rows(d / "darkmatter" / f, a.size)],
    "voronoi": lambda d, a: [r for f in VORONOI_FILES for r in voronoi_rows(d / "voronoi" / f, a.size)],
    "grid": lambda d, a: [r for f in GRID_FILES for r in grid_rows(d / "grid" / f, a.size, not a.no_peers)],
}


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--data", type=Path, default=DATA, help="the shared data folder (default ../shared/data)")
    ap.add_argument("--only", default="sph,sheet,voronoi,grid", help="comma-separated: sph, sheet, voronoi, grid")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    ap.add_argument("--markdown", action="store_true", help="also print the table as Markdown")
    ap.add_argument("--no-peers", action="store_true", help="skip swiftsimio, sarracen and yt")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = []
    for name in a.only.split(","):
        section = SECTIONS[name.strip()](a.data, a)
        rows += section
    print(
        f"\nfidelity at the defaults, {a.size}² pixels, CPU ({os.cpu_count()} cores), {time.perf_counter() - t0:.0f} s"
    )
    table(rows)
    if a.markdown:
        print()
        markdown(rows)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    main()

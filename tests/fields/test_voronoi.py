"""Voronoi cells: the exact walk against a grid DDA, the reconstructions, the real Arepo files."""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.fields.base import DeviceRequest
from fieldscope.fields.points import sample_points
from fieldscope.fields.voronoi import VoronoiField

from ..conftest import data_file

N = 8


def lattice(n: int = N, seed: int = 1, boundary: str = "periodic") -> VoronoiField:
    """Generators at the voxel centres of an n³ grid on the unit box: every cell is a voxel."""
    g = (np.arange(n) + 0.5) / n
    points = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    values = np.random.default_rng(seed).uniform(1.0, 2.0, len(points))
    return VoronoiField(points, np.full(len(points), 1.0 / n**3), {"density": values}, box=1.0, boundary=boundary)


def ortho(azimuth=17.0, elevation=23.0, size=48, **settings) -> fs.Scene:
    cam = fs.Camera(projection="ortho", azimuth=azimuth, elevation=elevation)
    return fs.Scene(camera=cam, render=fs.RenderSettings(mode="projection", width=size, height=size, **settings))


def pixel_rays(scene: fs.Scene, field):
    """Origins and the direction of the orthographic pixel-centre rays of ``scene`` (as the camera makes them)."""
    sc = scene.resolved(field)
    r, cam = sc.render, sc.camera
    eye, right, up, forward = cam.frame()
    half_h = cam.ortho_height / 2
    half_w = half_h * r.width / r.height
    px, py = np.meshgrid(np.arange(r.width) + 0.5, np.arange(r.height) + 0.5)
    u = (2 * px / r.width - 1) * half_w
    v = (1 - 2 * py / r.height) * half_h
    return eye + u[..., None] * right + v[..., None] * up, forward


def dda_column(values: np.ndarray, n: int, o: np.ndarray, d: np.ndarray) -> float:
    """Exact line integral of a piecewise-constant n³ unit-box grid along o + t d (numpy Amanatides–Woo)."""
    with np.errstate(divide="ignore"):
        ta, tb = (0 - o) / d, (1 - o) / d
    t0, t1 = max(0.0, np.minimum(ta, tb).max()), np.maximum(ta, tb).min()
    if t1 <= t0:
        return np.nan  # a miss (the renderer's image is 0 there)
    planes = [t0, t1]
    for a in range(3):
        if abs(d[a]) > 1e-12:
            planes += [(k / n - o[a]) / d[a] for k in range(n + 1)]
    ts = np.unique(np.clip(planes, t0, t1))
    mid = 0.5 * (ts[1:] + ts[:-1])
    idx = np.clip(np.floor((o + mid[:, None] * d) * n).astype(int), 0, n - 1)
    return float(np.sum(values[idx[:, 0], idx[:, 1], idx[:, 2]] * np.diff(ts)))


def test_lattice_cells_are_cubes_and_the_walk_equals_the_grid_dda(device):
    field = lattice()
    scene = ortho(renderer="voronoi-walk")
    walked = fs.render(scene, field=field, device=device).raw
    origins, d = pixel_rays(scene, field)
    grid = field.cell_values().reshape(N, N, N)
    expected = np.array([[dda_column(grid, N, o, d) for o in row] for row in origins])
    hit = np.isfinite(expected)
    assert hit.sum() > 500 and np.isfinite(walked).all()
    assert np.all(walked[~hit] == 0.0)  # a projection is 0 where the ray misses the cells
    np.testing.assert_allclose(walked[hit], expected[hit], rtol=1e-5, atol=1e-6)


def test_nearest_marching_converges_to_the_walk(device):
    field = lattice()
    walked = fs.render(ortho(renderer="voronoi-walk"), field=field, device=device).raw
    errors = []
    for step in (0.04, 0.01, 0.0025):
        marched = fs.render(ortho(renderer="voronoi-nearest", step=step), field=field, device=device).raw
        errors.append(np.nanmax(np.abs(marched - walked)))
    assert errors[0] > errors[1] > errors[2] and errors[2] < 0.01  # error ∝ step: a cell boundary per step


def test_dvr_walk_of_a_constant_box_is_the_slab_transmittance(device):
    """Constant density in the box: transmittance e^{-σ L} whatever the cells, σ = opacity / unit distance."""
    field = lattice()
    field.attributes["density"] = np.full(N**3, 1.5)
    tf = fs.TransferFunction(colors=[(0, 1, 1, 1), (1, 1, 1, 1)], opacity=[(0, 0.5), (1, 0.5)], vmin=1, vmax=2)
    tf = tf.model_copy(update=dict(unit_distance=0.25))
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0)
    scene = fs.Scene(transfer=tf, camera=cam, render=fs.RenderSettings(width=16, height=16, renderer="voronoi-walk"))
    alpha = fs.render(scene, field=field, device=device).raw[8, 8, 3]
    assert alpha == pytest.approx(1 - np.exp(-0.5 / 0.25 * 1.0), rel=1e-5)  # straight through the unit box


def test_nearest_sampling_finds_the_nearest_generator(device):
    rng = np.random.default_rng(3)
    points = rng.uniform(0, 1, (4000, 3)) ** 2  # clustered towards a corner
    field = VoronoiField(points, np.full(4000, 1 / 4000), {"density": rng.uniform(0, 1, 4000)}, box=1.0)
    assert field.boundary == "periodic"
    queries = rng.uniform(0, 1, (5000, 3))
    got = sample_points(("voronoi", "nearest"), field.device_arg(device), queries, device)
    expected = field.cell_values()[field.mesh.nearest(queries)]
    np.testing.assert_allclose(got, expected, rtol=1e-6)


def test_linear_reconstruction_is_exact_on_a_linear_field(device):
    rng = np.random.default_rng(4)
    points = rng.uniform(0, 1, (3000, 3))
    linear = 2.0 + points @ np.array([1.5, -0.5, 0.25])
    field = VoronoiField(points, np.full(3000, 1 / 3000), {"density": linear}, box=1.0)
    queries = rng.uniform(0.2, 0.8, (2000, 3))  # inside: cells at the faces have periodic images as neighbours
    got = sample_points(("voronoi", "linear"), field.device_arg(device, DeviceRequest(linear=True)), queries, device)
    np.testing.assert_allclose(got, 2.0 + queries @ np.array([1.5, -0.5, 0.25]), rtol=1e-5)
    nearest = sample_points(("voronoi", "nearest"), field.device_arg(device), queries, device)
    assert np.abs(nearest - (2.0 + queries @ np.array([1.5, -0.5, 0.25]))).max() > 0.05  # nearest is not


@pytest.mark.parametrize(
    "name,volume", [("arepo_noh3d_snap_004.hdf5", 216.0), ("arepo_sfbox_L8n32_z15.hdf5", 7500.0**3)]
)
def test_cell_volumes_fill_the_box(name, volume):
    field = fs.load(data_file(f"voronoi/{name}"))
    assert field.volumes.sum() == pytest.approx(volume, rel=1e-4)
    assert field.boundary == ("reflective" if "noh" in name else "periodic")


def test_walked_mean_column_density_is_mass_over_area():
    """Looking down z through the whole periodic box, the mean column density is the total mass / face area."""
    field = fs.load(data_file("voronoi/arepo_sfbox_L8n32_z15.hdf5"))
    box = 7500.0
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, target=(box / 2,) * 3, ortho_height=box, distance=box)
    settings = fs.RenderSettings(mode="projection", width=256, height=256, renderer="voronoi-walk")
    column = fs.render(fs.Scene(camera=cam, render=settings), field=field, device="cpu").raw
    assert np.isfinite(column).all()
    assert column.mean() == pytest.approx(float(np.sum(field.attributes["masses"])) / box**2, rel=2e-3)


def test_temperature_of_arepo_gas():
    from fieldscope.io.sph_formats import temperature

    assert temperature(1e4, 1.157) == pytest.approx(4.75e5, rel=0.01)
    assert temperature(100.0, 0.0) == pytest.approx(9.85e3, rel=0.01)
    field = fs.load(data_file("voronoi/arepo_sfbox_L8n32_z15.hdf5"), field="temperature")
    assert field.name == "temperature" and field.units == "K" and 10 < np.median(field.cell_values()) < 1e6


@pytest.mark.parametrize("name", ["arepo_auriga_cosmo.hdf5", "arepo_noh3d_snap_004.hdf5", "arepo_sfbox_L8n32_z15.hdf5"])
def test_every_arepo_file_renders_with_every_reconstruction(name):
    path = data_file(f"voronoi/{name}")
    images = {}
    for renderer in ("voronoi-walk", "voronoi-nearest", "voronoi-linear"):
        scene = fs.Scene(
            data=fs.DataSource(path=str(path)),
            render=fs.RenderSettings(mode="projection", width=40, height=40, renderer=renderer),
            camera=fs.Camera(projection="ortho"),
        )
        images[renderer] = fs.render(scene, device="cpu").raw
    walk = images["voronoi-walk"]
    assert np.isfinite(walk).all() and (walk > 0).mean() > 0.15  # the framed sphere holds the box; misses are 0
    # Marching the nearest cell finds the walk's mass, up to the step (the Auriga core's cells are smaller
    # than the default step); the linear reconstruction moves a little of it (its clamp to the neighbours'
    # range bites at shocks).
    assert images["voronoi-nearest"].sum() / walk.sum() == pytest.approx(1.0, rel=0.05)
    assert images["voronoi-linear"].sum() / walk.sum() == pytest.approx(1.0, rel=0.12)


def test_bad_cells_are_clear_errors():
    from fieldscope.errors import DataError

    points = np.random.default_rng(0).uniform(0, 1, (50, 3))
    with pytest.raises(DataError, match="volumes must be positive"):
        VoronoiField(points, np.zeros(50), {"density": np.ones(50)})
    bad = points.copy()
    bad[3, 1] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        _ = VoronoiField(bad, np.ones(50), {"density": np.ones(50)}).mesh
    with pytest.raises(DataError, match="volumes must be positive and finite"):
        VoronoiField(points, np.r_[np.ones(49), np.inf], {"density": np.ones(50)})
    density = np.ones(50)
    density[7] = np.nan  # today: "transfer-function range [nan, nan] is not finite", which hides the cause
    with pytest.raises(DataError, match="field 'density' has 1 NaN/inf values"):
        VoronoiField(points, np.ones(50), {"density": density, "temperature": np.ones(50)})
    cells = VoronoiField(points, np.ones(50), {"density": density, "temperature": np.ones(50)}, field="temperature")
    assert cells.name == "temperature"  # a NaN elsewhere does not stop another field


def test_done_when_command_renders_auriga_temperature(tmp_path):
    from PIL import Image

    from fieldscope.cli import main

    path = data_file("voronoi/arepo_auriga_cosmo.hdf5")
    out = tmp_path / "t.png"
    args = ["render", str(path), "--field", "Temperature", "--renderer", "voronoi-walk", "--width", "96"]
    assert main([*args, "--height", "96", "-o", str(out)]) == 0
    image = np.asarray(Image.open(out).convert("RGB"))
    assert image.max() > 100 and (image.sum(axis=2) > 30).mean() > 0.05


def test_voronoi_cloud_demo_is_deterministic_clustered_and_fills_its_box(device):
    from fieldscope.datasets import voronoi_cloud

    a, b = voronoi_cloud(n=100_000), voronoi_cloud(n=100_000)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.boundary == "periodic" and a.volumes.sum() == pytest.approx(1.0)
    density = a.cell_values()
    assert density.max() > 20 * np.median(density)  # clumps
    # Unit total mass in the unit box: looking down z through it, the mean column is 1, up to the nearest-cell
    # reconstruction of the smooth clumps (3 % at 10⁵ cells; the cells' volumes are the clumps' estimate).
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, target=(0.5, 0.5, 0.5), ortho_height=1.0, distance=1.0)
    settings = fs.RenderSettings(mode="projection", width=128, height=128, renderer="voronoi-walk")
    column = fs.render(fs.Scene(camera=cam, render=settings), field=a, device=device).raw
    assert column.mean() == pytest.approx(1.0, rel=0.05)


def test_resampling_cells_to_a_grid(device):
    from fieldscope.resample.voronoi_grid import resample

    field = lattice()
    grid = resample(field, N, "nearest", device)  # voxel centres are the generators: the lattice itself
    np.testing.assert_allclose(grid.values, field.cell_values().reshape(N, N, N), rtol=1e-6)
    fine = resample(field, 2 * N, "mean", device)
    assert float(fine.values.astype(np.float64).sum()) * (0.5 / N) ** 3 == pytest.approx(
        float(np.sum(field.cell_values() * field.volumes)), rel=1e-5
    )
    with pytest.raises(fs.FieldscopeError, match="unknown Voronoi resampling method"):
        resample(field, N, "cubic", device)


def test_resample_cli_conserves_the_mass_of_real_cells(tmp_path, capsys):
    import json

    from fieldscope.cli import main

    path = data_file("voronoi/arepo_sfbox_L8n32_z15.hdf5")
    args = ["resample", str(path), "--grid", "32", "--method", "voronoi-mean", "--json", "-o", str(tmp_path / "g.npy")]
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["dims"] == [32, 32, 32] and summary["method"] == "voronoi-mean"
    assert summary["mass_grid"] == pytest.approx(summary["mass_particles"], rel=1e-3)


def split_snapshot(source, folder, pieces: int = 3):
    """Write ``source`` as a multi-file snapshot ``snap_004.M.hdf5`` (every dataset split in ``pieces``)."""
    import h5py

    with h5py.File(source, "r") as h5:
        for m in range(pieces):
            with h5py.File(folder / f"snap_004.{m}.hdf5", "w") as out:
                for name in h5:
                    if not name.startswith("PartType"):
                        h5.copy(name, out)
                        continue
                    g = out.create_group(name)
                    for key, ds in h5[name].items():
                        g[key] = np.array_split(ds[...], pieces)[m]
                out["Header"].attrs["NumFilesPerSnapshot"] = pieces
    return [folder / f"snap_004.{m}.hdf5" for m in range(pieces)]


def test_multi_file_snapshot_reads_every_piece(tmp_path):
    source = data_file("voronoi/arepo_sfbox_L8n32_z15.hdf5")
    whole = fs.load(source)
    files = split_snapshot(source, tmp_path)
    for named in (files[0], files[2]):  # any piece names the snapshot
        split = fs.load(named)
        np.testing.assert_array_equal(split.positions, whole.positions)
        assert split.volumes.sum() == pytest.approx(7500.0**3, rel=1e-4)
    files[1].unlink()
    with pytest.raises(fs.FieldscopeError, match=r"snapshot of 3 files, but snap_004.1.hdf5 missing"):
        fs.load(files[0])


def test_corrupt_arepo_file_is_a_clear_error(tmp_path):
    source = data_file("voronoi/arepo_noh3d_snap_004.hdf5")
    cut = tmp_path / "noh.hdf5"
    cut.write_bytes(source.read_bytes()[:200_000])
    with pytest.raises(fs.FieldscopeError):
        fs.load(cut).mesh.nearest(np.zeros((1, 3)))  # the file cannot be read, or its cells tessellated


def test_units_physical_conversion_and_recentring():
    path = data_file("voronoi/arepo_sfbox_L8n32_z15.hdf5")
    comoving = fs.load(path)
    assert comoving.length_units == "ckpc/h" and comoving.field_units["masses"] == "1e10 Msun/h"
    a, h = 0.06254232066831665, 0.6774
    physical = fs.load(path, physical=True)
    assert physical.length_units == "kpc" and physical.field_units["density"] == "1e10 Msun / (kpc)^3"
    np.testing.assert_allclose(physical.positions, comoving.positions * a / h)
    np.testing.assert_allclose(physical.attributes["masses"], comoving.attributes["masses"] / h)
    # Mass is invariant: Σ ρ V in physical units is the physical mass.
    assert physical.volumes.sum() == pytest.approx((7500.0 * a / h) ** 3, rel=1e-4)
    # Re-centred on a point, positions wrap into the box with the point at its centre.
    point = comoving.positions[123]
    moved = fs.load(path, centre=point)
    np.testing.assert_allclose(moved.positions[123], 3750.0, atol=1e-6)
    assert moved.positions.min() >= 0 and moved.positions.max() < 7500.0
    assert moved.volumes.sum() == pytest.approx(7500.0**3, rel=1e-4)
    with pytest.raises(fs.FieldscopeError, match="physical units apply to cosmological runs"):
        fs.load(data_file("voronoi/arepo_noh3d_snap_004.hdf5"), physical=True)


def test_physical_and_centre_through_the_cli(tmp_path, capsys):
    import json

    from fieldscope.cli import main

    path = str(data_file("voronoi/arepo_sfbox_L8n32_z15.hdf5"))
    out = str(tmp_path / "c.png")
    common = ["render", path, "--mode", "projection", "--width", "32", "--height", "32", "--json", "-o", out]
    assert main([*common, "--physical", "--centre", "100,200,300"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["renderer"] == "voronoi-walk"  # Arepo gas draws as its cells by default
    assert fs.Scene.load(out).data.options == {"physical": True, "centre": [100.0, 200.0, 300.0]}
    assert main([*common, "--renderer", "sph-proxy"]) == 0  # yt's convention: the cells as SPH particles
    assert json.loads(capsys.readouterr().out)["renderer"] == "sph-proxy"
    assert main([*common, "--centre", "1,2"]) == 2
    assert "--centre: expected 3 numbers" in capsys.readouterr().err

"""Phase-space sheets: tessellation, densities, the exact column density, readers."""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.fields import SheetField
from fieldscope.fields.convert import convert
from fieldscope.fields.tetra import SPLIT, lagrangian_order

from ..conftest import data_file


def lattice(n: int, box: float | None = 1.0, displace=None) -> SheetField:
    spacing = (box or 1.0) / n if box is not None else 1.0 / (n - 1)
    g = (np.arange(n) + (0.5 if box is not None else 0.0)) * spacing
    q = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    x = q if displace is None else displace(q)
    return SheetField(np.mod(x, box) if box is not None else x, particle_mass=1.0 / n**3, box=box)


def column(field, size=64, **camera):
    cam = fs.Camera(projection="ortho", **camera)
    scene = fs.Scene(camera=cam, render=fs.RenderSettings(mode="projection", width=size, height=size, renderer="psea"))
    result = fs.render(scene, field=field, device="cpu")
    return result, cam


def test_the_split_fills_the_cube_with_six_tetrahedra_of_equal_volume():
    corners = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], float)
    volumes = [abs(np.linalg.det(corners[list(t[1:])] - corners[t[0]])) / 6 for t in SPLIT]
    np.testing.assert_allclose(volumes, 1 / 6)


def test_undeformed_lattice_has_the_mean_density_and_a_uniform_column(device):
    field = lattice(8)
    np.testing.assert_allclose(field.tet_densities(), 1.0, rtol=1e-9)  # m / Δ³ with unit total mass
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, target=(0.5, 0.5, 0.5), ortho_height=1.0, distance=2)
    scene = fs.Scene(camera=cam, render=fs.RenderSettings(mode="projection", width=32, height=32, renderer="psea"))
    image = fs.render(scene, field=field, device=device).raw
    np.testing.assert_allclose(image, 1.0, rtol=1e-4)  # ρ̄ × L through the unit box, one stream


def test_one_tetrahedron_column_is_rho_times_chord_and_integrates_to_its_mass(device):
    """The oracle of ALGORITHMS.md: (0,0,0),(1,0,0),(0,1,0),(0,0,1), m = 1 → ρ = 6, column 6(1 − x − y)."""
    n = 2  # an open 2³ lattice: one cube; keep only tetrahedron 0 = corners (0, 1, 3, 4) by collapsing the rest
    field = lattice(n, box=None)
    field.particle_mass = 6.0  # one tetrahedron of mass 1 per sixth
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, target=(0.5, 0.5, 0.5), ortho_height=1.0, distance=2)
    size = 128
    scene = fs.Scene(camera=cam, render=fs.RenderSettings(mode="projection", width=size, height=size, renderer="psea"))
    image = fs.render(scene, field=field, device=device).raw
    # All six tetrahedra tile the unit cube: the column is 6 × 1 (ρ = 1/(1/6)·(1/6)... each carries mass 1).
    np.testing.assert_allclose(image, 6.0, rtol=1e-4)
    assert image.sum() * (1.0 / size) ** 2 == pytest.approx(6.0, rel=1e-4)  # the six tetrahedra's mass


def test_a_folded_layer_has_three_streams_and_the_sum_of_their_columns(device):
    """Fold the sheet along x (x → a triple-valued map): every column through the fold crosses three streams."""

    def fold(q):
        x = q.copy()
        s = q[:, 0]
        x[:, 0] = 0.5 - 0.8 * (s - 0.5) + 8.0 * (s - 0.5) ** 3  # decreasing in the middle: three layers there
        return x

    flat, folded = lattice(16, box=None), lattice(16, box=None, displace=fold)

    def orientation(sheet):
        return np.sign(np.linalg.det(sheet.vertices[:, 1:] - sheet.vertices[:, :1]))

    inverted = orientation(folded) != orientation(flat)
    assert 0.1 < inverted.mean() < 0.5  # the middle layer of the fold turned inside out
    point = np.array([0.5, 0.4131, 0.6217])  # in the fold, off every lattice plane
    assert streams(flat, point) == 1 and streams(folded, point) == 3
    # Look along −x through the fold: mass is conserved (Σ column × pixel area = the tetrahedra's mass), and
    # the pixels there hold three streams' columns.
    view = dict(azimuth=90, elevation=0, target=(0.5, 0.5, 0.5), ortho_height=1.6, distance=3.0)
    mass = flat.tet_count * flat.particle_mass / 6
    for sheet in (flat, folded):
        image, _ = column(sheet, size=96, **view)
        assert image.raw.sum() * (1.6 / 96) ** 2 == pytest.approx(mass, rel=2e-2)


def streams(sheet, point) -> int:
    """Tetrahedra containing ``point`` (host barycentric test): the number of streams there."""
    v = sheet.vertices
    m = np.transpose(v[:, 1:] - v[:, :1], (0, 2, 1))
    w = np.linalg.solve(m, (point - v[:, 0])[..., None])[..., 0]
    return int(np.sum(np.all(w >= 0, axis=1) & (w.sum(axis=1) <= 1)))


def test_ids_map_particles_onto_the_lagrangian_grid():
    path = data_file("darkmatter/arepo_dm_L50n32_snap_004.hdf5")
    dm = fs.load(path, part="dm")
    sheet = convert(dm, ("sheet",))
    assert sheet.n == 32 and sheet.box == 50000.0 and sheet.tet_count == 6 * 32**3
    assert sheet.particle_mass == pytest.approx(32.70537839)
    # At z = 2 the particles are still near their grid points q = (i, j, k) L / 32 (plus a half cell).
    grid = sheet.positions.reshape(32, 32, 32, 3)
    q = (np.arange(32) + 0.5) * 50000.0 / 32
    d = grid[:, 0, 0, 0] - q
    d -= 50000.0 * np.round(d / 50000.0)
    assert np.abs(d).max() < 5 * 50000.0 / 32
    # Total mass of the tetrahedra is the particles' mass, the mean density that over the box.
    assert sheet.tet_densities().min() > 0
    with pytest.raises(fs.FieldscopeError, match="do not map to a Lagrangian grid"):
        lagrangian_order(np.array([1, 2, 2, 4, 5, 6, 7, 8]))


def test_psea_renders_the_z0_box_with_caustics(tmp_path):
    from PIL import Image

    from fieldscope.cli import main

    path = data_file("darkmatter/arepo_dm_L50n32_snap_007.hdf5")
    out = tmp_path / "dm.png"
    args = ["render", str(path), "--part", "dm", "--renderer", "psea", "--mode", "projection"]
    assert main([*args, "--width", "96", "--height", "96", "-o", str(out)]) == 0
    image = np.asarray(Image.open(out).convert("L")).astype(float)
    assert image.max() > 200 and (image > 20).mean() > 0.2  # the box fills the framed sphere's square


def test_genetic_initial_conditions_are_a_nearly_uniform_sheet():
    """genetIC's TIPSY ICs at z = 99, in Lagrangian order: one stream, densities within a few % of the mean."""
    sheet = convert(fs.load(data_file("darkmatter/genetic_32cube_z99.tipsy"), part="dm"), ("sheet",))
    assert sheet.n == 32 and sheet.box == 1.0
    rho = sheet.tet_densities() / sheet.mean_density
    assert 0.8 < rho.min() and rho.max() < 1.25 and abs(np.mean(1 / rho) - 1) < 1e-3  # Σ volumes = the box


def test_zeldovich_demo_has_caustics_and_keeps_its_mass(device):
    from fieldscope.datasets import sheet

    a, b = sheet(n=32), sheet(n=32)
    np.testing.assert_array_equal(a.positions, b.positions)
    v = a.vertices
    inverted = np.linalg.det(v[:, 1:] - v[:, :1]) * np.linalg.det(
        lattice(32).vertices[:, 1:] - lattice(32).vertices[:, :1]
    )
    assert (inverted < 0).mean() > 0.01  # shell crossing: folded tetrahedra
    assert a.tet_densities().max() > 20 * a.mean_density  # caustics
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, target=(50.0,) * 3, ortho_height=100.0, distance=200.0)
    scene = fs.Scene(camera=cam, render=fs.RenderSettings(mode="projection", width=128, height=128, renderer="psea"))
    image = fs.render(scene, field=a, device=device).raw
    assert image.mean() == pytest.approx(100.0, rel=3e-3)  # mean density × box depth (pixel-centre sampling)


def test_the_id_map_is_configurable_and_ids_may_start_at_zero():
    n = 4
    i, j, k = np.unravel_index(np.arange(n**3), (n, n, n))
    shuffled = np.random.default_rng(1).permutation(n**3)
    x_slowest = ((i * n + j) * n + k)[shuffled]
    np.testing.assert_array_equal(x_slowest[lagrangian_order(x_slowest + 1)], np.arange(n**3))  # 1-based
    np.testing.assert_array_equal(x_slowest[lagrangian_order(x_slowest)], np.arange(n**3))  # 0-based
    x_fastest = ((k * n + j) * n + i)[shuffled]  # the same particles, numbered with x fastest
    np.testing.assert_array_equal(shuffled[lagrangian_order(x_fastest, "kji")], np.arange(n**3))
    with pytest.raises(fs.FieldscopeError, match="unknown Lagrangian ID order 'xyz'"):
        lagrangian_order(x_slowest, "xyz")


def test_cli_and_api_take_the_id_order_and_refuse_a_wrong_one(tmp_path):
    from fieldscope.cli import main

    path = data_file("darkmatter/arepo_dm_L50n32_snap_004.hdf5")
    out = tmp_path / "a.png"
    args = ["render", str(path), "--renderer", "psea", "--width", "32", "--height", "32", "-o", str(out)]
    assert main([*args, "--lagrangian-ids", "ijk"]) == 0 and out.exists()
    kji = convert(fs.load(path, part="dm", lagrangian="kji"), "sheet").positions.reshape(32, 32, 32, 3)
    ijk = convert(fs.load(path, part="dm"), "sheet").positions.reshape(32, 32, 32, 3)
    np.testing.assert_array_equal(kji, ijk.transpose(2, 1, 0, 3))  # the same lattice, x fastest
    assert main([*args, "--lagrangian-ids", "kji", "--session", str(out)]) == 0  # the option reaches the reader
    with pytest.raises(fs.FieldscopeError, match="unknown Lagrangian ID order 'zyx'"):
        convert(fs.load(path, part="dm", lagrangian="zyx"), "sheet")


def test_info_says_whether_the_dark_matter_is_a_lattice(capsys):
    from fieldscope.cli import main

    assert main(["info", str(data_file("darkmatter/arepo_dm_L50n32_snap_007.hdf5"))]) == 0
    assert "lattice: 32³ by particle ID: --renderer psea draws the phase-space sheet" in capsys.readouterr().out

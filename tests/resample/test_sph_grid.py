"""SPH → grid: exact resampling conserves mass; point sampling converges to it; CLI round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.cli import main
from fieldscope.fields import SphField
from fieldscope.resample.sph_grid import resample

from ..conftest import data_file


def clump(n=400, seed=7):
    rng = np.random.default_rng(seed)
    pos = np.concatenate([rng.normal(0.5, 0.05, (n // 2, 3)), rng.uniform(0.1, 0.9, (n - n // 2, 3))])
    h = np.concatenate([rng.uniform(0.01, 0.05, n // 2), rng.uniform(0.08, 0.3, n - n // 2)])
    return SphField(pos, h, rng.uniform(0.5, 2.0, n), kernel="wendland_c2")


@pytest.mark.parametrize("n", [8, 24, 64])
def test_exact_resampling_conserves_mass(device, n):
    field = clump()
    grid = resample(field, n, "exact", device)
    mass = grid.values.astype(np.float64).sum() * grid.spacing[0] ** 3
    assert mass == pytest.approx(field.masses.sum(), rel=1e-6)
    assert grid.meta["resampled"] == "exact" and grid.name == "density"


def test_point_sampling_converges_to_the_mass(device):
    field = clump()
    errors = []
    for n in (12, 24, 48, 96):
        grid = resample(field, n, "point", device)
        errors.append(abs(grid.values.astype(np.float64).sum() * grid.spacing[0] ** 3 / field.masses.sum() - 1))
    assert errors[-1] < 1e-2 and errors == sorted(errors, reverse=True)  # 30 %, 11 %, 2.5 %, 0.8 %


def test_resampled_attribute_is_its_mass_weighted_mean(device):
    field = clump()
    field.attributes["temperature"] = np.full(len(field.positions), 42.0)
    field.select("temperature")
    grid = resample(field, 24, "exact", device)
    inside = grid.values > 0
    np.testing.assert_allclose(grid.values[inside], 42.0, rtol=1e-5)


def test_resample_cli_round_trip(tmp_path, capsys):
    src = data_file("sph/pysph_dam_break_3d_00891.hdf5")
    out = tmp_path / "dam.npy"
    assert main(["resample", str(src), "--grid", "40", "--json", "-o", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["mass_grid"] == pytest.approx(info["mass_particles"], rel=1e-6)
    grid = fs.load(out)  # the sidecar carries spacing, origin and the field's name
    assert grid.name == "density" and grid.spacing[0] == pytest.approx(info["spacing"][0])
    np.testing.assert_allclose(grid.origin, info["origin"])
    assert main(["render", str(out), "--width", "32", "--height", "32", "-o", str(tmp_path / "d.png")]) == 0
    assert main(["resample", str(data_file("grid/tooth_103x94x161_uint8.raw")), "--grid", "8", "-o", str(out)]) == 2
    assert "resampling needs particles" in capsys.readouterr().err


def test_large_particles_resample_to_their_voxel_averages(device):
    """A lone particle of 16 voxels is deposited two levels up the pyramid (4 cells per H) as B-spline
    coefficients: its mass is exact, no voxel is negative (Catmull–Rom took 35 % of them below zero), its
    profile within the error of 4 coefficients per H of the 3-D kernel (13 % at the peak, 5 % in L1;
    overlapping particles average it down)."""
    from fieldscope.sph import kernels as K

    f = SphField(np.array([[0.5, 0.5, 0.5]]), np.array([0.4]), np.array([3.0]), kernel="wendland_c2")
    grid = resample(f, 32, "exact", device)
    x, y, z = np.meshgrid(*(grid.origin[a] + (np.arange(32) + 0.5) * grid.spacing[a] for a in range(3)), indexing="ij")
    q = np.sqrt((x - 0.5) ** 2 + (y - 0.5) ** 2 + (z - 0.5) ** 2) / 0.4
    exact = 3.0 * K.w("wendland_c2", q) / 0.4**3
    assert grid.values.astype(np.float64).sum() * grid.spacing[0] ** 3 == pytest.approx(3.0, rel=1e-6)
    assert grid.values.min() >= 0.0
    assert np.abs(grid.values - exact).max() < 0.15 * exact.max()
    assert np.abs(grid.values - exact).sum() < 0.06 * exact.sum()


def test_a_particle_far_outside_the_rest_is_refused_with_the_voxels_it_would_take():
    """Today's answer was a grid of zeros (each voxel's m / V underflows float32): refused instead, counted."""
    from fieldscope.errors import InvalidParameterError

    rng = np.random.default_rng(5)
    pos = np.concatenate([rng.normal(0.5, 0.05, (200, 3)), [[1e12, 1e12, 1e12]]])
    field = SphField(pos, np.full(201, 0.03), np.ones(201), kernel="wendland_c2")
    with pytest.raises(InvalidParameterError, match=r"^1 of 201 particles lie far outside the rest: .* 64 voxels "):
        resample(field, 64, "exact", "cpu")
    with pytest.raises(InvalidParameterError, match="would take .* voxels along its longest side"):
        fs.render(fs.Scene(render=fs.RenderSettings(renderer="resampled", width=8, height=8)), field=field)


def test_a_thin_slab_resamples_with_its_mass(device):
    """One voxel across one axis once read as an image's flat axis (an IndexError): now two, mass kept."""
    rng = np.random.default_rng(2)
    pos = np.c_[rng.uniform(0, 1, (3000, 2)), np.full(3000, 0.5)]
    field = SphField(pos, np.full(3000, 0.08), rng.uniform(0.5, 1.5, 3000), kernel="cubic")
    assert "smoothing" not in field.meta  # the file's supports, not recomputed
    extent = field.bounds[1] - field.bounds[0]
    n = int(extent[:2].max() / extent[2] / 2)  # the slab is half a voxel thick
    assert n >= 2
    grid = resample(field, n, "exact", device)
    assert grid.dims[2] == 2
    assert grid.values.astype(np.float64).sum() * grid.spacing[0] ** 3 == pytest.approx(field.masses.sum(), rel=1e-5)


def test_a_resampling_too_large_for_memory_is_refused_naming_the_bytes(monkeypatch, tmp_path, capsys):
    """The voxel pyramid and its scatter copies are counted before anything is allocated: one line naming
    the bytes, exit 2 from the CLI, and no output file."""
    from fieldscope.errors import ResourceError
    from fieldscope.render import memory

    rng = np.random.default_rng(0)
    field = SphField(rng.random((1000, 3)), np.full(1000, 0.05), np.full(1000, 1e-3))
    monkeypatch.setattr(memory, "available_bytes", lambda device: 64 << 20)
    with pytest.raises(
        ResourceError, match=r"resampling 1,000 particles to \d+x\d+x512 voxels needs [\d,]+ bytes = [\d.]+ GiB"
    ):
        resample(field, 512, device="cpu")
    out = tmp_path / "grid.npy"
    src = data_file("sph/pysph_dam_break_3d_00891.hdf5")
    assert main(["resample", str(src), "--grid", "512", "-o", str(out)]) == 2
    assert "needs" in capsys.readouterr().err and not out.exists()

"""The one device interface of every field kind (fields/base.py) and the conversions between kinds (convert.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import fieldscope as fs
from fieldscope import datasets
from fieldscope.errors import InvalidParameterError
from fieldscope.fields import SAMPLERS, DeviceRequest, GridField, SheetField, SphField, VoronoiField
from fieldscope.fields.convert import CONVERSIONS, convert, targets
from fieldscope.fields.points import sample_points
from fieldscope.io import describe

from ..conftest import data_file


def particles(n=400, seed=1):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 1.0, (n, 3))
    masses = rng.uniform(0.5, 1.5, n) / n
    rho = rng.uniform(0.8, 1.2, n)
    return SphField(pos, np.full(n, 0.2), masses, densities=rho, attributes={"temperature": rng.uniform(1, 2, n)})


def test_convert_gives_the_field_itself_or_its_first_conversion_built_once():
    field = particles()
    assert convert(field, ("sph", "voronoi")) is field
    cells = convert(field, ("grid", "voronoi"))  # no grid conversion: the first that exists
    assert isinstance(cells, VoronoiField) and convert(field, "voronoi") is cells
    np.testing.assert_allclose(cells.volumes, field.masses / field.densities, rtol=0, atol=0)
    assert cells.name == "density"
    field.select("temperature")  # the cells follow the particles' selected field, on the same mesh
    assert convert(field, ("voronoi",)) is cells and cells.name == "temperature"
    with pytest.raises(InvalidParameterError, match=r"a grid field cannot be drawn as sph or voronoi \(it converts"):
        convert(GridField(np.zeros((4, 4, 4))), ("sph", "voronoi"))


def test_cells_as_particles_take_yts_support_and_the_cells_masses():
    cells = datasets.voronoi_cloud(n=300)
    proxy = convert(cells, ("sph",))
    assert isinstance(proxy, SphField) and proxy.kernel == "cubic"
    np.testing.assert_allclose(proxy.support, 2.0 * (3.0 * cells.volumes / (4.0 * np.pi)) ** (1.0 / 3.0))
    np.testing.assert_array_equal(proxy.masses, cells.attributes["masses"])
    np.testing.assert_array_equal(proxy.densities, cells.cell_values("density"))
    assert proxy.periodic and np.array_equal(proxy.box, [1.0, 1.0, 1.0])  # the cells fill their periodic box


def test_every_kind_lists_what_it_converts_to():
    assert targets("sph") == ("voronoi", "sheet") and targets("voronoi") == ("sph",)
    assert targets("grid") == () and targets("sheet") == ()
    assert all(callable(c.build) for c in CONVERSIONS.values())


def test_every_kind_answers_device_arg_and_its_sampler_key_is_registered():
    field = particles()
    grid = GridField(np.arange(64, dtype=float).reshape(4, 4, 4))
    cells = datasets.voronoi_cloud(n=300)
    pts = np.array([[0.5, 0.5, 0.5], [0.25, 0.6, 0.4]])
    for f in (grid, field, cells):
        for request in (None, DeviceRequest(interpolation="nearest", shepard=True, linear=True)):
            key = f.sampler_key(request)
            assert key in SAMPLERS and isinstance(f.device_arg("cpu", request), SAMPLERS[key][0].cls)
    # Nearest grid sampling at a voxel centre is that voxel; Voronoi nearest is the nearest cell's value.
    nearest = DeviceRequest(interpolation="nearest")
    got = sample_points(grid.sampler_key(nearest), grid.device_arg("cpu", nearest), [[1.5, 2.5, 0.5]], "cpu")
    assert got[0] == grid.values[1, 2, 0]
    got = sample_points(cells.sampler_key(), cells.device_arg("cpu"), pts, "cpu")
    np.testing.assert_allclose(got, cells.cell_values()[cells.mesh.nearest(pts)], rtol=1e-6)
    sheet = datasets.sheet(n=8)
    assert isinstance(sheet, SheetField) and sheet.device_arg("cpu") is sheet.device_arg("cpu", DeviceRequest())
    with pytest.raises(dataclasses.FrozenInstanceError):
        DeviceRequest().shepard = True


def test_arepo_gas_is_read_as_voronoi_cells_whose_mesh_waits_for_first_use():
    path = data_file("voronoi/arepo_noh3d_snap_004.hdf5")
    cells = fs.load(path, field="internal_energy")
    assert isinstance(cells, VoronoiField) and cells.boundary == "reflective" and cells.name == "internal_energy"
    info = describe(path)  # what fieldscope info prints
    assert info["kind"] == "voronoi" and info["cells"] == 27000 and info["parts"] == {"gas": 27000}
    assert info["fields"]["density"]["range"][0] > 0 and info["bounds"] == [[0.0] * 3, [6.0] * 3]
    assert cells.describe()["boundary"] == "reflective"
    assert "mesh" not in cells.preparation  # neither loading nor describing tessellates (~12 s per 10⁶ cells)
    assert (
        convert(cells, "sph").kernel == "cubic" and convert(fs.load(path, kernel="quintic"), "sph").kernel == "quintic"
    )
    bounds = cells.bounds.copy()
    assert np.array_equal(bounds, np.stack([cells.mesh.lo, cells.mesh.hi]))  # the mesh's own domain

"""SPH readers on the real files of ../shared/data/sph, and clear errors for broken inputs."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

import fieldscope as fs
from fieldscope.errors import DataError, FieldNotFoundError, FieldscopeError
from fieldscope.sph.kernels import swift_support

from ..conftest import data_file


def test_swift_mw_galaxy_has_no_density():
    path = data_file("sph/swift_MW_galaxy.hdf5")
    gas = fs.load(path)
    assert (gas.kind, gas.part, len(gas.positions)) == ("sph", "gas", 391)
    assert gas.densities is None and gas.particle_values("density") is None  # computed by summation
    with h5py.File(path) as h5:
        h = h5["PartType0/SmoothingLength"][...]
        np.testing.assert_array_equal(gas.positions, h5["PartType0/Coordinates"][...])
    # These initial conditions carry placeholder h (0.05 kpc, no neighbour within): from the neighbours.
    assert np.all(h == h[0]) and "placeholder" in gas.meta["smoothing"]
    assert np.all(gas.support > 10 * swift_support("cubic") * h[0])
    assert gas.field_units["masses"] == "1e10 Msun" and gas.length_units == "kpc"
    assert gas.box is not None and gas.box[0] == pytest.approx(1500.32945615)
    stars = fs.load(path, part="stars")
    assert len(stars.positions) == 1875 and "birthtime" in stars.field_names()
    dm = fs.load(path, part="dm")  # no smoothing lengths: from the 48 nearest neighbours
    assert len(dm.positions) == 17969 and "none in the file" in dm.meta["smoothing"]
    info = fs.describe(path)
    assert info["parts"] == {"gas": 391, "dm": 17969, "stars": 1875}
    assert info["fields"]["density"]["derived"] == "SPH summation"


def test_swift_cosmo_zoom_fields_and_units():
    gas = fs.load(data_file("sph/swift_cosmo_zoom_small.hdf5"), field="Densities")
    assert len(gas.positions) == 416 and gas.name == "density"
    assert gas.units == "1e10 Msun / kpc^3"
    assert gas.particle_values().min() == pytest.approx(8.346394e-12, rel=1e-5)
    assert gas.attributes["metalmassfractions"].shape == (416, 10)
    assert fs.load(data_file("sph/swift_cosmo_zoom_small.hdf5"), field="InternalEnergies").name == "internal_energy"


def test_gadget2_binary_format1():
    gas = fs.load(data_file("sph/gadget2_cosmo_z00.dat"))
    assert len(gas.positions) == 9160 and gas.meta["format"] == "gadget-2 binary (format 1)"
    assert gas.masses[0] == pytest.approx(0.0010856521548703313)
    assert gas.densities.min() == pytest.approx(2.848356e-11, rel=1e-5)
    # Gadget: H = h, but this snapshot is a 1-in-~500 subsample of its run (IDs reach 5.3 M): the run's
    # smoothing lengths enclose a median of 1 particle here, so the support comes from the neighbours.
    assert gas.attributes["file_support"].max() == pytest.approx(945.992, rel=1e-5)
    assert "subsampled" in gas.meta["smoothing"] and np.median(gas.support) > 5 * np.median(
        gas.attributes["file_support"]
    )
    assert gas.box[0] == 1e5 and gas.meta["redshift"] == pytest.approx(0, abs=1e-12)
    assert gas.positions[0] == pytest.approx([-1294.4883, -2217.0977, -9655.496])


def test_gadget2_binary_format2_and_truncation(tmp_path):
    """Rewrite the real format-1 file as format 2 (named blocks) and read it back; truncate it."""
    raw = data_file("sph/gadget2_cosmo_z00.dat").read_bytes()
    names = [b"HEAD", b"POS ", b"VEL ", b"ID  ", b"U   ", b"RHO ", b"HSML", b"SFR "]
    out, off, i = bytearray(), 0, 0
    while off < len(raw):
        size = int.from_bytes(raw[off : off + 4], "little")
        label = names[i] + (size + 8).to_bytes(4, "little")
        out += (8).to_bytes(4, "little") + label + (8).to_bytes(4, "little") + raw[off : off + size + 8]
        off += size + 8
        i += 1
    (tmp_path / "snap2.dat").write_bytes(bytes(out))
    gas = fs.load(tmp_path / "snap2.dat")
    ref = fs.load(data_file("sph/gadget2_cosmo_z00.dat"))
    assert gas.meta["format"] == "gadget-2 binary (format 2)"
    np.testing.assert_array_equal(gas.positions, ref.positions)
    np.testing.assert_array_equal(gas.densities, ref.densities)
    assert "sfr" in gas.field_names()
    (tmp_path / "cut.dat").write_bytes(raw[:300000])
    with pytest.raises(DataError, match="truncated or corrupt"):
        fs.load(tmp_path / "cut.dat")


def test_pysph_dam_break_phases():
    path = data_file("sph/pysph_dam_break_3d_00891.hdf5")
    fluid = fs.load(path)
    assert (fluid.part, len(fluid.positions)) == ("fluid", 9360)
    assert fluid.support[0] == pytest.approx(2 * 0.052)  # PySPH h = 0.052, support 2h
    assert fluid.densities.mean() == pytest.approx(1000, rel=0.02)  # water
    everything = fs.load(path, part="all")
    assert np.bincount(everything.phase).tolist() == [15152, 9360, 160]
    assert everything.meta["phase_names"] == {0: "boundary", 1: "fluid", 2: "obstacle"}
    with pytest.raises(DataError, match="no particle array 'air'"):
        fs.load(path, part="air")


def test_tipsy_both_endiannesses(tmp_path):
    path = data_file("sph/changa_shocktube.tipsy")
    gas = fs.load(path)
    assert len(gas.positions) == 20000 and gas.meta["format"] == "tipsy (big-endian)"
    assert gas.field_units["temperature"] == "K"
    # Initial conditions: hsmooth is a placeholder (support 2 hsmooth holds no neighbour), so H is recomputed.
    assert gas.attributes["file_support"][0] == pytest.approx(2 * 2.7027e-3, rel=1e-4)
    assert "placeholders" in gas.meta["smoothing"]
    # The same particles written little-endian.
    raw = np.fromfile(path, dtype=">f4", offset=32)
    head = np.fromfile(path, dtype=np.dtype([("t", ">f8"), ("n", ">i4", 6)]), count=1)
    with open(tmp_path / "le.tipsy", "wb") as f:
        head.astype([("t", "<f8"), ("n", "<i4", 6)]).tofile(f)
        raw.astype("<f4").tofile(f)
    little = fs.load(tmp_path / "le.tipsy")
    assert little.meta["format"] == "tipsy (little-endian)"
    np.testing.assert_array_equal(little.positions, gas.positions)
    (tmp_path / "cut.tipsy").write_bytes(path.read_bytes()[:5000])
    with pytest.raises(DataError, match="truncated"):
        fs.load(tmp_path / "cut.tipsy")


def test_bad_particle_data_is_a_clear_error(tmp_path):
    def snapshot(name, **over):
        data = {
            "Coordinates": np.random.default_rng(0).random((10, 3)),
            "Masses": np.ones(10),
            "SmoothingLength": np.full(10, 0.1),
        }
        data.update(over)
        with h5py.File(tmp_path / name, "w") as h5:
            h5.create_group("Header").attrs["MassTable"] = np.zeros(6)
            for k, v in data.items():
                if v is not None:
                    h5.create_dataset(f"PartType0/{k}", data=v)
        return tmp_path / name

    nan = np.random.default_rng(0).random((10, 3))
    nan[3, 1] = np.nan
    cases = [
        (snapshot("nan.hdf5", Coordinates=nan), "PartType0/Coordinates: 1 NaN/inf values"),
        (
            snapshot("h0.hdf5", SmoothingLength=np.r_[np.zeros(2), np.full(8, 0.1)]),
            "PartType0/SmoothingLength .*: 2 particles with smoothing length <= 0",
        ),
        (snapshot("nomass.hdf5", Masses=None), "no Masses and MassTable gives none"),
    ]
    for path, message in cases:
        with pytest.raises(DataError, match=message):
            fs.load(path)
    with pytest.raises(FieldNotFoundError, match="no field 'pressure' for gas"):
        fs.load(snapshot("ok.hdf5"), field="pressure")
    with pytest.raises(FieldscopeError, match="unknown particle type 'bh'"):
        fs.load(snapshot("ok2.hdf5"), part="bh")


def test_temperature_is_derived_from_internal_energy():
    from fieldscope.io.sph_formats import temperature

    # The oracles of ALGORITHMS.md §3 (μ from the electron abundance, X_H = 0.76, γ = 5/3).
    assert temperature(1e4, 1.157) == pytest.approx(4.75e5, rel=2e-3)
    assert temperature(100.0, 0.0) == pytest.approx(9.85e3, rel=2e-3)
    arepo = fs.load(data_file("voronoi/arepo_sfbox_L8n32_z15.hdf5"), field="temperature")
    with h5py.File(data_file("voronoi/arepo_sfbox_L8n32_z15.hdf5")) as h5:
        u = h5["PartType0/InternalEnergy"][...]
        xe = h5["PartType0/ElectronAbundance"][...]
    np.testing.assert_allclose(arepo.particle_values(), temperature(u, xe), rtol=1e-6)
    assert arepo.units == "K" and "temperature" in fs.load(data_file("sph/gadget2_cosmo_z00.dat")).field_names()

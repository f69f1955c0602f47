"""SPH readers on the real files of ../shared/data/sph, and clear errors for broken inputs."""

from __future__ import annotations

import json
import re
import shutil
import struct

import h5py
import numpy as np
import pytest

import fieldscope as fs
from fieldscope.errors import DataError, FieldNotFoundError, FieldscopeError
from fieldscope.sph.kernels import swift_support

from ..conftest import data_file
from ._cli import refused_by_the_cli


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
    np.testing.assert_allclose(arepo.cell_values(), temperature(u, xe), rtol=1e-6)
    assert arepo.units == "K" and "temperature" in fs.load(data_file("sph/gadget2_cosmo_z00.dat")).field_names()


# ------------------------------------------------------------------ malformed files through the CLI (issue 14)
def galaxy(tmp_path, name, change):
    """The real SWIFT galaxy with ``change(PartType0)`` applied, written into ``tmp_path``."""
    path = tmp_path / name
    shutil.copyfile(data_file("sph/swift_MW_galaxy.hdf5"), path)
    with h5py.File(path, "r+") as h5:
        change(h5["PartType0"])
    return path


def replaced(name, values):
    def change(group):
        del group[name]
        group[name] = values

    return change


def assigned(name, index, value):
    def change(group):
        values = group[name][...]
        values[index] = value
        group[name][...] = values

    return change


@pytest.mark.parametrize(
    "change,words",
    [
        (lambda g: replaced("Masses", g["Masses"][:100])(g), ["PartType0/Masses", "100 values for 391 particles"]),
        (assigned("Coordinates", (5, 1), 3e38), ["PartType0/Coordinates", "3e+38", "overflow single precision"]),
        (replaced("Masses", np.array([b"1.0"] * 391)), ["PartType0/Masses", "strings", "not numbers"]),
        (assigned("Coordinates", (7, 2), np.nan), ["PartType0/Coordinates", "1 NaN/inf"]),
        (assigned("Masses", 3, np.inf), ["PartType0/Masses", "1 NaN/inf"]),
        (assigned("SmoothingLength", 9, np.nan), ["PartType0/SmoothingLength", "1 NaN/inf"]),
        (assigned("Masses", slice(0, 10), 0.0), ["PartType0/Masses", "10 particles with zero or negative mass"]),
        (assigned("Masses", 4, -2e-5), ["PartType0/Masses", "1 particle with zero or negative mass"]),
        (assigned("SmoothingLength", 0, 1e30), ["PartType0/SmoothingLength", "100 times the data's extent"]),
        (assigned("SmoothingLength", 0, 0.0), ["PartType0/SmoothingLength", "smoothing length <= 0"]),
        (assigned("SmoothingLength", 1, -0.05), ["PartType0/SmoothingLength", "smoothing length <= 0"]),
        (lambda g: replaced("SmoothingLength", g["SmoothingLength"][:50])(g), ["50 values for 391 particles"]),
        (lambda g: replaced("Coordinates", g["Coordinates"][:, 0])(g), ["PartType0/Coordinates", "shape (391,)"]),
    ],
    ids=[
        "masses-100-of-391",
        "coordinate-3e38",
        "masses-as-strings",
        "nan-position",
        "inf-mass",
        "nan-smoothing-length",
        "zero-masses",
        "negative-mass",
        "smoothing-length-1e30",
        "smoothing-length-0",
        "smoothing-length-negative",
        "smoothing-lengths-50-of-391",
        "1d-coordinates",
    ],
)
def test_malformed_particles_are_one_line_and_exit_2(tmp_path, capsys, change, words):
    refused_by_the_cli(tmp_path, capsys, galaxy(tmp_path, "galaxy.hdf5", change), *words)


def test_broken_header_attributes_are_one_line_errors(tmp_path):
    cases = [
        ("BoxSize", h5py.Empty("f8"), "attribute Header/BoxSize is empty"),
        ("BoxSize", b"big", "attribute Header/BoxSize holds strings, not numbers"),
        ("BoxSize", np.array([1.0, 2.0]), "Header/BoxSize has 2 values, expected 1 or 3"),
        ("BoxSize", np.array([np.nan] * 3), "attribute Header/BoxSize is not finite"),
        ("MassTable", np.zeros(0), "attribute Header/MassTable is empty"),
        ("Redshift", "z", "attribute Header/Redshift holds"),
    ]
    for i, (name, value, message) in enumerate(cases):
        path = tmp_path / f"dm{i}.hdf5"
        shutil.copyfile(data_file("darkmatter/arepo_dm_L50n32_snap_004.hdf5"), path)
        with h5py.File(path, "r+") as h5:
            h5["Header"].attrs[name] = value
        with pytest.raises(DataError, match=re.escape(message)):
            fs.load(path)
    # an isolated run writes BoxSize 0: no periodic box, not an error
    path = tmp_path / "isolated.hdf5"
    shutil.copyfile(data_file("darkmatter/arepo_dm_L50n32_snap_004.hdf5"), path)
    with h5py.File(path, "r+") as h5:
        h5["Header"].attrs["BoxSize"] = 0.0
    assert fs.load(path).box is None


def test_swift_units_and_physical_conversion_need_positive_numbers(tmp_path):
    path = tmp_path / "units.hdf5"
    shutil.copyfile(data_file("sph/swift_cosmo_zoom_small.hdf5"), path)
    with h5py.File(path, "r+") as h5:
        h5["Units"].attrs["Unit time in cgs (U_t)"] = np.array([0.0])
    with pytest.raises(DataError, match=re.escape("Units/Unit time in cgs (U_t) is 0, it must be positive")):
        fs.load(path)
    path = tmp_path / "hubble.hdf5"
    shutil.copyfile(data_file("voronoi/arepo_sfbox_L8n32_z15.hdf5"), path)
    with h5py.File(path, "r+") as h5:
        h5["Header"].attrs["Time"] = -1.0
    with pytest.raises(DataError, match="must be positive for physical units"):
        fs.load(path, physical=True)


def test_multi_file_snapshot_counts_are_checked(tmp_path):
    path = tmp_path / "snap_004.0.hdf5"
    shutil.copyfile(data_file("darkmatter/arepo_dm_L50n32_snap_004.hdf5"), path)
    for count, message in ((1e12, "is 1e+12, not a count of files"), (2.5, "is 2.5, not a count"), (3, "missing")):
        with h5py.File(path, "r+") as h5:
            h5["Header"].attrs["NumFilesPerSnapshot"] = count
        with pytest.raises(DataError, match=re.escape(message)):
            fs.load(path)


def test_arepo_cells_need_positive_densities(tmp_path):
    path = tmp_path / "cells.hdf5"
    shutil.copyfile(data_file("voronoi/arepo_auriga_cosmo.hdf5"), path)
    with h5py.File(path, "r+") as h5:
        rho = h5["PartType0/Density"][...]
        rho[:3] = 0.0
        h5["PartType0/Density"][...] = rho
    with pytest.raises(DataError, match=re.escape("PartType0/Density: 3 cells have a density that is not positive")):
        fs.load(path)


def test_pysph_properties_are_checked(tmp_path):
    path = tmp_path / "dam.hdf5"
    shutil.copyfile(data_file("sph/pysph_dam_break_3d_00891.hdf5"), path)
    with h5py.File(path, "r+") as h5:
        arrays = h5["particles/fluid/arrays"]
        h = arrays["h"][...]
        del arrays["h"]
        arrays["h"] = h.astype("S8")
    with pytest.raises(DataError, match=re.escape("particles/fluid/arrays/h holds strings")):
        fs.load(path)
    with h5py.File(path, "r+") as h5:
        del h5["particles/fluid/arrays/m"]
        h5.create_group("particles/fluid/arrays/m")  # a group where a property belongs
    with pytest.raises(DataError, match="particle array 'fluid' has no property 'm'"):
        fs.load(path)
    with h5py.File(path, "w") as h5:
        h5["particles"] = np.zeros(3)  # not a group: not a PySPH file, nor a grid
    with pytest.raises(DataError):
        fs.load(path)


def test_dark_matter_only_tipsy_opens_on_its_dark_matter(tmp_path, capsys):
    """genetIC initial conditions have no gas: ``info`` and ``render`` use the dark matter (``--help``)."""
    from fieldscope.cli import main

    path = data_file("darkmatter/genetic_32cube_z99.tipsy")
    assert main(["info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["part"], info["count"], info["parts"]) == ("dm", 32768, {"gas": 0, "dm": 32768, "stars": 0})
    out = tmp_path / "dm.png"
    assert (
        main(
            [
                "render",
                str(path),
                "-o",
                str(out),
                "--width",
                "48",
                "--height",
                "48",
                "--save-raw",
                str(tmp_path / "dm.npy"),
            ]
        )
        == 0
    )
    raw = np.load(tmp_path / "dm.npy")
    assert out.exists() and np.all(np.isfinite(raw)) and np.count_nonzero(raw) > raw.size // 4
    with pytest.raises(DataError, match="no gas particles"):
        fs.load(path, part="gas")


def test_gadget2_binary_headers_and_blocks_are_checked(tmp_path):
    raw = bytearray(data_file("sph/gadget2_cosmo_z00.dat").read_bytes())
    negative = bytearray(raw)
    negative[4:8] = struct.pack("<i", -5)  # gas count
    (tmp_path / "negative.dat").write_bytes(bytes(negative))
    with pytest.raises(DataError, match="corrupt Gadget-2 header"):
        fs.load(tmp_path / "negative.dat")
    more = bytearray(raw)
    more[8:12] = struct.pack("<i", 10281)  # one more dm particle than the blocks hold
    (tmp_path / "more.dat").write_bytes(bytes(more))
    with pytest.raises(DataError, match=re.escape("block POS has 246720 bytes for 20561 particles")):
        fs.load(tmp_path / "more.dat", part="dm")
    label = (8).to_bytes(4, "little") + b"HEAD" + (264).to_bytes(4, "little") + (8).to_bytes(4, "little")
    short = bytes(label) + bytes(raw[:-4])[:0] + (4).to_bytes(4, "little") + b"ABCD" + (4).to_bytes(4, "little")
    (tmp_path / "label.dat").write_bytes(short)
    with pytest.raises(DataError):
        fs.load(tmp_path / "label.dat")

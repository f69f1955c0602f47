"""The Phantom native dump reader: known answers on the real dump of ../shared/data/sph, synthetic dumps
(particle types, dust, sinks, precisions, byte orders, MPI domains) and one-line errors for broken files."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.cli import main
from fieldscope.errors import DataError, InvalidParameterError
from fieldscope.io.phantom_format import is_phantom

from ..conftest import data_file
from . import _phantom as ph
from ._cli import refused_by_the_cli

REAL = "sph/phantom_hydro32_00020"


def write(tmp_path, name: str, raw: bytes):
    path = tmp_path / name
    path.write_bytes(raw)
    return path


# ------------------------------------------------------------------ the real dump
def test_real_dump_known_answers():
    path = data_file(REAL)
    raw = path.read_bytes()
    gas = fs.load(path)
    n = 32768
    assert (gas.kind, gas.part, len(gas.positions), gas.kernel) == ("sph", "gas", n, "cubic")
    assert gas.meta["fileid"].startswith("FT:Phantom:2022.0.1: (hydro)")
    assert gas.meta["format"] == "phantom (little-endian, real*8)"
    assert (gas.meta["time"], gas.meta["hfact"]) == (0.05, 1.2)
    assert gas.meta["parts"]["gas"] == n and gas.meta["parts"]["sinks"] == 0
    # One particle mass, massoftype(1) = 2⁻¹⁵ = 1/32768, exactly; the total is 1.
    assert np.all(gas.masses == 3.0517578125e-05) and 3.0517578125e-05 == 1 / n
    assert gas.masses.sum() == pytest.approx(1.0, rel=1e-12)
    # Positions as stored (float64), in the unit box, which is the periodic box of the header.
    x = ph.array_after_tag(raw, "x", "<f8")
    np.testing.assert_array_equal(gas.positions[:, 0], x)
    assert gas.positions.min() >= 0 and gas.positions.max() <= 1
    assert gas.periodic and gas.box.tolist() == [1.0, 1.0, 1.0]
    # h is real*4; the support is Phantom's 2h, the density m (hfact/h)³ exactly (float64 arithmetic).
    h = ph.array_after_tag(raw, "h", "<f4").astype(np.float64)
    np.testing.assert_array_equal(gas.support, 2.0 * h)
    np.testing.assert_array_equal(gas.densities, (1 / n) * (1.2 / h) ** 3)
    assert gas.meta["support_convention"] == "Phantom: H = 2 h (cubic)"
    quintic = fs.load(path, kernel="quintic")  # Phantom's M6 reaches 3h (its radkern), the density is the same
    np.testing.assert_array_equal(quintic.support, 3.0 * h)
    np.testing.assert_array_equal(quintic.densities, gas.densities)
    # Mean over particles (mass-weighted, one mass) of this turbulent box at t = 0.05: 2.19987, with the
    # densest particle at 12.93; the volume average is M / V = 1 = rhozero (the projection test below).
    # Both are sums of the file's values, so the tolerance is float64 rounding's.
    assert gas.densities.mean() == pytest.approx(2.1998715058, rel=1e-9)
    assert gas.densities.max() == pytest.approx(12.9347295101, rel=1e-9)
    # Units: the header's real*8 udist, umass, utime (cgs).
    assert gas.meta["units_cgs"] == {
        "udist": 9.258e18,
        "umass": 7.935084015119999e36,
        "utime": 4.629e14,
        "umagfd": 7.08981540363358e-06,
    }
    assert gas.length_units == "code units (udist = 9.258e+18 cm)"
    assert gas.field_units["masses"] == "code units (umass = 7.93508e+36 g)"
    assert gas.field_units["vx"] == "code units (udist/utime = 20000 cm/s)"
    # Every other array is a field under its own name.
    for name in ("vx", "vy", "vz", "velocities", "alpha", "divv", "curlvx", "curlvy", "curlvz", "dt", "iorig"):
        assert name in gas.field_names(), name
    np.testing.assert_array_equal(gas.attributes["alpha"], ph.array_after_tag(raw, "alpha", "<f4"))
    assert fs.load(path, field="rho").name == "density" and fs.load(path, field="vx").units.endswith("cm/s)")


def test_real_dump_info_says_how_density_is_derived(capsys):
    path = data_file(REAL)
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "count: 32768" in text and "hfact: 1.2" in text and "time: 0.05" in text
    assert re.search(r"density: .*'derived': 'ρ = m \(hfact/h\)³ \(Phantom\)", text), text
    assert "length_units: code units (udist = 9.258e+18 cm)" in text
    assert main(["info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["fields"]["density"]["derived"].startswith("ρ = m (hfact/h)³ (Phantom)")
    assert info["fields"]["density"]["units"] == "code units (umass/udist³ = 1e-20 g/cm³)"


def test_real_dump_projection_integrates_to_its_mass(tmp_path, capsys):
    """Column density over the periodic box face, by the CLI: Σ pixels × pixel area = M = 1, and its mean,
    the box-averaged density, is rhozero = 1. The projection deposits each particle (and its periodic
    images) exactly, to float32 rounding of the column (~1e-6): 1e-4 leaves room for the pixel sums."""
    path = data_file(REAL)
    raw = tmp_path / "p.npy"
    args = ["render", str(path), "--mode", "projection", "--width", "96", "--height", "96", "--json"]
    assert main([*args, "--save-raw", str(raw), "-o", str(tmp_path / "p.png")]) == 0
    x0, x1, y0, y1 = json.loads(capsys.readouterr().out)["extent"]
    assert (x0, x1, y0, y1) == (0.0, 1.0, 0.0, 1.0)
    image = np.load(raw).astype(np.float64)
    assert image.sum() * (x1 - x0) * (y1 - y0) / image.size == pytest.approx(1.0, rel=1e-4)
    assert image.min() > 0  # a periodic box: every line of sight crosses gas


def test_real_dump_renders_and_resamples(tmp_path, capsys):
    path = data_file(REAL)
    out = tmp_path / "dvr.png"
    assert main(["render", str(path), "-o", str(out), "--width", "48", "--height", "48"]) == 0
    assert out.exists()
    grid = tmp_path / "g.npy"
    assert main(["resample", str(path), "--grid", "32", "-o", str(grid), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert summary["dims"] == [32, 32, 32] and np.load(grid).shape == (32, 32, 32)
    assert summary["mass_grid"] == pytest.approx(summary["mass_particles"], rel=1e-6)  # exact kernel integrals


# ------------------------------------------------------------------ synthetic dumps
def typed_dump(**kw) -> tuple[bytes, dict]:
    """Gas (type 1), two dust species (7, 8), stars (4) and dark matter (5), with itype and distinct masses."""
    pos = ph.lattice(10)
    itype = np.ones(len(pos), np.int8)
    itype[::5], itype[1::5], itype[2::10], itype[3::10] = 7, 8, 4, 5
    arrays = ph.gas_arrays(pos, 0.2, itype=itype)
    arrays["h"] = (0.2 + 0.05 * (itype % 3)).astype(np.float32)
    arrays["u"] = np.linspace(1.0, 2.0, len(pos))
    if kw.get("real") == "f4":  # a single-precision build writes its default reals in 4 bytes
        arrays = {k: v.astype(np.float32) if v.dtype == np.float64 else v for k, v in arrays.items()}
    table = (1e-3, 0.0, 5e-3, 4e-3, 2e-3, 0.0, 1e-4, 2e-4)
    raw = ph.dump_bytes(arrays, massoftype=table, header={0: {"ndustlarge": [2]}}, **kw)
    return raw, {"itype": itype, "h": arrays["h"].astype(np.float64), "table": table, "pos": pos}


def test_particle_types_masses_and_dust_phases(tmp_path):
    raw, ref = typed_dump()
    path = write(tmp_path, "typed_00000", raw)
    itype, h, table = ref["itype"], ref["h"], ref["table"]
    gas = fs.load(path)
    counts = {"gas": 400, "dust": 400, "stars": 100, "dm": 100, "boundary": 0, "bulge": 0, "sinks": 0}
    assert gas.part == "gas" and gas.meta["parts"] == counts
    for part, types in (("gas", [1]), ("dust", [7, 8]), ("stars", [4]), ("dm", [5])):
        field = fs.load(path, part=part)
        rows = np.isin(itype, types)
        np.testing.assert_array_equal(field.positions, ref["pos"][rows])
        m = np.asarray(table)[itype[rows] - 1]
        np.testing.assert_array_equal(field.masses, m)
        np.testing.assert_array_equal(field.densities, m * (1.2 / h[rows]) ** 3)
        np.testing.assert_array_equal(field.support, 2 * h[rows])
    dust = fs.load(path, part="dust")
    assert dust.phase_ids() == [7, 8] and dust.meta["phase_names"] == {7: "dust 1", 8: "dust 2"}
    everything = fs.load(path, part="all")
    assert len(everything.positions) == 1000 and everything.phase_ids() == [1, 4, 5, 7, 8]
    assert everything.meta["phase_names"][5] == "dark matter"
    assert "internal_energy" in gas.field_names() and gas.field_units["internal_energy"].startswith("code units")
    with pytest.raises(DataError, match="no boundary particles"):
        fs.load(path, part="boundary")
    with pytest.raises(InvalidParameterError, match="unknown particle type 'bh'"):
        fs.load(path, part="bh")


def test_without_itype_every_particle_is_gas_and_per_particle_masses_win(tmp_path):
    pos = ph.lattice(8)
    masses = np.linspace(1e-3, 2e-3, len(pos))
    path = write(tmp_path, "m_00000", ph.dump_bytes(ph.gas_arrays(pos, 0.2, m=masses), massoftype=(5.0,)))
    gas = fs.load(path)
    assert gas.meta["parts"]["gas"] == 512
    np.testing.assert_array_equal(gas.masses, masses)
    np.testing.assert_array_equal(gas.densities, masses * (1.2 / np.float64(np.float32(0.2))) ** 3)


def test_sinks_are_point_masses_listed_by_info(tmp_path, capsys):
    pos = ph.lattice(10)
    sinks = {
        "x": np.array([0.3, 0.7]),
        "y": np.array([0.5, 0.5]),
        "z": np.array([0.5, 0.4]),
        "m": np.array([0.2, 0.1]),
        "h": np.array([0.05, 0.0]),  # the second accretes nothing: drawn over its softening length
        "hsoft": np.array([0.02, 0.03]),
        "vx": np.zeros(2),
        "vy": np.ones(2),
        "vz": np.zeros(2),
    }
    path = write(tmp_path, "sinks_00000", ph.dump_bytes(ph.gas_arrays(pos, 0.2), sinks))
    gas = fs.load(path)
    assert gas.meta["parts"]["sinks"] == 2
    assert gas.meta["sinks"]["listed"][0] == {"position": [0.3, 0.5, 0.5], "mass": 0.2, "accretion_radius": 0.05}
    stars = fs.load(path, part="sinks")
    assert (stars.part, len(stars.positions)) == ("sinks", 2)
    np.testing.assert_array_equal(stars.masses, [0.2, 0.1])
    np.testing.assert_array_equal(stars.support, [0.05, 0.03])
    assert {"accretion_radius", "hsoft", "velocities"} <= set(stars.field_names())
    assert main(["info", str(path)]) == 0
    assert "sinks:\n  count: 2\n  listed: [{'position': [0.3, 0.5, 0.5], 'mass': 0.2" in capsys.readouterr().out
    # Drawn as point masses: their projection holds their mass.
    raw = tmp_path / "s.npy"
    args = ["render", str(path), "--part", "sinks", "--mode", "projection", "--width", "64", "--height", "64"]
    assert main([*args, "--zoom", "0.5", "--json", "--save-raw", str(raw), "-o", str(tmp_path / "s.png")]) == 0
    x0, x1, y0, y1 = json.loads(capsys.readouterr().out)["extent"]
    image = np.load(raw).astype(np.float64)
    assert image.sum() * (x1 - x0) * (y1 - y0) / image.size == pytest.approx(0.3, rel=1e-3)
    with pytest.raises(DataError, match="no sink particles"):
        fs.load(write(tmp_path, "none_00000", ph.dump_bytes(ph.gas_arrays(pos, 0.2))), part="sinks")


@pytest.mark.parametrize(
    "kinds",
    [
        dict(endian=">"),
        dict(real="f4"),
        dict(int_size=8),
        dict(endian=">", real="f4", int_size=8),
    ],
    ids=["big-endian", "single-precision", "int8-default", "big-single-int8"],
)
def test_precisions_and_byte_orders_read_alike(tmp_path, kinds):
    raw, ref = typed_dump()
    base = fs.load(write(tmp_path, "base_00000", raw), part="all")
    raw, _ = typed_dump(**kinds)
    other = fs.load(write(tmp_path, "other_00000", raw), part="all")
    assert other.meta["format"].startswith("phantom (" + ("big" if kinds.get("endian") == ">" else "little"))
    if kinds.get("real") == "f4":  # x, y, z in the default real: single precision
        assert other.positions.dtype == np.float32
        np.testing.assert_array_equal(other.positions, ref["pos"].astype(np.float32))
    else:
        np.testing.assert_array_equal(other.positions, base.positions)
    # A single-precision build's header holds hfact and massoftype as real*4 too: ρ agrees to its rounding.
    np.testing.assert_allclose(other.densities, base.densities, rtol=4e-7 if kinds.get("real") == "f4" else 0)
    np.testing.assert_array_equal(other.phase, base.phase)


def test_mpi_domains_and_the_mhd_block_are_joined(tmp_path):
    pos = ph.lattice(8)
    first, second = ph.gas_arrays(pos[:300], 0.2), ph.gas_arrays(pos[300:], 0.2)
    path = write(tmp_path, "mpi_00000", ph.dump_bytes(first, domains=[second]))
    gas = fs.load(path)
    np.testing.assert_array_equal(gas.positions, pos)
    np.testing.assert_array_equal(gas.attributes["vx"], np.concatenate([first["vx"], second["vx"]]))
    bx = np.linspace(0, 1, len(pos))
    path = write(tmp_path, "mhd_00000", ph.dump_bytes(ph.gas_arrays(pos, 0.2), mhd={"Bx": bx}))
    gas = fs.load(path, field="Bx")
    np.testing.assert_array_equal(gas.particle_values(), bx)
    assert gas.units.startswith("code units (umagfd")


def test_accreted_particles_are_left_out(tmp_path):
    """Phantom marks particles accreted onto a sink by h < 0 and dead ones by h = 0: they are not drawn."""
    pos = ph.lattice(8)
    arrays = ph.gas_arrays(pos, 0.2)
    arrays["h"][:10] = -0.2
    arrays["h"][10:12] = 0.0
    gas = fs.load(write(tmp_path, "acc_00000", ph.dump_bytes(arrays)))
    assert len(gas.positions) == 500 and gas.meta["accreted"].startswith("12 particles with h <= 0")
    np.testing.assert_array_equal(gas.positions, pos[12:])
    arrays["h"][:] = -0.2
    path = write(tmp_path, "all_00000", ph.dump_bytes(arrays))
    with pytest.raises(DataError, match=re.escape("every gas particle has h <= 0 (accreted onto a sink or dead")):
        fs.load(path)


# ------------------------------------------------------------------ errors
def real_bytes() -> bytes:
    return data_file(REAL).read_bytes()


#: Cuts of the real dump: inside the file id, the header's tags, its real*8 values, the block headers,
#: array x, array h, and the last array's end marker.
CUTS = {
    "file-id": (80, "the file id at byte 32"),
    "header-tags": (300, "the header's int tags"),
    "header-units": (1960, "the header's real*8 values"),
    "block-header": (2010, "the header of block 1"),
    "array-x": (400_000, "array 'x' of block 1"),
    "array-h": (1_900_000, "array 'h' of block 1"),
    "last-marker": (2_755_050, "array 'dt' of block 1"),
}


@pytest.mark.parametrize("cut", list(CUTS), ids=list(CUTS))
def test_truncated_dumps_are_one_line_errors(tmp_path, capsys, cut):
    at, where = CUTS[cut]
    path = write(tmp_path, "cut_00020", real_bytes()[:at])
    with pytest.raises(DataError, match=re.escape(where) + ".*truncated"):
        fs.load(path)
    refused_by_the_cli(tmp_path, capsys, path, where, "truncated")


def test_foreign_files_are_not_taken_for_phantom(tmp_path):
    gadget = data_file("sph/gadget2_cosmo_z00.dat")
    assert not is_phantom(gadget) and fs.load(gadget).meta["format"].startswith("gadget-2")
    noise = write(tmp_path, "noise_00000", np.random.default_rng(0).bytes(4096))
    assert not is_phantom(noise)
    with pytest.raises(DataError, match="unrecognised file format"):
        fs.load(noise)
    sphng = real_bytes().replace(b"FT:Phantom", b"FT:sphNG  ", 1)  # the same records from another code
    assert not is_phantom(write(tmp_path, "sphng_00000", sphng))
    assert not is_phantom(write(tmp_path, "empty_00000", b""))


def broken(tmp_path, name: str) -> tuple:
    """A synthetic dump broken one way (by ``name``), and words its one-line error must hold."""
    pos = ph.lattice(8)
    arrays = ph.gas_arrays(pos, 0.2)
    raw = None
    if name == "no-h":
        del arrays["h"]
        words = ["block 1 (SPH particles) has no 'h' array (arrays: x, y, z, vx, vy, vz)"]
    elif name == "nan-x":
        arrays["x"] = arrays["x"].copy()
        arrays["x"][5] = np.nan
        words = ["arrays x, y, z: 1 NaN/inf values"]
    elif name == "nan-h":
        arrays["h"][7] = np.nan
        words = ["array h (× 2): 1 NaN/inf values"]
    elif name == "zero-mass":
        raw = ph.dump_bytes(arrays, massoftype=(0.0,))
        words = ["header massoftype: 512 particles with zero or negative mass"]
    elif name == "no-hfact":
        raw = ph.dump_bytes(arrays, hfact=float("nan"))
        words = ["header hfact is nan"]
    elif name == "check-values":
        good = ph.dump_bytes(arrays)
        raw = good[:24] + b"\x00\x00\x00\x00" + good[28:]  # i3 = 0
        words = ["check values 60769, 60878, 60878, 0 are not Phantom's"]
    elif name == "marker":
        good = bytearray(ph.dump_bytes(arrays))
        good[-4:] = b"\x01\x00\x00\x00"
        raw = bytes(good)
        words = ["record's length markers disagree (corrupt)"]
    elif name == "nparttot":
        raw = ph.dump_bytes(arrays, header={4: {"nparttot": [600]}})
        words = ["header nparttot is 600, block 1 holds 512 particles"]
    path = write(tmp_path, f"{name}_00000", raw if raw is not None else ph.dump_bytes(arrays))
    return path, words


BROKEN = ["no-h", "nan-x", "nan-h", "zero-mass", "no-hfact", "check-values", "marker", "nparttot"]


@pytest.mark.parametrize("name", BROKEN, ids=BROKEN)
def test_broken_dumps_are_one_line_errors(tmp_path, capsys, name):
    path, words = broken(tmp_path, name)
    with pytest.raises(DataError) as e:
        fs.load(path)
    message = str(e.value)
    assert message.startswith(str(path)) and "\n" not in message
    for word in words:
        assert word in message, (word, message)
    refused_by_the_cli(tmp_path, capsys, path, *words)

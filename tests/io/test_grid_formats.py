"""Grid readers on the real files of ../shared/data/grid, and clear errors for broken files."""

from __future__ import annotations

import gzip
import json
import re
import shutil
import struct

import h5py
import nrrd
import numpy as np
import pytest

import fieldscope as fs
from fieldscope.errors import DataError, FieldNotFoundError, FieldscopeError

from ..conftest import data_file
from ._cli import refused_by_the_cli

# (file, dims, dtype, spacing, sum of all values, value at [10, 20, 30], value at the centre voxel)
REAL = [
    ("grid/vis_male_128x256x256_uint8.raw", (128, 256, 256), "uint8", (1.57774, 0.995861, 1.00797), 297362282, 1, 72),
    ("grid/tooth_103x94x161_uint8.raw", (103, 94, 161), "uint8", (1.0, 1.0, 1.0), 161505574, 78, 162),
    ("grid/headsq/quarter.nhdr", (64, 64, 93), "int16", (3.2, 3.2, 1.5), 193392317, 861, 122),
    ("grid/colin27_t1_ch2.nii.gz", (181, 217, 181), "uint8", (1.0, 1.0, 1.0), 317151210, 0, 33),
]


@pytest.mark.parametrize("name,dims,dtype,spacing,total,v102030,centre", REAL)
def test_real_grid_files(name, dims, dtype, spacing, total, v102030, centre):
    g = fs.load(data_file(name))
    assert g.values.shape == dims
    assert g.values.dtype == np.dtype(dtype)
    np.testing.assert_allclose(g.spacing, spacing, rtol=1e-6)
    assert int(g.values.astype(np.int64).sum()) == total
    assert g.values[10, 20, 30] == v102030
    assert g.values[dims[0] // 2, dims[1] // 2, dims[2] // 2] == centre
    np.testing.assert_allclose(g.bounds[1], np.array(dims) * np.array(spacing), rtol=1e-6)


def test_raw_is_x_fastest():
    path = data_file("grid/vis_male_128x256x256_uint8.raw")
    flat = np.fromfile(path, dtype=np.uint8)
    g = fs.load(path)
    for x, y, z in [(0, 0, 0), (127, 3, 9), (64, 200, 255), (5, 255, 100)]:
        assert g.values[x, y, z] == flat[x + 128 * (y + 256 * z)]


def test_nrrd_slice_pattern_matches_the_slice_files():
    path = data_file("grid/headsq/quarter.nhdr")
    g = fs.load(path)
    slice7 = np.frombuffer((path.parent / "quarter.7").read_bytes(), dtype="<i2").reshape(64, 64)
    np.testing.assert_array_equal(g.values[:, :, 6], slice7.T)


def test_nrrd_attached_and_detached_headers(tmp_path):
    ref = fs.load(data_file("grid/headsq/quarter.nhdr"))
    header = {"spacings": [3.2, 3.2, 1.5], "encoding": "gzip"}
    nrrd.write(str(tmp_path / "attached.nrrd"), ref.values, header, index_order="F")
    nrrd.write(
        str(tmp_path / "detached.nhdr"),
        ref.values,
        {"spacings": [3.2, 3.2, 1.5]},
        detached_header=True,
        index_order="F",
    )
    for name in ("attached.nrrd", "detached.nhdr"):
        g = fs.load(tmp_path / name)
        np.testing.assert_array_equal(g.values, ref.values)
        np.testing.assert_allclose(g.spacing, [3.2, 3.2, 1.5])


def test_npy_with_sidecar_and_hdf5_dataset(tmp_path):
    ref = fs.load(data_file("grid/tooth_103x94x161_uint8.raw"))
    np.save(tmp_path / "tooth.npy", ref.values)
    (tmp_path / "tooth.json").write_text('{"spacing": [0.5, 0.5, 0.25]}')
    g = fs.load(tmp_path / "tooth.npy")
    np.testing.assert_array_equal(g.values, ref.values)
    np.testing.assert_allclose(g.spacing, [0.5, 0.5, 0.25])

    with h5py.File(tmp_path / "vol.h5", "w") as h5:
        d = h5.create_dataset("scan/tooth", data=ref.values, compression="gzip")
        d.attrs["spacing"] = [2.0, 2.0, 3.0]
        d.attrs["units"] = "HU"
        h5.create_dataset("scan/other", data=np.zeros((4, 4, 4)))
    g = fs.load(f"{tmp_path / 'vol.h5'}:/scan/tooth")
    np.testing.assert_array_equal(g.values, ref.values)
    np.testing.assert_allclose(g.spacing, [2, 2, 3])
    assert g.units == "HU" and g.name == "tooth"
    assert fs.load(tmp_path / "vol.h5", field="tooth").values.shape == (103, 94, 161)
    with pytest.raises(DataError, match="choose a dataset"):
        fs.load(tmp_path / "vol.h5")
    with pytest.raises(FieldNotFoundError, match="no 3-D dataset '/nope'"):
        fs.load(f"{tmp_path / 'vol.h5'}:/nope")
    info = fs.describe(tmp_path / "vol.h5")
    assert info["datasets"]["/scan/tooth"]["shape"] == [103, 94, 161]


def _truncate(src, dst, keep: int):
    dst.write_bytes(src.read_bytes()[:keep])
    return dst


def test_truncated_and_corrupt_files_give_one_line_errors(tmp_path):
    raw = data_file("grid/tooth_103x94x161_uint8.raw")
    cases = []
    cases.append((_truncate(raw, tmp_path / "tooth_103x94x161_uint8.raw", 1000), "truncated"))
    cases.append((_truncate(raw, tmp_path / "bad_10x10x10_complex64.raw", 1000), "unknown voxel type"))
    (tmp_path / "nodims.raw").write_bytes(b"\0" * 8)
    cases.append((tmp_path / "nodims.raw", "cannot tell the dimensions"))
    nii = data_file("grid/colin27_t1_ch2.nii.gz")
    cases.append((_truncate(nii, tmp_path / "colin.nii.gz", 200_000), "cannot read NIfTI"))
    np.save(tmp_path / "v.npy", np.zeros((8, 8, 8), dtype=np.float32))
    cases.append((_truncate(tmp_path / "v.npy", tmp_path / "cut.npy", 300), "not a readable .npy"))
    np.save(tmp_path / "flat.npy", np.zeros((8, 8)))
    cases.append((tmp_path / "flat.npy", "expected a 3-D array"))
    (tmp_path / "junk.nrrd").write_bytes(b"this is not nrrd\n")
    cases.append((tmp_path / "junk.nrrd", "not a valid NRRD header"))
    heads = tmp_path / "headsq"
    shutil.copytree(data_file("grid/headsq/quarter.nhdr").parent, heads)
    (heads / "quarter.50").write_bytes(b"\0" * 100)
    cases.append((heads / "quarter.nhdr", "quarter.50: slice is 100 bytes"))
    with h5py.File(tmp_path / "v.h5", "w") as h5:
        h5.create_dataset("v", data=np.arange(4096, dtype=np.float64).reshape(16, 16, 16))
    cases.append((_truncate(tmp_path / "v.h5", tmp_path / "cut.h5", 3000), "cannot"))
    nan = np.ones((4, 4, 4), dtype=np.float32)
    nan[1, 2, 3] = np.nan
    np.save(tmp_path / "nan.npy", nan)
    cases.append((tmp_path / "nan.npy", "1 NaN/inf values"))
    cases.append((tmp_path / "missing.raw", "no such file"))
    (tmp_path / "thing.xyz").write_bytes(b"hello")
    cases.append((tmp_path / "thing.xyz", "unrecognised file format"))
    for path, message in cases:
        with pytest.raises(DataError) as err:
            fs.load(path)
        text = str(err.value)
        assert message in text, (path, text)
        assert "\n" not in text


def test_gzip_nrrd_slices(tmp_path):
    src = data_file("grid/headsq/quarter.nhdr").parent
    for i in range(1, 94):
        (tmp_path / f"quarter.{i}").write_bytes(gzip.compress((src / f"quarter.{i}").read_bytes()))
    text = (src / "quarter.nhdr").read_text().replace("encoding: raw", "encoding: gzip")
    (tmp_path / "quarter.nhdr").write_text(text)
    np.testing.assert_array_equal(fs.load(tmp_path / "quarter.nhdr").values, fs.load(src / "quarter.nhdr").values)


def test_unknown_field_in_single_field_file():
    with pytest.raises(FieldNotFoundError, match="no field 'temperature'"):
        fs.load(data_file("grid/tooth_103x94x161_uint8.raw"), field="temperature")


# ------------------------------------------------------------------ malformed files (issue 14, section 2 and 3)
@pytest.mark.parametrize(
    "sidecar,words",
    [
        ({"size": ["a", 8, 8], "type": "uint8"}, ["sidecar 'size' must be 3 positive integers", '["a", 8, 8]']),
        ({"size": [8, 64], "type": "uint8"}, ["sidecar 'size' must be 3 positive integers", "[8, 64]"]),
        ({"size": [8, 8, 8.5], "type": "uint8"}, ["sidecar 'size'"]),
        ({"size": [8, 8, True], "type": "uint8"}, ["sidecar 'size'"]),
        ({"size": [8, 8, 8], "type": 8}, ["sidecar 'type' must be text"]),
        ({"size": [8, 8, 8], "type": "uint8", "spacing": "wide"}, ["sidecar 'spacing' must be 1 or 3 finite numbers"]),
        ({"size": [8, 8, 8], "type": "uint8", "spacing": [1, 2]}, ["sidecar 'spacing'"]),
        ({"size": [8, 8, 8], "type": "uint8", "origin": [0, 0, 1e300]}, ["sidecar 'origin'"]),
        ({"size": [8, 8, 8], "type": "uint8", "units": ["m"]}, ["sidecar 'units' must be text"]),
        ([8, 8, 8], ["sidecar must be a JSON object, found list"]),
    ],
    ids=[
        "size-a88",
        "size-8x64",
        "size-float",
        "size-bool",
        "type-int",
        "spacing-text",
        "spacing-2",
        "origin-huge",
        "units-list",
        "not-an-object",
    ],
)
def test_bad_sidecars_are_one_line_and_exit_2(tmp_path, capsys, sidecar, words):
    volume = tmp_path / "vol.raw"
    volume.write_bytes(bytes(512))
    (tmp_path / "vol.json").write_text(json.dumps(sidecar))
    refused_by_the_cli(tmp_path, capsys, volume, *words)


def test_a_good_sidecar_still_reads(tmp_path):
    volume = tmp_path / "vol.raw"
    volume.write_bytes(bytes(range(256)) * 2)
    (tmp_path / "vol.json").write_text(json.dumps({"size": [8, 8, 8], "type": "uint8", "spacing": 2, "units": None}))
    g = fs.load(volume)
    assert g.values.shape == (8, 8, 8) and g.spacing.tolist() == [2.0, 2.0, 2.0] and g.values[1, 0, 0] == 1


def test_an_empty_nhdr_is_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "empty.nhdr").write_bytes(b"")
    refused_by_the_cli(tmp_path, capsys, tmp_path / "empty.nhdr", "not a valid NRRD header (the file is empty)")


def test_nrrd_fields_pynrrd_cannot_look_up(tmp_path):
    """pynrrd raises KeyError for a type it does not know ('' here); an absurd slice pattern is refused before
    any file name is made."""
    data = np.arange(512, dtype=np.uint8).tobytes()
    (tmp_path / "t.nrrd").write_bytes(b"NRRD0004\ntype: \ndimension: 3\nsizes: 8 8 8\nencoding: raw\n\n" + data)
    with pytest.raises(DataError, match="cannot read NRRD data"):
        fs.load(tmp_path / "t.nrrd")
    head = b"NRRD0004\ntype: short\ndimension: 3\nsizes: 64 64 4\nencoding: raw\nendian: little\n"
    for spec, message in [
        ("slice.%d 1 1000000000000 1", "names 1000000000000 files for 4 slices"),
        ("slice.%d 1 4 0", "is not 'name%d min max step'"),
        ("slice.%d%d 1 4 1", "is not 'name%d min max step'"),
        ("slice.%c 1114112 1114115 1", "is not 'name%d min max step'"),
        ("slice.%03d 1 4 1", "slice file slice.001 is missing"),
    ]:
        (tmp_path / "h.nhdr").write_bytes(head + f"data file: {spec}\n".encode())
        with pytest.raises(DataError, match=re.escape(message)):
            fs.load(tmp_path / "h.nhdr")


def _npy(tmp_path, header: str, payload: bytes = bytes(512)):
    text = header.encode("latin-1")
    text += b" " * (-(len(text) + 11) % 64) + b"\n"
    path = tmp_path / "v.npy"
    path.write_bytes(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text + payload)
    return path


@pytest.mark.parametrize(
    "header",
    [
        "{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (-1, 33), }",  # OverflowError in mmap
        ")",  # SyntaxError
        "{'descr': '|u1', 'fortran_order': False, 'shape': (8, 8,",  # tokenize.TokenError
        "{'descr': '|u1', 'fortran_order': False, 'shape': (2**70, 1, 1), }",  # not an index-sized integer
        "{'descr': '|u1', 'fortran_order': False, 'shape': (100000, 100000, 100000), }",  # MemoryError
    ],
    ids=["negative-shape", "syntax", "tokenizer", "huge-int", "huge-shape"],
)
def test_npy_headers_that_crashed_numpy_are_one_line_errors(tmp_path, header):
    with pytest.raises(DataError, match="not a readable .npy file|expected a 3-D array") as err:
        fs.load(_npy(tmp_path, header))
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "field,offset,fmt,values",
    [
        ("vox_offset", 108, "<f", [np.inf]),
        ("vox_offset", 108, "<f", [1e30]),
        ("vox_offset", 108, "<f", [-np.inf]),
        ("scl_inter", 116, "<f", [np.nan]),
        ("datatype", 70, "<h", [0]),
        ("dim", 40, "<8h", [7, 1, 1, 1, 1, 1, 1, -1]),
        ("dim", 40, "<8h", [3, 32767, 32767, 32767, 1, 1, 1, 1]),
    ],
)
def test_nifti_headers_that_crashed_nibabel_are_one_line_errors(tmp_path, field, offset, fmt, values):
    import nibabel

    image = nibabel.Nifti1Image(np.arange(1000, dtype=np.uint8).reshape(10, 10, 10), np.eye(4))
    nibabel.save(image, str(tmp_path / "v.nii"))
    raw = bytearray((tmp_path / "v.nii").read_bytes())
    raw[offset : offset + struct.calcsize(fmt)] = struct.pack(fmt, *values)
    (tmp_path / "v.nii").write_bytes(bytes(raw))
    with pytest.raises(FieldscopeError) as err:
        fs.load(tmp_path / "v.nii")
    assert "v.nii" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "dims", [[3, 49, -32768, -5336, 1, 1, 1, 1], [3, 30000, 30000, 9, 1, 1, 1, 1]], ids=["negative", "huge"]
)
def test_a_gzipped_nifti_announcing_more_than_it_can_hold_is_refused_before_reading(tmp_path, dims):
    """The fuzzer's find: a .nii.gz of a few hundred bytes whose header announced 8.5 GB made nibabel
    allocate it all (20 s). Negative dimensions are refused; so is more than DEFLATE can expand the file to."""
    import gzip
    import time

    import nibabel

    image = nibabel.Nifti1Image(np.arange(1000, dtype=np.uint8).reshape(10, 10, 10), np.eye(4))
    nibabel.save(image, str(tmp_path / "v.nii"))
    raw = bytearray((tmp_path / "v.nii").read_bytes())
    raw[40:56] = struct.pack("<8h", *dims)
    (tmp_path / "v.nii.gz").write_bytes(gzip.compress(bytes(raw), mtime=0))
    t0 = time.perf_counter()
    with pytest.raises(DataError, match="not all positive|more than its .*-byte gzip can hold") as err:
        fs.load(tmp_path / "v.nii.gz")
    assert "\n" not in str(err.value) and time.perf_counter() - t0 < 2.0


def test_an_hdf5_spacing_of_four_values_is_named_on_one_line(tmp_path):
    """The fuzzer's find: the message showed the attribute's array repr, which spans lines."""
    with h5py.File(tmp_path / "v.h5", "w") as h5:
        h5["grid/v"] = np.ones((4, 4, 4), dtype=np.float32)
        h5["grid/v"].attrs["spacing"] = np.array([np.nan, np.nan, np.nan, -1.98e134])
    with pytest.raises(FieldscopeError, match="spacing must be 1 or 3 numbers") as err:
        fs.load(tmp_path / "v.h5")
    assert "\n" not in str(err.value)

"""Grid readers on the real files of ../shared/data/grid, and clear errors for broken files."""

from __future__ import annotations

import gzip
import shutil

import h5py
import nrrd
import numpy as np
import pytest

import fieldscope as fs
from fieldscope.errors import DataError, FieldNotFoundError

from ..conftest import data_file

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

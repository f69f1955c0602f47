"""The compressed-field file: what ``fieldscope compress`` writes reads back as the grid it decoded, with the
grid's geometry and units, macrocells that bound the decoded values, and the quality measured when it was
written equal to the quality measured again after loading; a damaged or newer file is refused in one line."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

import fieldscope as fs
from fieldscope.errors import DataError
from fieldscope.fields import GridField
from fieldscope.metrics import volume_psnr
from fieldscope.neural import container
from fieldscope.neural.compress import compress, source_grid
from fieldscope.neural.quality import volume_quality

from ..conftest import data_file


@pytest.fixture(scope="module")
def tooth():
    return source_grid(data_file("grid/tooth_103x94x161_uint8.raw"))


@pytest.mark.parametrize(("codec", "target"), [("sz3", {"error_bound": 3.0}), ("zfp", {"ratio": 20.0})])
def test_a_compressed_field_reads_back_as_its_decoded_grid(tmp_path, tooth, codec, target):
    path = tmp_path / "tooth.h5"
    h = compress(tooth, path, codec, device="cpu", **target)
    grid = fs.load(path)
    assert isinstance(grid, GridField) and grid.meta["codec"] == codec
    np.testing.assert_array_equal(grid.dims, tooth.dims)
    np.testing.assert_allclose(grid.spacing, tooth.spacing)
    np.testing.assert_allclose(grid.origin, tooth.origin)
    assert (grid.name, grid.units, h["dtype"]) == (tooth.name, tooth.units, "uint8")
    # The stored quality is the quality measured again now, from the file.
    again = volume_quality(tooth, grid.values, device="cpu")
    for key in ("volume_psnr", "max_error", "rmse", "image_psnr", "image_ssim"):
        assert h["quality"][key] == pytest.approx(again[key], rel=1e-9), key
    assert h["quality"]["image_ssim"] > 0.99
    assert h["ratio_float32"] == pytest.approx(4 * np.prod(tooth.dims) / h["payload_bytes"])
    assert h["ratio_stored"] == pytest.approx(h["ratio_float32"] / 4)
    if codec == "sz3":
        assert np.abs(grid.values - tooth.values.astype(np.float64)).max() <= 3.0 * (1 + 1e-6)


def test_the_stored_macrocells_bound_every_decoded_value_of_their_brick(tmp_path, tooth):
    path = tmp_path / "tooth.h5"
    compress(tooth, path, "sz3", error_bound=5.0, device="cpu")
    with h5py.File(path, "r") as f:
        lo, hi, brick = f["macrocells/lo"][()], f["macrocells/hi"][()], int(f["macrocells"].attrs["brick"])
    values = fs.load(path).values
    for i, j, k in [(0, 0, 0), (5, 7, 11), tuple(np.array(lo.shape) - 1)]:
        block = values[i * brick : (i + 1) * brick, j * brick : (j + 1) * brick, k * brick : (k + 1) * brick]
        assert lo[i, j, k] <= block.min() and block.max() <= hi[i, j, k]


def test_info_names_the_codec_the_ratio_and_the_error(tmp_path, tooth):
    path = tmp_path / "tooth.h5"
    compress(tooth, path, "sz3", psnr=45.0, device="cpu")
    d = fs.describe(path)
    assert d["compressed"] and d["codec"] == "sz3" and d["kind"] == "grid"
    assert d["ratio"]["float32"] > 4 and d["ratio"]["uint8"] == pytest.approx(d["ratio"]["float32"] / 4)
    assert d["quality"]["volume_psnr"] >= 45.0 - 0.05


def test_a_damaged_payload_and_a_newer_format_are_refused_in_one_line(tmp_path, tooth):
    path = tmp_path / "tooth.h5"
    compress(tooth, path, "sz3", error_bound=3.0, device="cpu")
    with h5py.File(path, "r+") as f:
        payload = f["payload"][()]
        del f["payload"]
        f.create_dataset("payload", data=payload[: len(payload) // 3])
    with pytest.raises(DataError, match="payload does not decode"):
        fs.load(path)
    with h5py.File(path, "r+") as f:
        f.attrs["format_version"] = container.VERSION + 1
    with pytest.raises(DataError, match="newer than this fieldscope reads"):
        fs.load(path)


def test_a_float32_field_keeps_its_psnr(tmp_path):
    from fieldscope import datasets

    grid = datasets.load_demo("marschner_lobb", n=40)
    h = compress(grid, tmp_path / "ml.h5", "zfp", psnr=55.0, device="cpu")
    assert volume_psnr(fs.load(tmp_path / "ml.h5").values, grid.values) == pytest.approx(h["quality"]["volume_psnr"])

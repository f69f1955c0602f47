"""``fieldscope compress`` / ``info`` / ``render`` / ``decompress`` end to end, on the shared grids and on
resampled SPH and Voronoi fields, and their one-line refusals (exit status 2)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.cli import main

from ..conftest import data_file


def _run(capsys, *args) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    ("source", "extra"),
    [
        ("grid/tooth_103x94x161_uint8.raw", ["--codec", "sz3", "--error-bound", "2"]),
        ("grid/colin27_t1_ch2.nii.gz", ["--codec", "zfp", "--psnr", "45"]),
        ("sph/swift_cosmo_zoom_small.hdf5", ["--grid", "32", "--codec", "sz3", "--ratio", "50"]),
        ("voronoi/arepo_noh3d_snap_004.hdf5", ["--grid", "24", "--codec", "zfp", "--error-bound", "0.01"]),
    ],
)
def test_compress_info_render_decompress(tmp_path, capsys, source, extra):
    path = data_file(source)
    out = tmp_path / "c.h5"
    code, stdout, err = _run(capsys, "compress", str(path), "-o", str(out), "--json", "--device", "cpu", *extra)
    assert code == 0, err
    record = json.loads(stdout)
    assert record["codec"] in ("sz3", "zfp") and record["ratio_float32"] > 1
    assert {"volume_psnr", "max_error", "image_psnr", "image_ssim"} <= set(record["quality"])
    code, stdout, _ = _run(capsys, "info", str(out))
    assert code == 0 and f"codec: {record['codec']}" in stdout and "float32:" in stdout and "volume_psnr" in stdout
    png = tmp_path / "c.png"
    code, _, err = _run(capsys, "render", str(out), "--width", "48", "--height", "48", "-o", str(png))
    assert code == 0 and png.exists(), err
    npy = tmp_path / "c.npy"
    code, _, err = _run(capsys, "decompress", str(out), "-o", str(npy))
    assert code == 0, err
    back = fs.load(npy)
    np.testing.assert_array_equal(back.values, fs.load(out).values)
    np.testing.assert_allclose(back.spacing, fs.load(out).spacing)
    if "--error-bound" in extra:
        bound = float(extra[extra.index("--error-bound") + 1])
        assert record["quality"]["max_error"] <= bound * (1 + 1e-6)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["sph/swift_cosmo_zoom_small.hdf5", "--ratio", "10"], "give --grid N"),
        (["grid/tooth_103x94x161_uint8.raw", "--grid", "16", "--ratio", "10"], "is a grid already"),
        (["grid/tooth_103x94x161_uint8.raw", "--error-bound", "-1"], "must be positive"),
    ],
)
def test_compress_refuses_bad_input_in_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "c.h5"
    code, _, err = _run(capsys, "compress", str(data_file(args[0])), *args[1:], "-o", str(out))
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_compress_and_decompress_name_the_output_they_need(tmp_path, capsys):
    tooth = str(data_file("grid/tooth_103x94x161_uint8.raw"))
    code, _, err = _run(capsys, "compress", tooth, "--ratio", "10", "-o", str(tmp_path / "c.png"))
    assert code == 2 and "HDF5 file (.h5 or .hdf5)" in err
    assert _run(capsys, "compress", tooth, "--ratio", "10", "-o", str(tmp_path / "c.h5"))[0] == 0
    code, _, err = _run(capsys, "decompress", str(tmp_path / "c.h5"), "-o", str(tmp_path / "c.raw"))
    assert code == 2 and "must be a .npy file" in err


def test_compare_takes_two_volumes(tmp_path, capsys):
    """``fieldscope compare`` of a compressed field against its original: the numbers compress measured."""
    tooth = str(data_file("grid/tooth_103x94x161_uint8.raw"))
    out = tmp_path / "c.h5"
    code, stdout, _ = _run(capsys, "compress", tooth, "--error-bound", "3", "-o", str(out), "--json", "--device", "cpu")
    stored = json.loads(stdout)["quality"]
    code, stdout, err = _run(capsys, "compare", str(out), tooth, "--json", "--device", "cpu")
    assert code == 0, err
    m = json.loads(stdout)
    assert m["kind"] == "volumes" and m["shape"] == [103, 94, 161]
    for key in ("volume_psnr", "max_error", "rmse", "image_psnr", "image_ssim"):
        assert m[key] == pytest.approx(stored[key], rel=1e-9), key
    code, _, err = _run(capsys, "compare", str(out), str(data_file("grid/vis_male_128x256x256_uint8.raw")))
    assert code == 2 and "volumes differ in shape" in err
    png = tmp_path / "x.png"
    assert _run(capsys, "render", "--demo", "shells", "--width", "16", "--height", "16", "-o", str(png))[0] == 0
    code, _, err = _run(capsys, "compare", str(out), str(png))
    assert code == 2 and "two images or two volumes" in err

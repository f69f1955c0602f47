"""The examples run, at small sizes, and produce what they promise."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
from PIL import Image

from .conftest import ROOT, data_file


def load_example(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_quickstart(tmp_path):
    data_file("grid/vis_male_128x256x256_uint8.raw")
    metrics = load_example("quickstart").main(["--size", "64", "--out", str(tmp_path)])
    assert (tmp_path / "head_exact.png").exists()
    assert 0 < metrics["rmse_255"] < 10 and metrics["ssim"] > 0.9  # fast preset stays close to exact


def test_gallery(tmp_path):
    for name in (
        "vis_male_128x256x256_uint8.raw",
        "tooth_103x94x161_uint8.raw",
        "headsq/quarter.nhdr",
        "colin27_t1_ch2.nii.gz",
    ):
        data_file(f"grid/{name}")
    data_file("sph/gadget2_cosmo_z00.dat")
    data_file("sph/pysph_dam_break_3d_00891.hdf5")
    data_file("voronoi/arepo_sfbox_L8n32_z15.hdf5")
    data_file("darkmatter/arepo_dm_L50n32_snap_007.hdf5")
    written = load_example("gallery").main(["--size", "48", "--out", str(tmp_path)])
    assert len(written) == 12
    for path in written:
        image = np.asarray(Image.open(path))
        shape = (24, 48) if "equirect" in path.name else (48, 48)  # a 360° panorama is 2:1
        assert image.shape[:2] == shape and image.max() > 60, path  # not blank
    # The gallery's sessions point at the data relatively, and redraw their images exactly.
    import fieldscope as fs

    scene = fs.Scene.load(written[0])
    assert np.array_equal(fs.render(scene).rgb8(), np.asarray(Image.open(written[0])))


def test_committed_gallery_redraws_exactly():
    import fieldscope as fs

    png = ROOT / "docs" / "gallery" / "headsq_mip.png"
    data_file("grid/headsq/quarter.nhdr")
    scene = fs.Scene.load(png)
    assert np.array_equal(fs.render(scene, device="cpu").rgb8(), np.asarray(Image.open(png)))


@pytest.mark.parametrize("session", sorted((ROOT / "examples" / "sessions").glob("*.json")))
def test_example_sessions_load(session):
    import fieldscope as fs

    scene = fs.Scene.load(session)
    assert scene.data.path is None or data_file(scene.data.path.split("shared/data/")[-1]).exists()


def test_explorer_screenshot(tmp_path):
    """The README's explorer screenshot script, on a small grid demo in a real Chromium."""
    from .app.test_browser import CHROMIUM, _need

    pytest.importorskip("fastapi")
    _need(CHROMIUM.exists(), f"{CHROMIUM} is missing (apt-get install chromium)")
    out = load_example("explorer_screenshot").main(
        ["--demo", "shells", "--size", "256", "--viewport", "900x700", "--bump", "0.6", "-o", str(tmp_path / "e.png")]
    )
    page = np.asarray(Image.open(out).convert("RGB"))
    assert page.shape == (700, 900, 3)
    assert page[:, 340:].max() > 150  # the converged view is on the page, right of the panel


def test_voronoi_comparison(tmp_path):
    data_file("voronoi/arepo_auriga_cosmo.hdf5")
    out = load_example("voronoi_comparison").main(["--size", "48", "-o", str(tmp_path / "v.png")])
    figure = np.asarray(Image.open(out["output"]).convert("RGB"))
    assert figure.shape == (48 + 18, 4 * 48, 3) and figure[18:].max() > 100
    assert out["rmse"]["voronoi-walk"] == 0 and out["rmse"]["voronoi-nearest"] < 5  # marching finds the walk


def test_dm_caustics(tmp_path):
    data_file("darkmatter/arepo_dm_L50n32_snap_007.hdf5")
    out = load_example("dm_caustics").main(["--size", "48", "-o", str(tmp_path / "dm.png")])
    figure = np.asarray(Image.open(out["output"]).convert("RGB"))
    assert figure.shape == (48 + 18, 3 * 48, 3)
    for k in range(3):
        assert figure[18:, k * 48 : (k + 1) * 48].max() > 100  # every panel shows the box
    streams = out["panels"]["streams along the line (mean)"].raw
    depth = streams[streams > 0]
    assert depth.max() > 3 * np.median(depth)  # multi-stream haloes stand out of the single-stream voids


@pytest.mark.parametrize("name", sorted(p.stem for p in (ROOT / "examples").glob("*.py")))
def test_every_example_takes_a_device(name, capsys):
    with pytest.raises(SystemExit) as done:
        load_example(name).main(["--help"])
    assert done.value.code == 0 and "--device" in capsys.readouterr().out


def test_movies(tmp_path):
    """The README's orbit and time-series movies, small: MP4s with their frames and animated previews."""
    import imageio.v2 as imageio

    data_file("darkmatter/arepo_dm_L50n32_snap_004.hdf5")
    data_file("darkmatter/arepo_dm_L50n32_snap_007.hdf5")
    previews = load_example("movies").main(["--size", "32", "--frames", "4", "--out", str(tmp_path)])
    assert [p.name for p in previews] == ["dm_orbit.webp", "dm_series.webp"]
    for preview, frames in zip(previews, (4, 2), strict=True):  # the series: 2 snapshots x 1 frame each
        reader = imageio.get_reader(preview.with_suffix(".mp4"), format="FFMPEG")
        assert sum(1 for _ in reader) == frames  # (list() would size itself by its infinite len())
        reader.close()
        assert Image.open(preview).n_frames == frames

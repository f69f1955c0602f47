"""The neural field end to end: ``compress --codec neural`` stores a network whose PSNR, measured when it was
written, is measured again after loading; the grid ray marcher draws it from the network with the stored
macrocells (skipping changes no pixel) as it draws the grid the network decodes to; the weights' forms
keep their bytes and their rounding; the tiles of a CPU training step sum to the one-launch gradient; and
bad files and options are refused in one line."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

import fieldscope as fs
from fieldscope import datasets
from fieldscope.cli import main
from fieldscope.errors import DataError, InvalidParameterError
from fieldscope.fields import NeuralField
from fieldscope.metrics import psnr, volume_psnr
from fieldscope.neural import weights
from fieldscope.neural.compress import compress
from fieldscope.neural.hashgrid import Layout
from fieldscope.neural.network_codec import layout_for
from fieldscope.neural.quality import volume_quality
from fieldscope.neural.train import fit, grid_draw
from fieldscope.render.renderer import render
from fieldscope.scene import RenderSettings, Scene

from ..conftest import data_file

QUICK = {"steps": 120, "batch": 4096}


def _run(capsys, *args) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def ml_file(tmp_path_factory):
    """A 32³ Marschner–Lobb as a neural field at ratio 20 (fp16), and its grid."""
    grid = datasets.load_demo("marschner_lobb", n=32)
    out = tmp_path_factory.mktemp("neural") / "ml.h5"
    compress(grid, out, "neural", ratio=20, device="cpu", weights="fp16", **QUICK)
    return out, grid


def test_the_stored_psnr_is_the_psnr_measured_after_loading(ml_file):
    out, grid = ml_file
    field = fs.load(out)
    assert isinstance(field, NeuralField) and field.kind == "neural"
    stored = field.meta["quality"]
    values = field.decoded("cpu").values
    assert volume_psnr(values, grid.values) == stored["volume_psnr"]
    again = volume_quality(grid, values, "cpu", drawn_field=field)
    for key in ("volume_psnr", "max_error", "rmse", "image_psnr", "image_ssim"):
        assert again[key] == stored[key], key
    assert stored["volume_psnr"] > 20.0  # it learnt the field (120 steps)


def test_the_ratio_counts_the_stored_weights(ml_file):
    out, grid = ml_file
    with h5py.File(out) as f:
        payload = f["payload"].size
        params = json.loads(f.attrs["codec_params"])
        ratio = float(f.attrs["ratio_float32"])
    layout = Layout(params["table"], params["coarsest"], params["finest"])
    assert payload == weights.payload_bytes(layout, "fp16") == 2 * layout.size
    assert ratio == pytest.approx(4 * grid.values.size / payload) and 20.0 <= ratio < 21.0


def test_the_ray_marcher_draws_the_network(ml_file):
    """The network's image against its decoded grid's (they differ only between voxel centres, where one is
    the network and the other trilinear), and skipping the stored macrocells changes no pixel."""
    out, _ = ml_file
    field = fs.load(out)
    scene = Scene(render=RenderSettings(mode="dvr", width=64, height=64))
    skipped = render(scene, field=field, device="cpu")
    assert skipped.renderer == "grid_march"
    plain = RenderSettings.model_validate(
        {**skipped.scene.render.model_dump(), "renderer": {"name": "grid_march", "skip_empty": False}}
    )
    unskipped = render(skipped.scene.model_copy(update={"render": plain}), field=field, device="cpu")
    np.testing.assert_array_equal(skipped.raw, unskipped.raw)
    grid_image = render(skipped.scene, field=field.decoded("cpu"), device="cpu")
    assert psnr(skipped.rgb8(), grid_image.rgb8()) > 35.0
    projection = render(Scene(render=RenderSettings(mode="projection", width=32, height=32)), field=field, device="cpu")
    assert np.all(np.isfinite(projection.raw)) and projection.raw.max() > 0


def test_the_network_sampler_is_the_network():
    from fieldscope.fields.points import sample_points

    layout = Layout(256, 4, 16)
    params = layout.initial(2)
    params[: layout.tables] = np.random.default_rng(2).uniform(-0.5, 0.5, layout.tables)
    lo, hi = np.zeros((2, 2, 2), np.float32), np.ones((2, 2, 2), np.float32)
    field = NeuralField(params, layout, (16, 12, 10), (0.5, 1.0, 2.0), (1.0, -2.0, 0.0), (3.0, 7.0), (lo, hi))
    x = np.random.default_rng(5).random((100, 3))
    world = field.bounds[0] + x * (field.bounds[1] - field.bounds[0])
    got = sample_points(field.sampler_key(), field.device_arg("cpu"), world, "cpu")
    np.testing.assert_allclose(got, field.values_at(x, "cpu"), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("form", weights.FORMATS)
def test_the_weight_forms_round_trip(form):
    layout = Layout(512, 4, 32)
    p = layout.initial(1)
    p[: layout.tables] = np.random.default_rng(1).normal(0, 0.1, layout.tables)
    payload, info = weights.quantise(p, layout, form)
    assert len(payload) == weights.payload_bytes(layout, form)
    back = weights.dequantise(payload, layout, form, info)
    mlp = slice(layout.tables, None)
    np.testing.assert_allclose(back[mlp], p[mlp], rtol=2.0**-11, atol=1e-7)
    tables = np.abs(back[: layout.tables] - p[: layout.tables]).reshape(8, -1)
    if form == "fp16":
        assert np.all(tables <= np.abs(p[: layout.tables]).reshape(8, -1) * 2.0**-11 + 1e-7)
    else:
        scale = np.asarray(info["table_scales"])[:, None]
        assert np.all(tables <= 0.5 * scale * (1 + 1e-6))
    with pytest.raises(DataError, match="needs"):
        weights.dequantise(payload[:-1], layout, form, info)


def test_a_ratio_sizes_the_network():
    for ratio, form in ((300, "fp16"), (300, "int8"), (50, "fp16")):
        layout = layout_for((256, 256, 256), ratio, form)
        budget = 4 * 256**3 / ratio
        assert weights.payload_bytes(layout, form) <= budget
        bigger = Layout(layout.table + 1, layout.coarsest, layout.finest)
        assert weights.payload_bytes(bigger, form) > budget
    assert layout_for((256,) * 3, 300, "int8").table > 1.9 * layout_for((256,) * 3, 300, "fp16").table
    with pytest.raises(InvalidParameterError, match="leaves the network no room"):
        layout_for((16, 16, 16), 500)


def test_the_tiles_of_a_step_sum_to_the_one_launch_step(monkeypatch):
    grid = datasets.load_demo("marschner_lobb", n=16).values
    layout = Layout(1 << 10, 4, 16)
    runs = {}
    for threads in ("1", "3"):
        monkeypatch.setenv("FIELDSCOPE_THREADS", threads)
        runs[threads] = fit(grid_draw(grid, float(grid.min()), float(np.ptp(grid))), layout, steps=5, batch=999)
    np.testing.assert_allclose(runs["3"][0], runs["1"][0], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(runs["3"][1], runs["1"][1], rtol=1e-4)


def test_compress_neural_from_the_cli_on_real_files(tmp_path, capsys):
    """The tooth CT; the SWIFT zoom's gas trained on its exact kernel sums at points (not the grid); the
    Arepo Noh cells through their resampling."""
    tooth = str(data_file("grid/tooth_103x94x161_uint8.raw"))
    out = tmp_path / "tooth.h5"
    args = ["--codec", "neural", "--ratio", "200", "--steps", "60", "--batch", "2048", "--device", "cpu"]
    code, stdout, err = _run(capsys, "compress", tooth, "-o", str(out), "--json", *args, "--weights", "int8")
    assert code == 0, err
    record = json.loads(stdout)
    assert record["codec"] == "neural" and record["codec_params"]["weights"] == "int8"
    assert record["ratio_float32"] == pytest.approx(200, rel=0.01) and record["ratio_stored"] == pytest.approx(
        50, rel=0.01
    )
    code, stdout, _ = _run(capsys, "info", str(out))
    assert code == 0 and "codec: neural" in stdout and "kind: neural" in stdout and "volume_psnr" in stdout
    png = tmp_path / "tooth.png"
    code, _, err = _run(capsys, "render", str(out), "--width", "40", "--height", "40", "-o", str(png))
    assert code == 0 and png.exists(), err
    npy = tmp_path / "tooth.npy"
    assert _run(capsys, "decompress", str(out), "-o", str(npy))[0] == 0
    assert fs.load(npy).values.shape == (103, 94, 161)
    code, stdout, err = _run(capsys, "compare", str(out), tooth, "--json", "--device", "cpu")
    assert code == 0, err
    assert json.loads(stdout)["volume_psnr"] == record["quality"]["volume_psnr"]

    zoom = str(data_file("sph/swift_cosmo_zoom_small.hdf5"))
    out = tmp_path / "zoom.h5"
    code, stdout, err = _run(capsys, "compress", zoom, "--grid", "48", "-o", str(out), "--json", *args[:2],
                             "--ratio", "20", "--steps", "40", "--batch", "1024", "--train-on", "points")  # fmt: skip
    assert code == 0, err
    record = json.loads(stdout)
    assert record["codec_params"]["train_on"] == "points" and np.isfinite(record["quality"]["volume_psnr"])

    noh = str(data_file("voronoi/arepo_noh3d_snap_004.hdf5"))
    out = tmp_path / "noh.h5"
    code, stdout, err = _run(capsys, "compress", noh, "--grid", "48", "-o", str(out), "--json", *args[:2],
                             "--ratio", "20", "--steps", "40", "--batch", "1024")  # fmt: skip
    assert code == 0, err
    assert json.loads(stdout)["dims"] == [48, 48, 48]
    code, _, err = _run(capsys, "render", str(out), "--width", "24", "--height", "24", "-o", str(tmp_path / "n.png"))
    assert code == 0, err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--codec", "neural", "--psnr", "40"], "takes --ratio R"),
        (["--codec", "neural", "--error-bound", "1"], "takes --ratio R"),
        (["--codec", "neural", "--ratio", "1e6"], "leaves the network no room"),
        (["--codec", "neural", "--ratio", "10", "--train-on", "points"], "needs particles or cells"),
        (["--codec", "sz3", "--ratio", "10", "--weights", "int8"], "options of --codec neural"),
        (["--codec", "neural", "--ratio", "10", "--steps", "0"], "must be positive"),
    ],
)
def test_neural_options_are_refused_in_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "c.h5"
    code, _, err = _run(capsys, "compress", str(data_file("grid/tooth_103x94x161_uint8.raw")), *args, "-o", str(out))
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_a_damaged_network_is_refused_in_one_line(ml_file, tmp_path, capsys):
    out, _ = ml_file
    for damage, message in (("payload", "does not decode"), ("macrocells", "macrocells of shape")):
        bad = tmp_path / f"{damage}.h5"
        bad.write_bytes(out.read_bytes())
        with h5py.File(bad, "r+") as f:
            if damage == "payload":
                data = f["payload"][:-7]
                del f["payload"]
                f["payload"] = data
            else:
                del f["macrocells/lo"]
                f["macrocells/lo"] = np.zeros((1, 1, 1), np.float32)
        code, _, err = _run(capsys, "render", str(bad), "--width", "8", "--height", "8", "-o", str(tmp_path / "x.png"))
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err

"""The command line: the contract of DESIGN.md, real runs, and one-line errors with exit status 2."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from PIL import Image

from fieldscope import Scene
from fieldscope.cli import main
from fieldscope.render.film import SCENE_KEY

from .conftest import ROOT, data_file


def run(capsys, *args) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_render_with_no_arguments_makes_the_demo(tmp_path, capsys):
    out = tmp_path / "demo.png"
    code, stdout, _ = run(capsys, "render", "-o", str(out), "--width", "96", "--height", "64", "--json")
    assert code == 0
    info = json.loads(stdout)
    for key in ("seconds", "device", "width", "height", "renderer", "frames"):
        assert key in info
    assert (info["width"], info["height"], info["renderer"], info["frames"]) == (96, 64, "grid_march", 1)
    with Image.open(out) as im:
        assert im.size == (96, 64)
        assert SCENE_KEY in im.text
        pixels = np.asarray(im)
    assert pixels.max() > 100 and pixels[0, 0].max() == 0  # something bright, black background


def test_render_ct_head_modes_and_raw_output(tmp_path, capsys):
    ct = data_file("grid/vis_male_128x256x256_uint8.raw")
    for mode, shape in [("dvr", (40, 50, 4)), ("mip", (40, 50)), ("projection", (40, 50)), ("slice", (40, 50))]:
        raw = tmp_path / f"{mode}.npy"
        code, stdout, err = run(
            capsys,
            "render",
            str(ct),
            "--mode",
            mode,
            "--width",
            "50",
            "--height",
            "40",
            "--save-raw",
            str(raw),
            "--json",
            "-o",
            str(tmp_path / f"{mode}.png"),
        )
        assert code == 0, err
        assert np.load(raw).shape == shape
        info = json.loads(stdout)
        assert ("extent" in info) == (mode != "dvr")


def test_projection_extent_gives_the_mass_in_view(tmp_path, capsys):
    ct = data_file("grid/tooth_103x94x161_uint8.raw")
    raw = tmp_path / "p.npy"
    code, stdout, _ = run(
        capsys,
        "render",
        str(ct),
        "--mode",
        "projection",
        "--width",
        "200",
        "--height",
        "200",
        "--step",
        "0.25",
        "--save-raw",
        str(raw),
        "--json",
        "-o",
        str(tmp_path / "p.png"),
    )
    assert code == 0
    x0, x1, y0, y1 = json.loads(stdout)["extent"]
    image = np.load(raw)
    mass = np.nansum(image) * (x1 - x0) * (y1 - y0) / image.size
    from fieldscope import load

    total = float(load(ct).values.astype(np.float64).sum())  # unit voxels: Σ value × volume
    assert mass == pytest.approx(total, rel=0.01)


def test_session_reproduces_png_exactly(tmp_path, capsys):
    first = tmp_path / "a.png"
    assert (
        run(
            capsys,
            "render",
            "--demo",
            "marschner_lobb",
            "--width",
            "48",
            "--height",
            "48",
            "--tf",
            "viridis",
            "--camera-azimuth",
            "40",
            "--frames",
            "2",
            "-o",
            str(first),
        )[0]
        == 0
    )
    second = tmp_path / "b.png"
    assert run(capsys, "render", "--session", str(first), "-o", str(second))[0] == 0
    assert np.array_equal(np.asarray(Image.open(first)), np.asarray(Image.open(second)))
    session = tmp_path / "s.json"
    assert run(capsys, "render", "--session", str(first), "--save-session", str(session), "-o", str(second))[0] == 0
    assert json.loads(session.read_text())["camera"]["azimuth"] == 40
    proj = tmp_path / "p.png"
    assert run(capsys, "render", "--session", str(first), "--mode", "projection", "--json", "-o", str(proj))[0] == 0
    switched = Scene.load(proj)
    assert switched.camera.projection == "ortho" and switched.camera.azimuth == 40  # mode default, kept angle
    third = tmp_path / "c.png"
    assert run(capsys, "render", "--session", str(session), "-o", str(third))[0] == 0
    assert np.array_equal(np.asarray(Image.open(first)), np.asarray(Image.open(third)))


def test_info_and_compare(tmp_path, capsys):
    code, stdout, _ = run(capsys, "info", str(data_file("grid/headsq/quarter.nhdr")), "--json")
    info = json.loads(stdout)
    assert code == 0 and info["dims"] == [64, 64, 93] and info["dtype"] == "int16" and info["kind"] == "grid"
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    Image.fromarray(np.full((8, 8, 3), 100, np.uint8)).save(a)
    Image.fromarray(np.full((8, 8, 3), 110, np.uint8)).save(b)
    code, stdout, _ = run(capsys, "compare", str(a), str(b), "--json", "--error-map", str(tmp_path / "e.png"))
    m = json.loads(stdout)
    assert code == 0 and m["rmse_255"] == pytest.approx(10.0) and m["psnr"] == pytest.approx(20 * np.log10(25.5))
    assert (tmp_path / "e.png").exists()


@pytest.mark.parametrize(
    "args,message",
    [
        (["render", "MISSING.raw"], "no such file"),
        (["render", "--demo", "nope"], "unknown demo 'nope'"),
        (["render", "--tf", "notacolormap"], "unknown colormap 'notacolormap'"),
        (["render", "--width", "200000", "--height", "200000"], "image 200000x200000 needs about"),
        (["render", "--width", "0"], "render.width"),
        (["render", "--frames", "1000000"], "render.frames: Input should be less than or equal to 10000"),
        (["render", "--vmin", "-1", "--vmax", "1", "--log"], "log scale needs vmin > 0"),
        (["render", "--vmin", "5", "--vmax", "1"], "vmin (5) must be below vmax (1)"),
        (["render", "--device", "cuda:7"], "device 'cuda:7' is not available"),
        (["render", "--opacity", "0:0,1"], "--opacity: each point needs 2 numbers"),
        (["render", "--demo", "bubble", "--renderer", "stochastic", "--pmin", "2"], "render.renderer.p_min"),
        (
            ["render", "--demo", "bubble", "--renderer", "stochastic", "--pmin", "0.5", "--pmax", "0.1"],
            "p_min (0.5) must not exceed p_max (0.1)",
        ),
        (["compare", "MISSING_A.png", "MISSING_B.png"], "no such file"),
        (["info", "MISSING.nii.gz"], "no such file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    if args[0] == "render":
        args = [*args, "-o", str(tmp_path / "x.png")]
    code, _, err = run(capsys, *args)
    assert code == 2
    assert message in err and err.count("\n") == 1 and err.startswith("fieldscope: error: ")
    assert not (tmp_path / "x.png").exists()  # nothing partial is written


def test_bad_files_through_the_cli(tmp_path, capsys):
    raw = data_file("grid/tooth_103x94x161_uint8.raw")
    cut = tmp_path / "tooth_103x94x161_uint8.raw"
    cut.write_bytes(raw.read_bytes()[:5000])
    code, _, err = run(capsys, "render", str(cut), "-o", str(tmp_path / "x.png"))
    assert code == 2 and "truncated" in err
    code, _, err = run(capsys, "render", str(raw), "--field", "pressure", "-o", str(tmp_path / "x.png"))
    assert code == 2 and "no field 'pressure'" in err
    code, _, err = run(capsys, "render", str(raw), "--part", "gas", "-o", str(tmp_path / "x.png"))
    assert code == 2 and "--part gas applies to particle files" in err
    bad = tmp_path / "bad_0x10x10_uint8.raw"
    bad.write_bytes(b"")
    code, _, err = run(capsys, "render", str(bad), "-o", str(tmp_path / "x.png"))
    assert code == 2 and "bad dimensions" in err


def test_console_script_help_and_exit_status(tmp_path):
    exe = [sys.executable, "-m", "fieldscope.cli"]
    for sub in ([], ["render"], ["info"], ["compare"]):
        r = subprocess.run([*exe, *sub, "--help"], capture_output=True, text=True)
        assert r.returncode == 0 and "usage:" in r.stdout
    r = subprocess.run(
        [*exe, "render", str(tmp_path / "none.npy"), "-o", str(tmp_path / "o.png")], capture_output=True, text=True
    )
    assert r.returncode == 2 and r.stderr.strip().endswith("no such file") and r.stdout == ""


def test_hdf5_dataset_through_the_cli_and_its_session(tmp_path, capsys, monkeypatch):
    import h5py

    with h5py.File(tmp_path / "sim.h5", "w") as h5:
        h5.create_dataset("fields/density", data=np.random.default_rng(0).random((12, 10, 8)))
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out" / "d.png"
    code, stdout, err = run(capsys, "render", "sim.h5:/fields/density", "--mode", "mip", "--json", "-o", str(out))
    assert code == 0, err
    assert json.loads(stdout)["field"] == "density"
    assert Scene.load(out).data.path == f"{tmp_path / 'sim.h5'}:/fields/density"
    monkeypatch.chdir(ROOT)
    assert run(capsys, "render", "--session", str(out), "-o", str(tmp_path / "again.png"))[0] == 0
    assert np.array_equal(np.asarray(Image.open(out)), np.asarray(Image.open(tmp_path / "again.png")))


def test_session_with_its_own_file_keeps_its_transfer_function(tmp_path, capsys):
    session = ROOT / "examples" / "sessions" / "vis_male_bone_skin.json"
    ct = data_file("grid/vis_male_128x256x256_uint8.raw")
    out = tmp_path / "h.png"
    code, stdout, _ = run(
        capsys,
        "render",
        str(ct),
        "--session",
        str(session),
        "--frames",
        "1",
        "--width",
        "32",
        "--height",
        "32",
        "--json",
        "-o",
        str(out),
    )
    assert code == 0 and (json.loads(stdout)["vmin"], json.loads(stdout)["vmax"]) == (0.0, 255.0)
    tooth = data_file("grid/tooth_103x94x161_uint8.raw")  # other data: the range is the new data's own
    code, stdout, _ = run(
        capsys,
        "render",
        str(tooth),
        "--session",
        str(session),
        "--frames",
        "1",
        "--width",
        "32",
        "--height",
        "32",
        "--json",
        "-o",
        str(out),
    )
    assert code == 0 and json.loads(stdout)["vmax"] != 255.0


def test_stochastic_bubble_presets_and_their_session(tmp_path, capsys):
    """The issue's commands, small: fast and quality beside the exact image, and --session reproduces."""
    size = ["--width", "64", "--height", "64"]
    images = {}
    for name, extra in (("exact", []), ("fast", ["--preset", "fast"]), ("quality", ["--preset", "quality"])):
        renderer = ["--renderer", "stochastic"] if extra else []
        out = tmp_path / f"{name}.png"
        code, stdout, _ = run(capsys, "render", "--demo", "bubble", *renderer, *extra, *size, "-o", str(out), "--json")
        info = json.loads(stdout)
        assert code == 0 and info["renderer"] == ("stochastic" if extra else "exact")
        images[name] = np.asarray(Image.open(out)).astype(float)
    err = {k: np.sqrt(((images[k] - images["exact"]) ** 2).mean()) for k in ("fast", "quality")}
    assert 0 < err["quality"] < err["fast"] < 12.0, err
    again = tmp_path / "again.png"
    assert run(capsys, "render", "--session", str(tmp_path / "fast.png"), "-o", str(again))[0] == 0
    np.testing.assert_array_equal(np.asarray(Image.open(again)), images["fast"])
    scene = Scene.load(tmp_path / "fast.png")
    assert len(scene.phases) == 2 and scene.render.renderer.p_min == 0.0005
    code, _, _ = run(capsys, "render", "--session", str(tmp_path / "fast.png"), "--preset", "quality", "-o", str(again))
    assert (
        code == 0 and Scene.load(again).render.renderer.p_max == 1.0
    )  # a new preset's probabilities, not the session's


# ---------------------------------------------------------------------------------------------- hardening (issue 14)
SMALL = ["--width", "32", "--height", "32"]


def refused(tmp_path, capsys, args, message) -> str:
    """Run ``args``; assert exit 2, one ``fieldscope: error:`` line naming ``message``, and no file written."""
    before = sorted(tmp_path.rglob("*"))
    code, out, err = run(capsys, *args)
    assert code == 2, err
    assert err.startswith("fieldscope: error: ") and err.count("\n") == 1 and message in err, err
    assert sorted(tmp_path.rglob("*")) == before  # no image, no raw, no session, no .part
    return err


@pytest.mark.parametrize(
    "args,message",
    [
        (["--camera-azimuth", "inf"], "camera.azimuth: Input should be a finite number (got inf)"),
        (["--camera-elevation", "nan"], "camera.elevation: Input should be a finite number"),
        (["--zoom", "inf"], "camera.zoom: Input should be a finite number"),
        (["--fov", "nan"], "camera.fov: Input should be a finite number"),
        (["--mode", "slice", "--slice-position", "nan"], "render.slice_position: Input should be a finite number"),
        (["--step", "inf"], "render.step: Input should be a finite number"),
        (["--vmin", "nan"], "transfer.vmin: Input should be a finite number"),
        (["--unit-distance", "inf"], "transfer.unit_distance: Input should be a finite number"),
        (["--opacity", "0:0,1:nan"], "--opacity: numbers must be finite"),
        (["--gaussian", "0.5:nan:1"], "--gaussian: numbers must be finite"),
        (["--gaussian", "0.5:0:1"], "a gaussian's width must be positive"),
        (["--background", "nan,0,0"], "--background: numbers must be finite"),
        (["--background", "2,0,0"], "render.background.0: Input should be less than or equal to 1"),
    ],
)
def test_non_finite_numbers_are_refused(tmp_path, capsys, args, message):
    refused(
        tmp_path, capsys, ["render", "--demo", "marschner_lobb", *SMALL, *args, "-o", str(tmp_path / "x.png")], message
    )


@pytest.mark.parametrize(
    "camera,message",
    [
        ({"target": [0.0, 0.0, float("nan")]}, "camera.target.2: Input should be a finite number"),
        ({"distance": float("inf")}, "camera.distance: Input should be a finite number"),
        ({"ortho_height": float("nan")}, "camera.ortho_height: Input should be a finite number"),
    ],
)
def test_non_finite_numbers_in_a_session_are_refused(tmp_path, capsys, camera, message):
    session = tmp_path / "s.json"
    session.write_text(json.dumps({"data": {"demo": "marschner_lobb"}, "camera": camera}))  # NaN, Infinity
    refused(tmp_path, capsys, ["render", "--session", str(session), *SMALL, "-o", str(tmp_path / "x.png")], message)


def test_non_finite_numbers_from_the_api_are_one_line_errors():
    import fieldscope as fs
    from fieldscope.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError, match=r"^camera\.azimuth: Input should be a finite number \(got inf\)$"):
        fs.Camera(azimuth=float("inf"))
    with pytest.raises(InvalidParameterError, match=r"^transfer\.opacity\.1\.1: Input should be a finite number"):
        fs.TransferFunction(opacity=[(0.0, 0.0), (1.0, float("nan"))])
    with pytest.raises(InvalidParameterError, match=r"^render\.background\.0: Input should be a finite number"):
        fs.RenderSettings(background=(float("nan"), 0.0, 0.0))
    # pydantic does not check model_copy or assignment: render() checks the scene it is given.
    scene = fs.Scene(data=fs.DataSource(demo="marschner_lobb"), render=fs.RenderSettings(width=16, height=16))
    bad = scene.model_copy(update=dict(camera=scene.camera.model_copy(update=dict(zoom=float("inf")))))
    with pytest.raises(InvalidParameterError, match=r"^camera\.zoom: Input should be a finite number"):
        fs.render(bad, device="cpu")


@pytest.mark.parametrize(
    "session,message",
    [
        ({"version": "abc"}, 'version must be a whole number (got "abc")'),
        ({"version": None}, "version must be a whole number (got null)"),
        ({"version": 0}, "version: Input should be greater than or equal to 1"),
        ([1, 2], "a scene is a JSON object, not list"),
        ({"data": {"demo": "shells", "options": {"bogus": 1}}}, "demo 'shells' option bogus: Extra inputs"),
        ({"data": {"demo": "shells", "options": {"n": 10**6}}}, "demo 'shells' option n: Input should be less"),
    ],
)
def test_bad_sessions_are_refused(tmp_path, capsys, session, message):
    path = tmp_path / "s.json"
    path.write_text(json.dumps(session))
    refused(tmp_path, capsys, ["render", "--session", str(path), *SMALL, "-o", str(tmp_path / "x.png")], message)


def test_outputs_are_checked_before_rendering(tmp_path, capsys):
    render = ["render", "--demo", "marschner_lobb", *SMALL]
    png = str(tmp_path / "x.png")
    missing = tmp_path / "missing"
    refused(tmp_path, capsys, [*render, "--save-raw", str(missing / "r.npy"), "-o", png], "does not exist")
    refused(tmp_path, capsys, [*render, "--save-session", str(missing / "s.json"), "-o", png], "does not exist")
    refused(tmp_path, capsys, [*render, "--save-raw", str(tmp_path / "r.raw"), "-o", png], "must end in .npy")
    (tmp_path / "folder").mkdir()
    refused(tmp_path, capsys, [*render, "-o", str(tmp_path / "folder")], "is a folder")
    err = refused(tmp_path, capsys, [*render, "-o", str(tmp_path / "x.gif")], "unsupported image format ('.gif')")
    assert ".png, .jpg, .jpeg, .tif, .tiff, .webp" in err
    refused(tmp_path, capsys, [*render, "-o", str(tmp_path / "x")], "unsupported image format (no suffix)")
    (tmp_path / "file.png").write_bytes(b"")
    refused(tmp_path, capsys, [*render, "-o", str(tmp_path / "file.png" / "x.png")], "is a file, not a folder")


@pytest.mark.parametrize("suffix,fmt", [(".jpg", "JPEG"), (".tif", "TIFF"), (".webp", "WEBP")])
def test_other_image_formats_are_written_without_the_session(tmp_path, capsys, suffix, fmt):
    out = tmp_path / f"x{suffix}"
    code, stdout, err = run(capsys, "render", "--demo", "marschner_lobb", *SMALL, "--json", "-o", str(out))
    assert code == 0, err
    assert json.loads(stdout)["session_embedded"] is False
    with Image.open(out) as im:
        assert im.format == fmt and im.size == (32, 32)
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no .part left
    code, stdout, _ = run(capsys, "render", "--demo", "marschner_lobb", *SMALL, "-o", str(out))
    assert "no embedded session" in stdout


def test_every_output_is_written_whole(tmp_path, capsys):
    out, raw, session = tmp_path / "new" / "x.png", tmp_path / "x.npy", tmp_path / "x.json"
    args = ["render", "--demo", "marschner_lobb", *SMALL, "--mode", "mip", "--save-raw", str(raw)]
    assert run(capsys, *args, "--save-session", str(session), "-o", str(out))[0] == 0
    assert np.load(raw).shape == (32, 32) and Scene.load(session) == Scene.load(out)
    assert not list(tmp_path.rglob("*.part"))


def test_a_step_no_one_meant_is_refused_with_the_count(tmp_path, capsys):
    ct = data_file("grid/tooth_103x94x161_uint8.raw")
    err = refused(tmp_path, capsys, ["render", str(ct), "--step", "1e-7", "-o", str(tmp_path / "x.png")], "1e-07")
    assert (
        "takes up to 1.72e+09 steps per ray (172 through the data in this view)" in err and "more than 1,000,000" in err
    )


@pytest.mark.parametrize(
    "demo,mode,renderer",
    [
        ("marschner_lobb", "dvr", "grid_march"),
        ("marschner_lobb", "mip", "projection"),
        ("marschner_lobb", "projection", "projection"),
        ("sph_clumps", "dvr", "exact"),
        ("sph_clumps", "dvr", "stochastic"),
        ("sph_clumps", "mip", "resampled"),
        ("voronoi_cloud", "projection", "voronoi-nearest"),
        ("voronoi_cloud", "dvr", "voronoi-linear"),
    ],
)
def test_every_marching_renderer_bounds_its_steps(demo, mode, renderer):
    import fieldscope as fs
    from fieldscope.errors import InvalidParameterError

    options = {"n": 24} if demo == "marschner_lobb" else {"n": 500}
    scene = fs.Scene(
        data=fs.DataSource(demo=demo, options=options),
        render=fs.RenderSettings(mode=mode, renderer=renderer, width=16, height=16, step=1e-9),
    )
    with pytest.raises(InvalidParameterError, match=r"steps per ray .* more than 1,000,000"):
        fs.render(scene, device="cpu")


def test_the_step_bound_counts_the_rays_of_the_view():
    """A long thin slab seen across: 2,000 steps of 1e-3 per ray, although its diagonal is 2e6 steps long."""
    import fieldscope as fs
    from fieldscope.fields import GridField

    slab = GridField(np.ones((2000, 2, 2), np.float32), spacing=(1.0, 1.0, 1.0))
    scene = fs.Scene(
        camera=fs.Camera(projection="ortho", target=(1000.0, 1.0, 1.0), ortho_height=4.0),
        render=fs.RenderSettings(mode="projection", renderer="projection", width=8, height=8, step=1e-3),
    )
    raw = fs.render(scene, field=slab, device="cpu").raw
    assert raw.max() == pytest.approx(2.0, rel=0.05)  # the slab's depth (float32 steps far from the eye)


def _snapshot_with_an_outlier(path, far: float):
    import h5py

    rng = np.random.default_rng(3)
    pos = np.concatenate([rng.normal(0.5, 0.05, (300, 3)), [[far, 0.5, 0.5]]])
    with h5py.File(path, "w") as h5:
        h5.create_group("Header").attrs["MassTable"] = np.zeros(6)
        h5.create_dataset("PartType0/Coordinates", data=pos)
        h5.create_dataset("PartType0/Masses", data=np.ones(len(pos)))
        h5.create_dataset("PartType0/SmoothingLength", data=np.full(len(pos), 0.04))
    return path


def test_a_particle_far_outside_the_rest_is_refused_not_lost(tmp_path, capsys):
    snap = _snapshot_with_an_outlier(tmp_path / "far.hdf5", 1e4)
    message = "1 of 301 particles lie far outside the rest"
    err = refused(tmp_path, capsys, ["resample", str(snap), "--grid", "32", "-o", str(tmp_path / "g.npy")], message)
    assert "would take" in err and "voxels along its longest side" in err
    args = ["render", str(snap), "--renderer", "resampled", "--resample-grid", "32", *SMALL]
    refused(tmp_path, capsys, [*args, "-o", str(tmp_path / "x.png")], message)
    near = _snapshot_with_an_outlier(tmp_path / "near.hdf5", 1.2)  # an ordinary spread: resampled, mass kept
    out = tmp_path / "g.npy"
    code, stdout, _ = run(capsys, "resample", str(near), "--grid", "32", "--json", "-o", str(out))
    assert code == 0 and json.loads(stdout)["mass_grid"] == pytest.approx(301.0, rel=1e-5)


@pytest.mark.parametrize("signum,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_the_render_quietly_and_leaves_nothing(tmp_path, signum, code):
    """A real process: SIGINT/SIGTERM while the frames render exits 128 + the signal, one line, no traceback, no
    image, raw or .part left (the render would take about half a minute)."""
    out, raw = tmp_path / "x.png", tmp_path / "x.npy"
    args = ["render", "--demo", "marschner_lobb", "--width", "256", "--height", "256", "--frames", "400"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "fieldscope.cli", *args, "--save-raw", str(raw), "-o", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env={**os.environ, "FIELDSCOPE_PROGRESS": "1"},  # the bars on a pipe: they say when frames are drawn
    )
    err: list[str] = []
    reader = threading.Thread(target=lambda: err.extend(iter(lambda: proc.stderr.read(1), "")))
    reader.start()
    deadline = time.monotonic() + 60
    while "frames" not in "".join(err) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # the progress bar: frames are being drawn
    time.sleep(0.3)
    proc.send_signal(signum)
    assert proc.wait(timeout=30) == code
    reader.join()
    text = "".join(err)
    assert "Traceback" not in text
    assert text.rstrip().splitlines()[-1] == f"fieldscope: interrupted ({signal.Signals(signum).name})"
    assert list(tmp_path.iterdir()) == []


def test_help_states_the_miss_convention_and_the_formats():
    import re

    from fieldscope.cli import build_parser

    sub = next(a for a in build_parser()._subparsers._group_actions if a.dest == "command")
    text = re.sub(r"\s+", " ", sub.choices["render"].format_help())
    assert "projection (line integral along each ray; 0 where a ray misses the data, for every field kind" in text
    assert "mip (largest value along each ray; NaN" in text
    assert "0 where a ray misses, so sum x pixel area is the integral in view" in text
    assert ".jpg/.jpeg, .tif/.tiff, .webp (pixels only: no embedded session" in text
    assert "more than 10^6 steps" in text


def test_a_reader_that_goes_away_ends_the_command_quietly():
    """`fieldscope info f | head -1`: once the reader has gone, the command exits as SIGPIPE would (141), with no
    traceback."""
    cmd = [sys.executable, "-m", "fieldscope.cli", "info", str(data_file("sph/swift_MW_galaxy.hdf5"))]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader leaves before the first line is written
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 141 and err == b""


def test_renderers_lists_every_renderer_with_its_kinds_modes_and_options(capsys):
    from fieldscope.render import renderers

    code, out, _ = run(capsys, "renderers")
    assert code == 0 and all(name in out for name in renderers.names())
    code, out, _ = run(capsys, "renderers", "--json")
    rows = {row["name"]: row for row in json.loads(out)}
    assert rows["psea"]["kinds"] == ["sheet"] and rows["psea"]["converts"] == ["sph"]
    assert rows["psea"]["options"] == {"k": 16, "voxel_slices": 254, "lod": True, "cull": True}
    assert rows["voronoi-nearest"]["modes"] == ["dvr", "mip", "projection", "slice"]


def test_renderer_flags_come_from_the_registry_and_pick_their_renderer(tmp_path, capsys):
    out = tmp_path / "s.png"
    common = ["render", "--demo", "sheet", "--width", "24", "--height", "24", "-o", str(out)]
    code, _, _ = run(capsys, *common, "--k", "4", "--lod", "off")  # psea's options: psea draws it
    assert code == 0 and Scene.load(out).render.renderer.model_dump() == {
        "name": "psea", "k": 4, "voxel_slices": 254, "lod": False, "cull": True,
    }  # fmt: skip
    code, _, _ = run(capsys, "render", "--session", str(out), "--voxel-slices", "64", "-o", str(out))
    assert code == 0 and (Scene.load(out).render.renderer.k, Scene.load(out).render.renderer.voxel_slices) == (4, 64)
    code, _, err = run(capsys, *common, "--renderer", "psea-exact", "--k", "4")
    assert code == 2 and "--k is an option of psea, not of renderer 'psea-exact'" in err
    code, _, err = run(capsys, *common, "--k", "4", "--pmin", "0.1")
    assert code == 2 and "options of different renderers" in err
    help_text = build_parser_help()
    assert "--voxel-slices" in help_text and "psea: events kept per pixel in the k-buffer" in help_text


def build_parser_help() -> str:
    from fieldscope.cli import build_parser

    render = next(a for a in build_parser()._subparsers._group_actions[0].choices.values() if a.prog.endswith("render"))
    return render.format_help()


def test_json_total_seconds_is_the_whole_command(tmp_path, capsys):
    """``total_seconds``: as a process, from its start (imports and loading included) to the written file."""
    out = tmp_path / "t.png"
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "fieldscope.cli", "render", "--demo", "shells", "--width", "32", "--height", "32",
         "--json", "-o", str(out)], capture_output=True, text=True, check=True,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    info = json.loads(r.stdout)
    assert info["seconds"] + info["load_seconds"] < info["total_seconds"] <= wall
    assert info["total_seconds"] > 0.2  # the interpreter and fieldscope's imports are in it
    from fieldscope.cli_render import process_age

    code, stdout, _ = run(
        capsys, "render", "--demo", "shells", "--width", "32", "--height", "32", "--json", "-o", str(out)
    )
    inside = json.loads(stdout)  # called with arguments (from Python): from the call, not from this process's start
    assert code == 0 and inside["seconds"] + inside["load_seconds"] < inside["total_seconds"] < process_age() - 0.5

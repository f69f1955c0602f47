"""Sessions: JSON round trip, PNG embedding, and bit-identical re-rendering."""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.errors import DataError, InvalidParameterError
from fieldscope.render.film import read_image

from .conftest import data_file


def test_scene_json_round_trip(tmp_path):
    scene = fs.Scene(
        data=fs.DataSource(demo="marschner_lobb"),
        transfer=fs.TransferFunction(colormap="viridis", gaussians=[(0.5, 0.05, 2.0)], scale="log", vmin=0.1, vmax=1),
        camera=fs.Camera(azimuth=33, elevation=-12, zoom=1.5, up="+z"),
        render=fs.RenderSettings(width=64, height=48, frames=3, seed=9, mode="dvr"),
    )
    path = scene.save(tmp_path / "s.json")
    assert fs.Scene.load(path) == scene


def test_session_reproduces_the_image_bit_for_bit(tmp_path, device):
    ct = data_file("grid/vis_male_128x256x256_uint8.raw")
    scene = fs.Scene(
        data=fs.DataSource(path=str(ct)),
        camera=fs.Camera(up="-z", azimuth=60),
        render=fs.RenderSettings(width=64, height=64, frames=2),
    )
    first = fs.render(scene, device=device)
    png = first.save(tmp_path / "head.png")
    again = fs.render(fs.Scene.load(png), device=device)
    assert again.raw.tobytes() == first.raw.tobytes()
    assert again.scene == first.scene
    json_path = first.scene.save(tmp_path / "head.json")
    third = fs.render(fs.Scene.load(json_path), device=device)
    assert third.raw.tobytes() == first.raw.tobytes()
    np.testing.assert_array_equal(read_image(png), first.rgb8())


def test_resolved_scene_is_a_fixed_point():
    field = fs.load(data_file("grid/tooth_103x94x161_uint8.raw"))
    once = fs.Scene(render=fs.RenderSettings(mode="slice", slice_axis="y")).resolved(field)
    assert once.resolved(field) == once
    assert once.camera.elevation == 90 and once.transfer.vmin is not None


def test_bad_sessions_are_clear_errors(tmp_path):
    (tmp_path / "bad.json").write_text("{ not json")
    with pytest.raises(DataError, match="not valid JSON"):
        fs.Scene.load(tmp_path / "bad.json")
    (tmp_path / "wrong.json").write_text('{"render": {"width": -3}}')
    with pytest.raises(InvalidParameterError, match="render.width"):
        fs.Scene.load(tmp_path / "wrong.json")
    with pytest.raises(DataError, match="no such session"):
        fs.Scene.load(tmp_path / "missing.json")


def test_session_versions_must_be_whole_numbers(tmp_path):
    for version, message in (('"abc"', 'version must be a whole number \\(got "abc"\\)'), ("null", "got null")):
        (tmp_path / "v.json").write_text(f'{{"version": {version}}}')
        with pytest.raises(InvalidParameterError, match=message):
            fs.Scene.load(tmp_path / "v.json")
    (tmp_path / "v.json").write_text('{"version": 99}')
    with pytest.raises(DataError, match="scene version 99 is newer"):
        fs.Scene.load(tmp_path / "v.json")
    with pytest.raises(DataError, match="not a folder"):
        fs.Scene.load(tmp_path)


def test_scenes_hold_only_finite_numbers(tmp_path):
    (tmp_path / "nan.json").write_text('{"transfer": {"gaussians": [[0.5, NaN, 1.0]]}}')
    with pytest.raises(InvalidParameterError, match=r"transfer\.gaussians\.0\.1: Input should be a finite number"):
        fs.Scene.load(tmp_path / "nan.json")
    scene = fs.Scene()
    scene.render.slice_position = float("nan")  # assignment is not validated; checked() and render() are
    with pytest.raises(InvalidParameterError, match=r"^render\.slice_position: Input should be a finite number"):
        fs.Scene.checked(scene)


def test_a_session_with_unknown_demo_options_is_refused():
    scene = fs.Scene(data=fs.DataSource(demo="sph_clumps", options={"n": 100, "radius": 2}))
    with pytest.raises(InvalidParameterError, match="demo 'sph_clumps' option radius: Extra inputs"):
        fs.render(scene, device="cpu")


def test_saving_into_a_missing_folder_is_one_line(tmp_path):
    with pytest.raises(DataError, match=r"s\.json: cannot write \(No such file or directory\)"):
        fs.Scene().save(tmp_path / "missing" / "s.json")
    assert list(tmp_path.iterdir()) == []


def test_a_relative_data_path_is_found_beside_the_session_or_else_in_the_working_directory(tmp_path, monkeypatch):
    """The explorer saves data paths relative to its root; a session downloaded elsewhere still opens from the
    data folder, while one beside its data keeps working from anywhere."""
    data = tmp_path / "data"
    data.mkdir()
    np.save(data / "cube.npy", np.ones((4, 4, 4), np.float32))
    downloads = tmp_path / "downloads"
    downloads.mkdir()
    text = fs.Scene(data=fs.DataSource(path="cube.npy")).to_json()
    (downloads / "s.json").write_text(text)
    (data / "s.json").write_text(text)
    monkeypatch.chdir(data)
    assert fs.Scene.load(downloads / "s.json").data.path == str((data / "cube.npy").resolve())
    monkeypatch.chdir(downloads)
    assert fs.Scene.load(data / "s.json").data.path == str((data / "cube.npy").resolve())
    # Found nowhere: the path beside the session, which the reader then names as missing.
    assert fs.Scene.load(downloads / "s.json").data.path == str((downloads / "cube.npy").resolve())


def test_renderer_options_are_the_renderers_own_tagged_by_name():
    r = fs.RenderSettings(renderer={"name": "psea", "k": 8})
    assert (r.renderer.name, r.renderer.k, r.renderer.voxel_slices) == ("psea", 8, 254)
    assert fs.RenderSettings(renderer="stochastic").renderer.sampling == "importance"  # a name alone
    assert fs.RenderSettings.model_validate_json(r.model_dump_json()) == r
    with pytest.raises(InvalidParameterError, match="unknown renderer 'nope'"):
        fs.RenderSettings(renderer="nope")
    with pytest.raises(InvalidParameterError, match="render.renderer"):
        fs.RenderSettings(renderer={"name": "grid_march", "k": 8})  # psea's option, not the grid's
    with pytest.raises(InvalidParameterError, match="render.renderer.k"):
        fs.RenderSettings(renderer={"name": "psea", "k": 0})


def test_sessions_written_with_flat_renderer_options_still_load():
    """Before renderer plugins, every option sat in render itself (and sessions stored all of them)."""
    old = {
        "mode": "dvr", "renderer": "psea", "preset": "quality", "width": 64, "height": 64, "sampling": "importance",
        "p_min": None, "p_max": None, "skip_empty": True, "resample_grid": 256, "k": 32, "voxel_slices": 128,
        "lod": False, "cull": True,
    }  # fmt: skip
    r = fs.Scene.checked({"render": old}).render
    assert r.renderer.model_dump() == {"name": "psea", "k": 32, "voxel_slices": 128, "lod": False, "cull": True}
    auto = fs.Scene.checked({"render": {**old, "renderer": None, "k": 16, "voxel_slices": 256, "lod": True}})
    assert auto.render.renderer is None  # the defaults then are the defaults now: the default renderer
    grid = fs.Scene.checked({"render": {"renderer": None, "skip_empty": False}}).render.renderer
    assert grid.model_dump() == {"name": "grid_march", "skip_empty": False}  # the one renderer with the option
    stochastic = fs.Scene.checked({"render": {"renderer": "stochastic", "p_min": 0.01, "p_max": 0.5}}).render
    assert (stochastic.renderer.p_min, stochastic.renderer.p_max) == (0.01, 0.5)

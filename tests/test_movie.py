"""``fieldscope movie`` (issue 20): MP4s read back with imageio, resuming a killed run, time series in header
order, frames spread over processes, stochastic frames that do not flicker, and one-line refusals."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
from PIL import Image

from fieldscope.cli import main
from fieldscope.movie import snapshot_order

from .conftest import data_file

SMALL = ["--width", "48", "--height", "32", "--no-progress"]


def frames_of(folder: Path) -> list[np.ndarray]:
    return [np.asarray(Image.open(p).convert("RGB")) for p in sorted(folder.glob("frame_*.png"))]


def test_an_orbit_movie_reads_back_with_its_frames_size_and_rate(tmp_path, capsys):
    out = tmp_path / "orbit.mp4"
    args = ["movie", "--demo", "marschner_lobb", "--path", "orbit", "--frames", "6", "--fps", "12", *SMALL]
    assert main([*args, "--json", "-o", str(out)]) == 0
    facts = json.loads(capsys.readouterr().out)
    assert facts["frames"] == 6 and facts["drawn"] == 6 and facts["frames_dir"] is None
    reader = imageio.get_reader(out, format="FFMPEG")
    frames = [f for f in reader]
    assert len(frames) == 6 and frames[0].shape == (32, 48, 3)
    assert reader.get_meta_data()["fps"] == pytest.approx(12)
    reader.close()
    assert not (tmp_path / "orbit_frames").exists()  # the working frames are removed once encoded
    assert not np.allclose(frames[0], frames[3], atol=8)  # the camera moved


def test_a_killed_movie_resumes_to_the_same_frames(tmp_path):
    """A real kill part way: the frames written are kept, and --resume draws only the rest, the same frames
    a run never stopped draws."""
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    args = ["movie", "--demo", "shells", "--path", "orbit", "--frames", "60", "--width", "96", "--height", "64"]
    args += ["--no-progress"]
    assert main([*args, "--frames-dir", str(whole), "-o", str(tmp_path / "whole.mp4")]) == 0
    command = [sys.executable, "-m", "fieldscope.cli", *args, "--frames-dir", str(cut), "-o", str(tmp_path / "c.mp4")]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**os.environ})
    deadline = time.monotonic() + 120
    while len(list(cut.glob("frame_*.png"))) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.kill()
    proc.wait()
    kept = len(list(cut.glob("frame_*.png")))
    assert 2 <= kept < 60 and not list(cut.glob("*.part"))  # no half-written frame under a frame's name
    assert not (tmp_path / "c.mp4").exists()
    assert main([*args, "--frames-dir", str(cut), "--resume", "--json", "-o", str(tmp_path / "c.mp4")]) == 0
    for a, b in zip(frames_of(whole), frames_of(cut), strict=True):
        np.testing.assert_array_equal(a, b)
    assert len(frames_of(cut)) == 60 and (tmp_path / "c.mp4").exists()


def test_resume_redraws_frames_drawn_for_another_movie(tmp_path, capsys):
    folder = tmp_path / "frames"
    base = ["movie", "--demo", "shells", "--path", "orbit", "--frames", "3", *SMALL, "--frames-dir", str(folder)]
    assert main([*base, "-o", str(tmp_path / "a.mp4")]) == 0
    capsys.readouterr()
    assert main([*base, "--resume", "--json", "-o", str(tmp_path / "b.mp4")]) == 0
    assert json.loads(capsys.readouterr().out)["kept"] == 3
    assert main([*base, "--elevation", "40", "--resume", "--json", "-o", str(tmp_path / "c.mp4")]) == 0
    assert json.loads(capsys.readouterr().out)["kept"] == 0  # another path: every frame drawn again


def test_a_time_series_is_ordered_by_header_time_not_by_name(tmp_path, capsys):
    early = data_file("darkmatter/arepo_dm_L50n32_snap_004.hdf5")  # z = 2
    late = data_file("darkmatter/arepo_dm_L50n32_snap_007.hdf5")  # z = 0
    (tmp_path / "snap_a.hdf5").symlink_to(late)  # the names sort the other way
    (tmp_path / "snap_b.hdf5").symlink_to(early)
    order = snapshot_order([tmp_path / "snap_a.hdf5", tmp_path / "snap_b.hdf5"])
    assert [p.name for p, _, _ in order] == ["snap_b.hdf5", "snap_a.hdf5"]
    assert [label for _, _, label in order] == ["z = 2.00", "z = 0.00"]
    folder = tmp_path / "frames"
    args = ["movie", str(tmp_path / "snap_*.hdf5"), "--part", "dm", "--mode", "projection", "--path", "orbit",
            "--frames-per-snapshot", "2", "--frames-dir", str(folder), *SMALL, "--json"]  # fmt: skip
    assert main([*args, "-o", str(tmp_path / "series.mp4")]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 4
    import fieldscope as fs

    sessions = [fs.Scene.load(p) for p in sorted(folder.glob("frame_*.png"))]
    assert [Path(s.data.path).name for s in sessions] == ["snap_b.hdf5"] * 2 + ["snap_a.hdf5"] * 2
    assert len({s.camera.azimuth for s in sessions}) == 4  # the camera moves on while a snapshot holds
    assert len({(s.transfer.vmin, s.transfer.vmax) for s in sessions}) == 1  # one range: the last snapshot's


def test_frames_over_two_processes_are_the_frames_of_one(tmp_path):
    args = ["movie", "--demo", "marschner_lobb", "--path", "orbit", "--frames", "4", *SMALL]
    assert main([*args, "--frames-dir", str(tmp_path / "one"), "-o", str(tmp_path / "one.mp4")]) == 0
    assert main([*args, "--jobs", "2", "--frames-dir", str(tmp_path / "two"), "-o", str(tmp_path / "two.mp4")]) == 0
    for a, b in zip(frames_of(tmp_path / "one"), frames_of(tmp_path / "two"), strict=True):
        np.testing.assert_array_equal(a, b)


def test_stochastic_frames_keep_their_random_streams(tmp_path):
    """A camera that does not move (a zoom from 1 to 1) draws the same stochastic frame every time: the
    noise is fixed per pixel, so a moving camera's noise does not flicker either."""
    folder = tmp_path / "frames"
    args = ["movie", "--demo", "bubble", "--renderer", "stochastic", "--preset", "fast", "--path", "zoom",
            "--zoom-to", "1", "--frames", "3", *SMALL, "--frames-dir", str(folder)]  # fmt: skip
    args += ["-o", str(tmp_path / "s.mp4")]
    assert main(args) == 0
    frames = frames_of(folder)
    assert len(frames) == 3 and frames[0].std() > 0
    for f in frames[1:]:
        np.testing.assert_array_equal(f, frames[0])


def test_bad_movies_are_refused_in_one_line(tmp_path, capsys):
    base = ["movie", "--demo", "shells", "--frames", "2", "--no-progress"]
    for extra, words in (
        (["--width", "33", "-o", str(tmp_path / "m.mp4")], "even width and height"),
        (["-o", str(tmp_path / "m.gif")], "written as .mp4"),
        (["--jobs", "0", "-o", str(tmp_path / "m.mp4")], "--jobs must be at least 1"),
        (["--path", "keyframes", "-o", str(tmp_path / "m.mp4")], "no keyframes"),
        (["--path", "flythrough", "--through", "0,0,0", "-o", str(tmp_path / "m.mp4")], "at least 2 points"),
        (["--frames-per-snapshot", "0", "-o", str(tmp_path / "m.mp4")], "at least 1"),
    ):
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err, err
        assert not (tmp_path / "m.mp4").exists()
    assert main(["movie", str(tmp_path / "none_*.hdf5"), "-o", str(tmp_path / "m.mp4")]) == 2
    assert "a time series needs two or more" in capsys.readouterr().err


def test_a_movie_frame_is_the_render_of_its_session(tmp_path):
    """Each frame embeds its resolved scene, which redraws it exactly (the range and framing fixed for the
    movie are those a render of the drawn field takes: dark matter as a sheet here)."""
    import fieldscope as fs

    data = data_file("darkmatter/arepo_dm_L50n32_snap_007.hdf5")
    folder = tmp_path / "frames"
    args = ["movie", str(data), "--part", "dm", "--renderer", "psea", "--log", "--path", "orbit", "--frames", "2",
            *SMALL, "--frames-dir", str(folder), "-o", str(tmp_path / "m.mp4")]  # fmt: skip
    assert main(args) == 0
    for png in sorted(folder.glob("frame_*.png")):
        again = fs.render(fs.Scene.load(png), device="cpu").rgb8()
        np.testing.assert_array_equal(again, np.asarray(Image.open(png).convert("RGB")))
    source = fs.DataSource(path=str(data), part="dm")
    settings = fs.RenderSettings(renderer="psea", width=48, height=32)
    single = fs.render(fs.Scene(data=source, transfer=fs.TransferFunction(scale="log"), render=settings), device="cpu")
    first = fs.Scene.load(folder / "frame_000000.png")
    assert (first.transfer.vmin, first.transfer.vmax) == (single.scene.transfer.vmin, single.scene.transfer.vmax)
    assert first.camera.distance == pytest.approx(single.scene.camera.distance)

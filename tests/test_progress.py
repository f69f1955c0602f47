"""Progress of long work: stages, their sinks (bars, status lines, timings), and where the library and the
command line report them."""

from __future__ import annotations

import io
import json
import threading
import time

import h5py
import numpy as np
import pytest

import fieldscope as fs
from fieldscope import progress
from fieldscope.cli import main

from .conftest import data_file


def test_timings_add_up_each_stage_by_name_nested_ones_too():
    timings = progress.Timings()
    with progress.reporting(timings):
        with progress.stage("read"):
            with progress.stage("smoothing lengths"):
                time.sleep(0.02)
        with progress.stage("read"):
            time.sleep(0.01)
    assert list(timings.seconds) == ["smoothing lengths", "read"]
    assert timings.seconds["smoothing lengths"] >= 0.02 and timings.seconds["read"] >= 0.03
    assert timings.seconds["read"] < 1.0


def test_stages_report_only_inside_reporting_and_only_in_their_own_thread():
    mine, theirs = progress.Timings(), progress.Timings()

    def other() -> None:
        with progress.stage("mesh"):  # nobody listens here
            pass
        with progress.reporting(theirs), progress.stage("cell table"):
            pass

    with progress.reporting(mine):
        worker = threading.Thread(target=other)
        worker.start()
        worker.join()
        with progress.stage("importance"):
            pass
    with progress.stage("resample"):  # after the block: nobody listens
        pass
    assert list(mine.seconds) == ["importance"] and list(theirs.seconds) == ["cell table"]


def test_a_stage_counts_its_steps_and_code_inside_finds_it():
    with progress.stage("read", what="snap.hdf5") as s:
        progress.current().extend(3)
        progress.current().update(2)
    assert (s.label, s.total, s.done) == ("read snap.hdf5", 3, 2)
    progress.current().update()  # none open: counts for nobody, and says nothing


def test_bars_show_stages_longer_than_the_delay_and_nothing_else():
    out = io.StringIO()
    with progress.reporting(progress.Bars(out, delay=0.2)):
        with progress.stage("quick"):
            pass
        with progress.stage("mesh"):  # no steps: the bar shows the time going by
            time.sleep(1.2)
        with progress.stage("read", total=4, what="x.npy") as s:
            s.update(4)
    text = out.getvalue()
    assert "quick" not in text and "read" not in text
    assert "mesh: 00:01" in text


def test_bars_with_no_delay_draw_a_stage_at_once_with_its_steps():
    out = io.StringIO()
    with progress.reporting(progress.Bars(out, delay=0)):
        with progress.stage("read", total=4, what="x.npy") as s:
            s.update(1)
    assert "read x.npy:   0%" in out.getvalue()


def test_status_lines_name_the_stage_and_its_steps_as_they_move():
    sent = []
    with progress.reporting(progress.Status(lambda *m: sent.append(m), delay=0)):
        with progress.stage("read", total=2, what="snap.hdf5") as s:
            time.sleep(0.4)  # a tick: nothing moved, nothing sent
            s.update(2)
            time.sleep(0.4)
    assert sent == [("read snap.hdf5…", 0, 2), ("read snap.hdf5…", 2, 2)]


@pytest.mark.parametrize(
    ("env", "tty", "wanted"), [("1", False, True), ("0", True, False), ("", True, True), ("", False, False)]
)
def test_the_command_line_draws_bars_on_a_terminal_unless_told(monkeypatch, env, tty, wanted):
    monkeypatch.setenv("FIELDSCOPE_PROGRESS", env)

    class Stream(io.StringIO):
        def isatty(self) -> bool:
            return tty

    assert progress.bars_wanted(Stream()) is wanted


def test_a_render_reports_reading_and_preparation_by_name(tmp_path):
    np.save(tmp_path / "cube.npy", np.ones((8, 8, 8), np.float32))
    timings = progress.Timings()
    with progress.reporting(timings):
        fs.render(fs.Scene(data=fs.DataSource(path=str(tmp_path / "cube.npy")), render=fs.RenderSettings(
            mode="projection", width=8, height=8)), device="cpu")  # fmt: skip
        scene = fs.Scene(data=fs.DataSource(demo="voronoi_cloud", options={"n": 300}),
                         render=fs.RenderSettings(mode="projection", width=8, height=8, frames=2))  # fmt: skip
        fs.render(scene, device="cpu")
    assert {"read", "mesh", "frames"} <= set(timings.seconds), timings.seconds


def test_reading_a_snapshot_counts_its_datasets():
    path = data_file("sph/swift_cosmo_zoom_small.hdf5")
    seen = []

    class Last(progress.Sink):
        def end(self, s, seconds):
            seen.append((s.label, s.done, s.total))

    with progress.reporting(Last()):
        fs.load(path)
    with h5py.File(path) as h5:
        datasets = len(h5["PartType0"])
    assert ("read swift_cosmo_zoom_small.hdf5", datasets, datasets) in seen


def _render(capsys, tmp_path, name: str, *flags) -> tuple[dict, str]:
    np.save(tmp_path / f"{name}.npy", np.ones((6, 6, 6), np.float32))  # a file not yet read by this process
    code = main(["render", str(tmp_path / f"{name}.npy"), "--mode", "projection", "--width", "8", "--height", "8",
                 "--json", "-o", str(tmp_path / f"{name}.png"), *flags])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out), err


def test_the_command_line_bar_is_on_stderr_when_forced_and_off_otherwise(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(progress, "BAR_DELAY", 0.0)
    monkeypatch.delenv("FIELDSCOPE_PROGRESS", raising=False)
    facts, err = _render(capsys, tmp_path, "plain")  # stderr is not a terminal here
    assert err == "" and facts["stages"]["read"] > 0
    monkeypatch.setenv("FIELDSCOPE_PROGRESS", "1")
    facts, err = _render(capsys, tmp_path, "forced")
    assert "read forced.npy" in err and set(facts["stages"]) == {"read"}
    _, err = _render(capsys, tmp_path, "quiet", "--no-progress")
    assert err == ""

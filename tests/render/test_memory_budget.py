"""The host memory budget (``--memory-budget``, ``FIELDSCOPE_MEMORY_BUDGET``): sizes parse in binary units,
every memory check counts what the process already holds against it, and what does not fit is refused in
one line, before the file is read, with exit status 2 from the command line."""

from __future__ import annotations

import pytest

from fieldscope.errors import InvalidParameterError, ResourceError
from fieldscope.render import memory


@pytest.mark.parametrize(
    "text, size",
    [("4096", 4096), ("800M", 800 << 20), ("2.5G", int(2.5 * 2**30)), ("3 GiB", 3 << 30), ("1t", 1 << 40)],
)
def test_sizes_parse_in_binary_units(text, size):
    assert memory.parse_size(text) == size


@pytest.mark.parametrize("text", ["", "-1G", "0", "2X", "lots", "1G\n2G"])
def test_a_bad_size_is_one_line(text):
    with pytest.raises(InvalidParameterError) as e:
        memory.parse_size(text)
    assert "\n" not in str(e.value) and "2.5G" in str(e.value)


def test_the_budget_counts_what_the_process_holds(monkeypatch):
    monkeypatch.setattr(memory, "_free_host_bytes", lambda: 64 << 30)
    monkeypatch.setattr(memory, "_resident_bytes", lambda: 700 << 20)
    monkeypatch.delenv(memory.BUDGET_VARIABLE, raising=False)
    assert memory.available_bytes("cpu") == 64 << 30
    monkeypatch.setenv(memory.BUDGET_VARIABLE, "1G")
    assert memory.available_bytes("cpu") == (1 << 30) - (700 << 20)
    memory.check_memory(300 << 20, "cpu", "a small upload")
    with pytest.raises(ResourceError) as e:
        memory.check_memory(400 << 20, "cpu", "the projection's particles")
    message = str(e.value)
    assert "\n" not in message and "FIELDSCOPE_MEMORY_BUDGET=1G" in message and "mpirun" in message
    monkeypatch.setattr(memory, "_resident_bytes", lambda: 2 << 30)  # already over: nothing more fits
    assert memory.available_bytes("cpu") == 0


def test_the_command_line_refuses_a_read_past_the_budget(tmp_path, capsys, monkeypatch):
    """A snapshot whose datasets (20,000 particles: 560 kB) would not fit in what the budget leaves (the
    process's own resident memory taken as none, so the small image fits): refused before it is read."""
    from fieldscope.cli import main

    from ..io._snapshots import write_snapshot

    monkeypatch.setattr(memory, "_resident_bytes", lambda: 0)
    monkeypatch.setenv(memory.BUDGET_VARIABLE, "")  # none; and what the command sets is undone afterwards
    path = tmp_path / "snap.hdf5"
    write_snapshot(path, 20_000, seed=3)
    out = tmp_path / "x.png"
    small = ["--width", "16", "--height", "16", "-o", str(out), "--no-progress"]
    assert main(["render", str(path), "--memory-budget", "200K", *small]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "reading snap.hdf5" in err[0] and "FIELDSCOPE_MEMORY_BUDGET=200K" in err[0], err
    assert not out.exists()
    assert main(["render", str(path), "--memory-budget", "lots", "-o", str(out)]) == 2
    assert "'lots'" in capsys.readouterr().err


def test_no_budget_is_left_behind(monkeypatch):
    """The command line's budget is the process's: the test above does not leak it into the next one."""
    assert memory.memory_budget() is None


def test_a_bad_budget_in_the_environment_names_the_variable(monkeypatch, capsys, tmp_path):
    from fieldscope.cli import main

    monkeypatch.setenv(memory.BUDGET_VARIABLE, "bogus")
    out = tmp_path / "x.png"
    assert main(["render", "--demo", "shells", "--width", "8", "--height", "8", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "FIELDSCOPE_MEMORY_BUDGET: memory size 'bogus'" in err[0]
    assert not out.exists()

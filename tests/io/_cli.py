"""The CLI contract for malformed files: exit 2, one line on stderr naming the file and the problem, no output."""

from __future__ import annotations


def refused_by_the_cli(tmp_path, capsys, path, *words):
    """``fieldscope info`` and ``render`` of ``path``: exit 2, one stderr line naming the problem, no output."""
    from fieldscope.cli import main

    out = tmp_path / "out.png"
    for args in (["info", str(path)], ["render", str(path), "-o", str(out), "--width", "16", "--height", "16"]):
        code = main(args)
        err = capsys.readouterr().err
        assert code == 2, (args, err)
        assert err.startswith("fieldscope: error: ") and err.count("\n") == 1, err
        for word in (str(path), *words):
            assert word in err, (word, err)
        assert not out.exists() and not list(tmp_path.glob("*.part"))
    return err

"""Film output: image formats by suffix, and files written whole or not at all."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from fieldscope.errors import InvalidParameterError
from fieldscope.render.film import SCENE_KEY, atomic_write, image_format, write_png


def test_a_write_stopped_part_way_leaves_nothing(tmp_path):
    target = tmp_path / "x.npy"

    def interrupted(tmp):
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt  # what Ctrl-C raises in the middle of the write

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, interrupted)
    assert list(tmp_path.iterdir()) == []


def test_formats_by_suffix(tmp_path):
    rgb = np.zeros((4, 6, 3), np.uint8)
    write_png(tmp_path / "a.png", rgb, '{"version": 1}')
    write_png(tmp_path / "a.TIFF", rgb, '{"version": 1}')
    with Image.open(tmp_path / "a.png") as im:
        assert im.format == "PNG" and SCENE_KEY in im.text
    with Image.open(tmp_path / "a.TIFF") as im:
        assert im.format == "TIFF" and im.size == (6, 4)
    assert image_format("b.JPEG") == "JPEG"
    with pytest.raises(InvalidParameterError, match=r"unsupported image format \('\.bmp'\); use \.png"):
        write_png(tmp_path / "a.bmp", rgb)
    (tmp_path / "dir.png").mkdir()
    with pytest.raises(InvalidParameterError, match="is a folder"):
        write_png(tmp_path / "dir.png", rgb)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.TIFF", "a.png", "dir.png"]

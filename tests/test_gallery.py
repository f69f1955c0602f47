"""The README's promise: every gallery PNG with an embedded session redraws from it bit for bit (on the CPU)."""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.errors import DataError
from fieldscope.render.film import read_image, read_png_scene

from .conftest import REQUIRE_DATA, ROOT


def _sessions() -> list[str]:
    names = []
    for png in sorted((ROOT / "docs" / "gallery").glob("*.png")):
        try:
            read_png_scene(png)
        except DataError:  # composites of several renders (comparisons, strips, the explorer) carry none
            continue
        names.append(png.stem)
    return names


def test_the_gallery_has_sessions():
    assert len(_sessions()) >= 9


@pytest.mark.parametrize("name", _sessions())
def test_a_gallery_image_redraws_bit_for_bit_from_its_session(name):
    png = ROOT / "docs" / "gallery" / f"{name}.png"
    scene = fs.Scene.load(png)
    if scene.data.path is not None:
        source = fs.io.split_dataset_path(scene.data.path)[0]
        if not source.exists():
            (pytest.fail if REQUIRE_DATA else pytest.skip)(f"shared data file missing: {source}")
    redrawn = fs.render(scene, device="cpu").rgb8()
    np.testing.assert_array_equal(redrawn, np.asarray(read_image(png))[..., :3])

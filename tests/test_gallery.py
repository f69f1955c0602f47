"""The README's promise: a gallery PNG's embedded session redraws it bit for bit (on the CPU that made it)."""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.render.film import read_image

from .conftest import REQUIRE_DATA, ROOT

#: Gallery images that redraw in about a second here (the others take longer, or are composites without one
#: session); the SPH projections among them sum per-worker copies, which must add up the same every run.
QUICK = ["arepo_box_projection", "colin27_slice", "gadget2_projection", "headsq_mip", "tooth_dvr", "vis_male_dvr"]


@pytest.mark.parametrize("name", QUICK)
def test_a_gallery_image_redraws_bit_for_bit_from_its_session(name):
    png = ROOT / "docs" / "gallery" / f"{name}.png"
    scene = fs.Scene.load(png)
    source = fs.io.split_dataset_path(scene.data.path)[0]
    if not source.exists():
        (pytest.fail if REQUIRE_DATA else pytest.skip)(f"shared data file missing: {source}")
    redrawn = fs.render(scene, device="cpu").rgb8()
    np.testing.assert_array_equal(redrawn, np.asarray(read_image(png))[..., :3])

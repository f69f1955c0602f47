"""Every renderer asks ``cancel`` between rounds of its launches (the explorer drops a stale frame at once)."""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope import datasets
from fieldscope import device as devices

ORTHO = fs.Camera(projection="ortho")

#: (field maker, renderer, mode, camera, extra render settings) of every renderer and mode.
CASES = {
    "grid dvr": ("grid", None, "dvr", None, {}),
    "grid mip": ("grid", None, "mip", None, {}),
    "grid projection": ("grid", None, "projection", None, {}),
    "grid slice": ("grid", None, "slice", None, {}),
    "sph exact": ("sph", "exact", "dvr", None, {}),
    "sph stochastic": ("sph", "stochastic", "dvr", None, {}),
    "sph projection": ("sph", "exact", "projection", ORTHO, {}),
    "sph resampled": ("sph", "resampled", "dvr", None, {"resample_grid": 16}),
    "voronoi walk": ("voronoi", "voronoi-walk", "dvr", None, {}),
    "voronoi nearest": ("voronoi", "voronoi-nearest", "dvr", None, {}),
    "voronoi linear": ("voronoi", "voronoi-linear", "dvr", None, {}),
    "psea dvr": ("sheet", "psea", "dvr", None, {}),
    "psea-exact dvr": ("sheet", "psea-exact", "dvr", None, {}),
    "psea projection": ("sheet", "psea", "projection", None, {}),
    "psea-exact projection": ("sheet", "psea-exact", "projection", None, {}),
}


@pytest.fixture(scope="module")
def fields():
    return {
        "grid": datasets.shells(n=24),
        "sph": datasets.bubble(n=2000),
        "voronoi": datasets.voronoi_cloud(n=2000),
        "sheet": datasets.sheet(n=16),
    }


def _scene(renderer, mode, camera, extra, size: int = 24) -> fs.Scene:
    settings = fs.RenderSettings(width=size, height=size, renderer=renderer, mode=mode, **extra)
    return fs.Scene(camera=camera or fs.Camera(azimuth=30, elevation=20), render=settings)


@pytest.mark.parametrize("case", list(CASES))
def test_every_renderer_stops_when_cancel_answers_true(fields, case, device):
    kind, renderer, mode, camera, extra = CASES[case]
    asked = []

    def cancel() -> bool:
        asked.append(1)
        return True

    with pytest.raises(devices.Cancelled):
        fs.render(_scene(renderer, mode, camera, extra), field=fields[kind], device=device, cancel=cancel)
    assert len(asked) == 1  # asked before the first round, and nothing after the answer


@pytest.mark.parametrize("case", ["sph projection", "psea dvr", "psea-exact dvr", "psea projection"])
def test_paths_that_ignored_cancel_ask_between_rounds_and_draw_the_same_image(fields, case, device):
    kind, renderer, mode, camera, extra = CASES[case]
    scene = _scene(renderer, mode, camera, extra, size=130)  # 3 × 3 tiles: psea's CPU work units
    plain = fs.render(scene, field=fields[kind], device=device).raw
    asked = []
    rounds = fs.render(scene, field=fields[kind], device=device, cancel=lambda: asked.append(1) or False).raw
    assert len(asked) > 1  # the frame's launches went in rounds, cancel asked before each
    np.testing.assert_allclose(rounds, plain, rtol=1e-5, atol=1e-6 * float(np.nanmax(np.abs(plain))))

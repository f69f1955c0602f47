"""No hidden work: what a render prepares for its field is done once, reported by name, and bounded."""

from __future__ import annotations

import os

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.datasets import sph_clumps
from fieldscope.fields import SphField
from fieldscope.fields import sph as sph_module


def _no_densities(n=6000, seed=1):
    f = sph_clumps(n, seed=seed)
    return SphField(f.positions, f.support, f.masses, kernel=f.kernel)


def _projection(size=64):
    return fs.Scene(render=fs.RenderSettings(mode="projection", width=size, height=size))


def test_a_projection_takes_its_colour_range_from_the_image_and_sums_no_densities(device):
    """A projection's values are columns, not densities: its open range comes from the image's own
    percentiles (log: 1st to 99.5th, at most four decades), and a file without densities pays no
    summation for a range it never uses."""
    field = _no_densities()
    result = fs.render(_projection(), field=field, device=device)
    tf = result.scene.transfer
    positive = result.raw[result.raw > 0]
    assert tf.scale == "log"
    hi = np.percentile(positive, 99.5)
    assert tf.vmax == pytest.approx(hi, rel=1e-6)
    assert tf.vmin == pytest.approx(max(np.percentile(positive, 1.0), hi * 1e-4), rel=1e-6)
    assert "density summation" not in field.preparation and "density sample" not in field.preparation
    assert "neighbour grid" not in field.preparation


def test_a_given_end_of_the_range_is_kept_and_the_other_comes_from_the_image(device):
    scene = _projection().model_copy(update=dict(transfer=fs.TransferFunction(vmax=123.0, scale="linear")))
    result = fs.render(scene, field=_no_densities(), device=device)
    assert result.scene.transfer.vmax == 123.0
    assert result.scene.transfer.vmin == pytest.approx(np.percentile(result.raw, 1.0))


def test_preparation_is_reported_once_by_name(device):
    """The first render reports what it prepared for the field (by stage, in seconds); the second prepares
    nothing and reports so."""
    field = _no_densities()
    first = fs.render(_projection(), field=field, device=device)
    assert set(first.extra["prepare"]) == {"field statistics", "projection particles", "projection weights"}
    assert first.extra["prepare_seconds"] == pytest.approx(sum(first.extra["prepare"].values()))
    second = fs.render(_projection(), field=field, device=device)
    assert second.extra["prepare"] == {} and second.extra["prepare_seconds"] == 0.0
    np.testing.assert_array_equal(first.raw, second.raw)


def test_summed_density_ranges_come_from_a_bounded_sample(device, monkeypatch):
    """Without file densities, the range and histogram of a DVR come from the summation at a fixed sample
    of particles: the same values as the full summation there, and no summation at the others."""
    monkeypatch.setattr(sph_module, "DENSITY_SAMPLE", 1000)
    field = _no_densities(5000)
    values = field.sample_values()
    index = field.sample_index()
    assert values.shape == (1000,) and len(np.unique(index)) == 1000
    np.testing.assert_array_equal(field.sample_index(), index)  # the same sample every time
    assert "density summation" not in field.preparation
    full = _no_densities(5000).summed_densities(device)
    np.testing.assert_allclose(values, full[index], rtol=1e-6)
    np.testing.assert_array_equal(field.sample_positions(), field.positions[index])
    assert len(field.phase_values(0).sample_values()) == 1000


@pytest.mark.parametrize(
    "settings",
    [
        dict(mode="projection", width=48, height=48),
        dict(mode="dvr", width=24, height=24, renderer="stochastic", preset="fast"),
    ],
    ids=["projection", "stochastic"],
)
def test_a_repeated_render_allocates_nothing_per_particle_on_the_host(settings):
    """Per-render host work does not grow with N: numpy's allocations (traced by tracemalloc; Warp's own
    arrays are not) during a repeated render stay far below one float per particle."""
    import tracemalloc

    n = 200_000
    f = sph_clumps(n, seed=3)
    field = SphField(f.positions, f.support, f.masses, densities=np.ones(n), box=1.0, kernel=f.kernel)
    scene = fs.Scene(render=fs.RenderSettings(**settings))
    fs.render(scene, field=field, device="cpu")
    tracemalloc.start()
    try:
        fs.render(scene, field=field, device="cpu")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < n  # bytes: a single float32 pass over the particles would be 4 n


def test_a_render_too_large_for_memory_is_refused_naming_the_bytes(monkeypatch):
    """The renderer's memory formula is checked before anything is prepared: one line naming the bytes."""
    from fieldscope.errors import ResourceError
    from fieldscope.render import memory

    monkeypatch.setattr(memory, "available_bytes", lambda device: 16 << 20)  # the field and the image fit
    field = _no_densities(20_000)
    expected = r"renderer 'exact' on 20,000 sph elements at 1024x1024 needs [\d,]+ bytes = [\d.]+ MiB on cpu"
    with pytest.raises(ResourceError, match=expected):
        fs.render(_projection(1024), field=field, device="cpu")
    assert set(field.preparation) == {"field statistics"}  # refused before the renderer prepared anything


#: What every peak measurement starts with: a fresh process, its kernels not yet loaded, and particles
#: filling the unit box.
PEAK_PRELUDE = """
import re, sys, numpy as np
import fieldscope as fs
from fieldscope import device as devices
from fieldscope.fields import SphField
from fieldscope.render import memory
from fieldscope.resample import sph_grid
devices.init()
rng = np.random.default_rng(0)
def uniform(n, h, box=None):
    return SphField(rng.random((n, 3), dtype=np.float32), np.full(n, h, np.float32),
                    np.full(n, 1.0 / n, np.float32), densities=np.ones(n, np.float32), box=box)
def status(name):
    with open("/proc/self/status") as f:
        return int(re.search(name + r":\\s+(\\d+)", f.read()).group(1)) * 1024
"""


def _peak(setup: str, render: str, formula: str, *args: str) -> tuple[int, int]:
    """(measured peak, formula) of ``render`` after ``setup`` (which loads the kernels) in a fresh process:
    VmHWM is reset before the render, and ``formula`` is evaluated after it. Large blocks are mapped and
    unmapped on their own: freed heap pages the peak would reuse unseen (the field's construction leaves
    some) otherwise make the measured figure depend on what ran before."""
    import subprocess
    import sys

    measure = f"""
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # the peak (VmHWM) starts again from here
before = status("VmRSS")
{render}
print(status("VmHWM") - before, {formula})
"""
    script = PEAK_PRELUDE + setup + measure
    env = dict(os.environ, MALLOC_MMAP_THRESHOLD_="131072")
    out = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, check=True, env=env)
    measured, formula = (int(x) for x in out.stdout.split()[-2:])
    return measured, formula


def test_the_projection_memory_formula_bounds_the_measured_peak():
    """The formula of :mod:`fieldscope.render.memory` against the peak RSS a projection of 2·10⁶ particles
    adds in a fresh process: the formula is an upper bound, and not a loose one."""
    setup = """
settings = fs.RenderSettings(mode="projection", width=256, height=256)
fs.render(fs.Scene(render=settings), field=uniform(2000, 0.1, box=1.0), device="cpu")
field = uniform(int(sys.argv[1]), 0.02, box=1.0)
"""
    render = 'fs.render(fs.Scene(render=settings), field=field, device="cpu")'
    measured, formula = _peak(setup, render, 'memory.projection_bytes(field, 256, 256, "cpu")', "2000000")
    assert 0.5 * formula < measured <= formula


def test_the_resampling_memory_formula_bounds_the_measured_peak():
    """The same for a resampled DVR (2·10⁵ particles to 192³ voxels): the voxel pyramid's copies dominate."""
    setup = """
def scene(g):
    renderer = {"name": "resampled", "grid": g}
    return fs.Scene(render=fs.RenderSettings(mode="dvr", width=64, height=64, renderer=renderer))
fs.render(scene(16), field=uniform(2000, 0.1), device="cpu")
field = uniform(int(sys.argv[1]), 0.02)
"""
    render = 'fs.render(scene(192), field=field, device="cpu")'
    measured, formula = _peak(setup, render, 'sph_grid.deposit_bytes(field, 192, "cpu")', "200000")
    assert 0.5 * formula < measured <= formula


def test_the_cell_table_memory_formula_bounds_the_measured_peak():
    """The same for the stochastic DVR's cell tables (10⁶ particles filling their table's cells, where the
    per-cell arrays and the build's temporaries count most)."""
    setup = """
from fieldscope.render.renderers.stochastic import table_axis
def scene(w):
    return fs.Scene(render=fs.RenderSettings(mode="dvr", width=w, height=w, renderer="stochastic", preset="fast"))
fs.render(scene(32), field=uniform(2000, 0.1), device="cpu")
field = uniform(int(sys.argv[1]), 0.02)
"""
    render = 'result = fs.render(scene(64), field=field, device="cpu")'
    formula = "memory.cell_table_bytes(field, table_axis(result.scene))"
    measured, formula = _peak(setup, render, formula, "1000000")
    assert 0.5 * formula < measured <= formula

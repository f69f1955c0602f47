"""Stochastic SPH rendering (Piochowiak et al. 2020): exactness at p = 1, unbiasedness, p_t, determinism,
progressive convergence and multi-phase compositing."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

import fieldscope as fs
from fieldscope import datasets
from fieldscope import device as devices
from fieldscope.fields import SphField
from fieldscope.fields.points import sample_points
from fieldscope.render.integrators.sph_stochastic import (
    SAMPLING,
    StochasticParams,
    estimate,
    sampling_probability,
)

from ..fields.test_sph import brute_density, clustered


def scene(**render):
    return fs.Scene(
        transfer=fs.TransferFunction(colormap="viridis", scale="log", vmin=1.0, vmax=3e4, unit_distance=0.3),
        camera=fs.Camera(projection="ortho", azimuth=30, elevation=20),
        render=fs.RenderSettings(width=24, height=20, step=0.02, min_transmittance=0.0, **render),
    )


def test_p_one_reproduces_the_exact_renderer(device):
    """The exact renderer is this walk drawing every particle (tests/fields/test_sph.py checks it against
    a plain numpy renderer); importance sampling with p_min = p_max = 1 draws the same sums."""
    pos, h, m = clustered(300, seed=5)  # three support levels
    field = SphField(pos, h, m, kernel="cubic", densities=brute_density(pos, h, m, "cubic", pos))
    exact = fs.render(scene(), field=field, device=device)
    assert exact.renderer == "exact"
    one = fs.render(scene(renderer="stochastic", p_min=1.0, p_max=1.0), field=field, device=device)
    assert one.scene.render.renderer.p_min == one.scene.render.renderer.p_max == 1.0
    assert exact.raw[..., 3].max() > 0.2
    np.testing.assert_array_equal(one.raw, exact.raw)
    preset = fs.render(scene(renderer="stochastic", preset="exact"), field=field, device=device)
    np.testing.assert_array_equal(preset.raw, one.raw)


def jittered(n=14, seed=2):
    rng = np.random.default_rng(seed)
    c = (np.arange(n) + 0.5) / n
    pos = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1).reshape(-1, 3)
    pos += rng.uniform(-0.3, 0.3, pos.shape) / n
    return SphField(pos, np.full(len(pos), 2.0 / n), rng.uniform(0.5, 1.5, len(pos)) / len(pos), kernel="wendland_c2")


def test_the_estimate_is_unbiased_and_floor_rounding_is_not(device):
    """``estimate`` draws through the DVR kernel's own piece draw (one sample at each point): hashed start,
    golden-ratio rotation from row to row, systematic draws, weights."""
    field = jittered()
    pts = np.random.default_rng(4).uniform(0.2, 0.8, (12, 3))
    exact = sample_points(("sph", field.kernel), field.device_arg(device), pts, device)
    seeds = 4000
    for p in (0.04, 0.3):
        draws = estimate(field, pts, p, seeds, device)
        se = draws.std(axis=1, ddof=1) / np.sqrt(seeds)
        z = (draws.mean(axis=1) - exact) / se
        # 24 z-scores, heavy-tailed at p = 0.04 (a few particles of weight 25, rows correlated by the
        # rotated start): |z| < 4 for all of them; 400,000 seeds bound any bias below 0.3 %.
        assert np.all(np.abs(z) < 4.0), (p, z)
        assert np.all(draws.std(axis=1) > 0.02 * exact)  # really stochastic
    # Rounding n = p·N down drops every row with p·N < 1 (here most rows: ~24 particles, p = 0.04).
    floor = estimate(field, pts, 0.04, seeds, device, rounding="floor")
    total = floor.sum(axis=0)  # the estimate of Σ_points ρ, per seed
    z = (total.mean() - exact.sum()) / (total.std(ddof=1) / np.sqrt(seeds))
    assert z < -3.0 and total.mean() < 0.6 * exact.sum(), (z, total.mean() / exact.sum())
    # p = 1 draws everything: the exact sum.
    np.testing.assert_allclose(estimate(field, pts, 1.0, 1, device)[:, 0], exact, rtol=1e-5)


@wp.kernel
def _probability(sp: StochasticParams, trans: wp.array(dtype=float), imp: float, out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = sampling_probability(sp, trans[i], imp)


def test_view_ratio_follows_one_minus_one_minus_t_squared(device):
    # Transmittance behind slabs of optical depth τ: T = e^{−τ}.
    tau = np.linspace(0.0, 6.0, 25)
    trans = np.exp(-tau)
    devices.init()
    t = wp.array(trans.astype(np.float32), dtype=float, device=device)
    out = wp.zeros(len(trans), dtype=float, device=device)
    sp = StochasticParams()
    sp.p_min, sp.p_max, sp.rounding = 0.05, 0.8, 0
    for mode, imp, expect in (
        ("importance", 0.5, 0.05 + 0.75 * (1 - (1 - trans) ** 2) * 0.5),
        ("importance", 1.0, 0.05 + 0.75 * (1 - (1 - trans) ** 2)),
        ("uniform", 0.5, np.full_like(trans, 0.8)),
        ("none", 0.0, np.ones_like(trans)),
    ):
        sp.sampling = SAMPLING[mode]
        wp.launch(_probability, dim=len(trans), inputs=[sp, t, imp, out], device=device)
        np.testing.assert_allclose(out.numpy(), expect, rtol=1e-5, atol=1e-7)


def small_bubble(**render):
    base = dict(width=40, height=40, renderer="stochastic", preset="fast")
    return fs.Scene(data=fs.DataSource(demo="bubble"), render=fs.RenderSettings(**{**base, **render}))


def test_same_seed_same_image_and_frames_converge(device):
    field = datasets.bubble(n=8000)
    a = fs.render(small_bubble(seed=3), field=field, device=device).raw
    b = fs.render(small_bubble(seed=3), field=field, device=device).raw
    c = fs.render(small_bubble(seed=4), field=field, device=device).raw
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.01
    exact = fs.render(small_bubble(renderer="exact", frames=64), field=field, device=device)
    errors = [
        fs.metrics.rmse(
            fs.render(small_bubble(frames=n, preset="quality"), field=field, device=device).rgb8(), exact.rgb8()
        )
        for n in (1, 4, 16)
    ]
    assert errors[0] > errors[1] > errors[2], errors  # averaging frames removes the noise...
    assert errors[2] < 0.65 * errors[0]  # ...down to the image's small bias (E[e^-τ̂] ≥ e^-τ)


def test_phases_with_one_linear_tf_composite_like_one_field(device):
    """Extinctions add: phases of one linear-opacity, constant-colour TF draw the single-phase image."""
    field = datasets.bubble(n=8000, contrast=0.5)
    tf = fs.TransferFunction(colors=[(0, 0.8, 0.5, 0.2), (1, 0.8, 0.5, 0.2)], vmin=0.0, vmax=3.0, unit_distance=0.2)
    base = dict(width=32, height=32, renderer="stochastic", preset="exact", normalise=False)
    one = fs.render(
        fs.Scene(transfer=tf, render=fs.RenderSettings(**base, multiphase=False)), field=field, device=device
    )
    two = fs.render(
        fs.Scene(transfer=tf, phases=[tf, tf], render=fs.RenderSettings(**base)), field=field, device=device
    )
    assert len(two.scene.phases) == 2 and not one.scene.phases
    assert one.raw[..., 3].max() > 0.5
    np.testing.assert_allclose(two.raw, one.raw, atol=2e-3)


def test_bubble_renders_two_phases_by_default(device):
    result = fs.render(small_bubble(), device=device)
    r = result.scene.render
    assert [p.vmax for p in result.scene.phases] == [1.0, 0.01]  # the demo's liquid and gas
    assert r.normalise is True and (r.renderer.p_min, r.renderer.p_max) == (0.0005, 0.06)
    assert result.extra["importance_seconds"] >= 0 and result.extra["kernel_evaluations"] > 0
    rgb = result.rgb8()
    centre = rgb[18:22, 18:22].reshape(-1, 3).mean(axis=0)
    assert centre[0] > centre[2]  # the orange gas bubble in the middle of the blue liquid


def test_pysph_dam_break_arrays_are_phases(device):
    from ..conftest import data_file

    path = data_file("sph/pysph_dam_break_3d_00891.hdf5")
    sc = fs.Scene(
        data=fs.DataSource(path=str(path), part="all"),
        render=fs.RenderSettings(width=48, height=32, renderer="stochastic", preset="quality"),
    )
    result = fs.render(sc, device=device)
    assert len(result.scene.phases) == 3  # fluid, boundary, obstacle
    assert len({p.colors[-1] for p in result.scene.phases}) == 3  # one hue each
    assert result.raw[..., 3].max() > 0.3


def test_bad_probabilities_are_refused():
    with pytest.raises(fs.errors.InvalidParameterError, match="p_min"):
        fs.render(small_bubble(p_min=0.5, p_max=0.1), device="cpu")
    with pytest.raises(Exception, match="greater than 0"):
        fs.RenderSettings(p_min=0.0)

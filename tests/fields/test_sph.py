"""SPH field oracles: lattice density, summation against brute force, exact DVR against numpy."""

from __future__ import annotations

import re

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.errors import DataError
from fieldscope.fields import SphField
from fieldscope.fields.base import DeviceRequest
from fieldscope.fields.points import sample_points
from fieldscope.render.renderers.resampled import ResampledOptions
from fieldscope.sph import kernels as K
from fieldscope.sph.cellgrid import level_of

from ..render._reference import reference_image


def lattice(n=12, spacing=0.1, rho0=2.0, h_factor=2.4):
    c = (np.arange(n) + 0.5) * spacing
    pos = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1).reshape(-1, 3)
    m = rho0 * spacing**3
    return SphField(
        pos,
        np.full(len(pos), h_factor * spacing),
        np.full(len(pos), m),
        densities=np.full(len(pos), rho0),
        kernel="wendland_c2",
    ), n * spacing


@pytest.mark.parametrize("kernel", ["cubic", "wendland_c2", "quintic"])
def test_shepard_density_of_a_uniform_lattice_is_rho0(device, kernel):
    field, size = lattice()
    field.kernel = kernel
    H = field.support[0]
    pts = np.random.default_rng(1).uniform(H, size - H, (500, 3))  # inside: full support
    shepard = sample_points(("sph", kernel), field.device_arg(device, DeviceRequest(shepard=True)), pts, device)
    np.testing.assert_allclose(shepard, 2.0, rtol=1e-5)
    plain = sample_points(("sph", kernel), field.device_arg(device), pts, device)
    np.testing.assert_allclose(plain, 2.0, rtol=0.05)  # Σ m W ripples around ρ0 without normalisation


def brute_density(pos, h, m, kernel, at):
    r = np.linalg.norm(at[:, None, :] - pos[None, :, :], axis=2) / h[None, :]
    return (m[None, :] * K.w(kernel, r) / h[None, :] ** 3).sum(axis=1)


def clustered(n=600, seed=3):
    """A clump in a sparse background, support radii spanning 1.6 decades (three levels)."""
    rng = np.random.default_rng(seed)
    pos = np.concatenate([rng.normal(0.5, 0.03, (n // 2, 3)), rng.uniform(0, 1, (n - n // 2, 3))])
    h = np.concatenate([rng.uniform(0.02, 0.06, n // 2), rng.uniform(0.1, 0.8, n - n // 2)])
    return pos, h, rng.uniform(0.5, 1.5, n)


def test_summation_density_equals_brute_force_across_levels(device):
    pos, h, m = clustered()
    assert len(np.unique(level_of(h))) >= 3
    field = SphField(pos, h, m, kernel="cubic")
    assert "smoothing" not in field.meta  # the supports given are the supports used
    rho = field.summed_densities(device)
    # float32 positions limit the match: δr ≈ 3e-8 against H ≈ 2e-2 in the clump
    np.testing.assert_allclose(rho, brute_density(pos, h, m, "cubic", pos), rtol=1e-4)


def numpy_dvr(field, scene):
    """Plain reference: every pixel, every sample, every particle (float64)."""
    density = lambda pts: brute_density(field.positions, field.support, field.masses, field.kernel, pts)  # noqa: E731
    return reference_image(scene, field.bounds, density)


def test_exact_dvr_equals_the_numpy_reference(device):
    pos, h, m = clustered(150, seed=5)
    field = SphField(pos, h, m, kernel="cubic", densities=brute_density(pos, h, m, "cubic", pos))
    assert "smoothing" not in field.meta
    scene = fs.Scene(
        transfer=fs.TransferFunction(colormap="viridis", scale="log", vmin=1.0, vmax=3e4, unit_distance=0.3),
        camera=fs.Camera(projection="ortho", azimuth=30, elevation=20),
        render=fs.RenderSettings(width=12, height=10, step=0.02, min_transmittance=0.0),
    )
    result = fs.render(scene, field=field, device=device)
    assert result.renderer == "exact"
    reference = numpy_dvr(field, result.scene)
    assert reference[..., 3].max() > 0.2  # the clump is really drawn
    np.testing.assert_allclose(result.raw, reference, atol=1e-5, rtol=1e-4)


def test_resampled_renderer_approaches_the_exact_one(device):
    """Piochowiak et al.'s resampling baseline: a fine enough grid draws nearly the exact SPH image."""
    rng = np.random.default_rng(11)
    pos = rng.normal(0.5, 0.12, (3000, 3))
    field = SphField(pos, np.full(3000, 0.15), np.full(3000, 1 / 3000), kernel="wendland_c2")
    scene = fs.Scene(
        transfer=fs.TransferFunction(colormap="magma", vmin=0.0, vmax=40.0, unit_distance=0.5),
        camera=fs.Camera(azimuth=20, elevation=10),
        render=fs.RenderSettings(width=48, height=48, step=0.01),
    )
    exact = fs.render(scene, field=field, device=device)
    coarse, fine = (
        fs.render(
            scene.model_copy(
                update=dict(render=scene.render.model_copy(update=dict(renderer=ResampledOptions(grid=n))))
            ),
            field=field,
            device=device,
        )
        for n in (16, 96)
    )
    assert fine.renderer == "resampled" and exact.renderer == "exact"
    err = [np.abs(img.raw - exact.raw).mean() for img in (coarse, fine)]
    assert err[1] < 0.01 and err[1] < err[0] / 2


def test_the_particle_checks_hold_for_the_python_api():
    pos = np.random.default_rng(0).random((20, 3))
    ok = SphField(pos, np.full(20, 0.3), 1.0)
    assert ok.masses.shape == (20,) and np.all(np.isfinite(ok.bounds))
    cases = [
        (dict(masses=np.ones(19)), "masses has 19 values for 20 particles"),
        (dict(masses=np.r_[0.0, np.ones(19)]), "1 particle with zero or negative mass"),
        (dict(support=np.r_[1e30, np.full(19, 0.3)]), "100 times the data's extent"),
        (dict(positions=pos.astype("S4")), "positions holds strings"),
        (dict(positions=pos.ravel()), "positions has shape (60,)"),
        (dict(ids=np.arange(20.0)), "particle IDs holds float64"),
    ]
    for change, message in cases:
        args = {"positions": pos, "support": np.full(20, 0.3), "masses": np.ones(20), **change}
        with pytest.raises(DataError, match=re.escape(message)):
            SphField(args.pop("positions"), args.pop("support"), args.pop("masses"), **args)

"""Oracles for the scalar modes: slices (interpolation), MIP and line integrals."""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.fields import GridField
from fieldscope.render.renderer import load_field

COEF = np.array([2.0, -0.5, 3.0])


def linear_grid(dims=(16, 12, 10), spacing=(0.5, 1.0, 0.8), origin=(-1.0, 2.0, 0.0)) -> GridField:
    """f = 1 + 2x − 0.5y + 3z sampled at voxel centres."""
    axes = [o + (np.arange(n) + 0.5) * s for n, s, o in zip(dims, spacing, origin, strict=True)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    return GridField((1 + COEF[0] * x + COEF[1] * y + COEF[2] * z).astype(np.float32), spacing, origin)


def pixel_centres(result) -> tuple[np.ndarray, np.ndarray]:
    """World x, y of each pixel centre of an ortho view along −z (row 0 at the top)."""
    x0, x1, y0, y1 = result.info()["extent"]
    h, w = result.raw.shape[:2]
    x = x0 + (np.arange(w) + 0.5) * (x1 - x0) / w
    y = y1 - (np.arange(h) + 0.5) * (y1 - y0) / h
    return np.meshgrid(x, y)


def render(field, mode, device, **settings):
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0)
    base = dict(mode=mode, width=40, height=40)
    base.update(settings)
    return fs.render(fs.Scene(camera=cam, render=fs.RenderSettings(**base)), field=field, device=device)


def test_trilinear_is_exact_on_a_linear_field(device):
    field = linear_grid()
    z = 3.7
    r = render(field, "slice", device, slice_axis="z", slice_position=z)
    x, y = pixel_centres(r)
    lo = field.origin + 0.5 * field.spacing  # inside the outer voxel centres no clamping happens
    hi = field.bounds[1] - 0.5 * field.spacing
    inside = (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1])
    assert inside.sum() > 300
    expected = 1 + COEF[0] * x + COEF[1] * y + COEF[2] * z
    np.testing.assert_allclose(r.raw[inside], expected[inside], rtol=1e-5, atol=1e-5)
    outside = (x < field.bounds[0][0]) | (x > field.bounds[1][0]) | (y < field.bounds[0][1]) | (y > field.bounds[1][1])
    assert np.all(np.isnan(r.raw[outside]))


def test_nearest_reproduces_voxel_values(device):
    rng = np.random.default_rng(1)
    values = rng.random((12, 8, 6)).astype(np.float32)
    field = GridField(values, spacing=(0.5, 0.5, 2.0))
    k = 4
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, ortho_height=4.0, target=(3.0, 2.0, 5.0))
    scene = fs.Scene(
        camera=cam,
        render=fs.RenderSettings(
            mode="slice", interpolation="nearest", width=12, height=8, slice_axis="z", slice_position=(k + 0.5) * 2
        ),
    )
    r = fs.render(scene, field=field, device=device)
    np.testing.assert_array_equal(r.raw, values[:, ::-1, k].T)


def test_mip_equals_the_analytic_maximum(device):
    field = linear_grid()
    r = render(field, "mip", device, step=0.05)
    x, y = pixel_centres(r)
    lo, hi = field.origin + 0.5 * field.spacing, field.bounds[1] - 0.5 * field.spacing
    inside = (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1])
    # f grows with z and trilinear clamps past the last voxel centre: the maximum is f there.
    expected = 1 + COEF[0] * x + COEF[1] * y + COEF[2] * hi[2]
    np.testing.assert_allclose(r.raw[inside], expected[inside], rtol=1e-5)


def test_mip_of_a_gaussian_blob(device):
    n, s = 64, 0.15
    c = (np.arange(n) + 0.5) / n * 2 - 1
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    field = GridField(np.exp(-(x**2 + y**2 + z**2) / (2 * s * s)).astype(np.float32), (2 / n,) * 3, (-1, -1, -1))
    r = render(field, "mip", device, step=0.005)
    px, py = pixel_centres(r)
    expected = np.exp(-(px**2 + py**2) / (2 * s * s))
    inside = (np.abs(px) < 0.95) & (np.abs(py) < 0.95)
    # Trilinear interpolation between voxel centres h apart errs by at most h²/8 · |∂²f/∂x²| per axis,
    # and |∂²f/∂x²| ≤ 1/s² for this Gaussian: 1.6 % at the peak, where a pixel lies between the centres.
    h = 2 / n
    np.testing.assert_allclose(r.raw[inside], expected[inside], atol=3 * h * h / (8 * s * s))


def test_projection_integrates_along_the_ray_and_conserves_mass(device):
    rho, depth = 2.5, 0.75
    field = GridField(np.full((8, 8, 6), rho, dtype=np.float32), spacing=(1 / 8, 1 / 8, depth / 6))
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, ortho_height=2.0, target=(0.5, 0.5, 0.4))
    scene = fs.Scene(camera=cam, render=fs.RenderSettings(mode="projection", width=64, height=64, step=0.1))
    r = fs.render(scene, field=field, device=device)
    x0, x1, y0, y1 = r.info()["extent"]
    assert [x0, x1, y0, y1] == pytest.approx([-0.5, 1.5, -0.5, 1.5])
    x, y = pixel_centres(r)
    covered = (x > 0) & (x < 1) & (y > 0) & (y < 1)
    np.testing.assert_allclose(r.raw[covered], rho * depth, rtol=1e-5)
    assert np.all(r.raw[(x < 0) | (x > 1) | (y < 0) | (y > 1)] == 0.0)  # misses integrate nothing: 0, not NaN
    pixel_area = (x1 - x0) * (y1 - y0) / r.raw.size
    assert r.raw.sum() * pixel_area == pytest.approx(rho * depth, rel=1e-5)  # mass in view


def test_slice_views_along_its_axis_by_default(device):
    field = linear_grid()
    r = fs.render(
        fs.Scene(render=fs.RenderSettings(mode="slice", slice_axis="x", width=32, height=32)),
        field=field,
        device=device,
    )
    assert r.scene.camera.azimuth == 90 and r.scene.camera.projection == "ortho"
    assert r.scene.render.slice_position == pytest.approx(field.bounds[:, 0].mean())
    # Looking along −x, f varies with y (up) and z (image left → right is −z).
    row = r.raw[16]
    finite = row[np.isfinite(row)]
    assert finite.size > 10 and np.all(np.diff(finite) < 0)


# One convention for rays that miss the data, for every field kind: a projection (a line integral) is 0 there,
# so the image sums to the integral in view; a MIP is NaN there (no sample). Each case: demo, options, renderer
# and the tolerance of the mass in view where the renderer integrates it (None: point samples at 32², noisy).
MISS_CASES = [
    ("marschner_lobb", {"n": 24}, "projection", 0.05),
    ("sph_clumps", {"n": 4000}, "exact", 0.01),
    ("sph_clumps", {"n": 4000}, "resampled", None),
    ("voronoi_cloud", {"n": 3000}, "voronoi-walk", None),
    ("voronoi_cloud", {"n": 3000}, "voronoi-nearest", None),
    ("sheet", {"n": 16}, "psea", None),
]


def _far_view(demo, options, mode, renderer, device):
    """A 32² orthographic view along −z, off centre and wider than the data, so that it holds all of the data
    and, on two sides, looks past it."""
    field = load_field(fs.DataSource(demo=demo, options=options))
    lo, hi = field.bounds
    target = tuple(0.5 * (lo + hi) + np.array([0.35, -0.25, 0.0]) * (hi - lo))
    camera = fs.Camera(projection="ortho", azimuth=0, elevation=0, ortho_height=2.2 * (hi - lo).max(), target=target)
    scene = fs.Scene(
        data=fs.DataSource(demo=demo, options=options),
        camera=camera,
        render=fs.RenderSettings(mode=mode, renderer=renderer, width=32, height=32),
    )
    r = fs.render(scene, device=device)
    x, y = pixel_centres(r)
    half = 0.5 * camera.ortho_height / r.raw.shape[0]  # pixels wholly past the data (SPH averages over pixels)
    misses = (x + half < lo[0]) | (x - half > hi[0]) | (y + half < lo[1]) | (y - half > hi[1])
    assert 50 < misses.sum() < misses.size - 50  # the view sees both the data and past it
    return field, r, misses


@pytest.mark.parametrize("demo,options,renderer,rel", MISS_CASES, ids=[f"{c[0]}-{c[2]}" for c in MISS_CASES])
def test_a_projection_is_zero_where_rays_miss_the_data(device, demo, options, renderer, rel):
    field, r, misses = _far_view(demo, options, "projection", renderer, device)
    assert np.all(np.isfinite(r.raw)) and np.all(r.raw[misses] == 0.0)
    x0, x1, y0, y1 = r.info()["extent"]
    in_view = r.raw.sum(dtype=np.float64) * (x1 - x0) * (y1 - y0) / r.raw.size
    assert in_view > 0
    if rel is not None:  # all the data is in view: the image sums to its integral
        total = (
            field.values.sum(dtype=np.float64) * np.prod(field.spacing) if field.kind == "grid" else field.masses.sum()
        )
        assert in_view == pytest.approx(total, rel=rel)


@pytest.mark.parametrize(
    "demo,options,renderer",
    [("marschner_lobb", {"n": 24}, "projection"), ("sph_clumps", {"n": 4000}, "resampled")]
    + [("voronoi_cloud", {"n": 3000}, name) for name in ("voronoi-walk", "voronoi-nearest")],
)
def test_a_mip_is_nan_where_rays_miss_the_data(device, demo, options, renderer):
    _, r, misses = _far_view(demo, options, "mip", renderer, device)
    assert np.all(np.isnan(r.raw[misses]))
    assert np.isfinite(r.raw[~misses]).mean() > 0.3

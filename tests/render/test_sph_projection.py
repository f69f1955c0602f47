"""Exact SPH projections: mass conservation, the analytic column, pixel averaging, weighted means."""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.fields import SphField
from fieldscope.sph import kernels as K


def one_particle(h, kernel="cubic", at=(0.5, 0.5, 0.5), mass=2.0):
    return SphField(np.array([at]), np.array([h]), np.array([mass]), densities=np.array([1.0]), kernel=kernel)


def project(field, device, size=64, height=1.0, preset="quality"):
    cam = fs.Camera(
        projection="ortho", target=(0.5, 0.5, 0.5), ortho_height=height, distance=2.0, azimuth=0, elevation=0
    )
    settings = fs.RenderSettings(mode="projection", width=size, height=size, preset=preset)
    return fs.render(fs.Scene(camera=cam, render=settings), field=field, device=device)


@pytest.mark.parametrize("preset", ["quality", "fast"])
@pytest.mark.parametrize("kernel", list(K.KERNELS))
@pytest.mark.parametrize("h", [0.3, 0.1, 0.05, 0.011, 0.002])
def test_one_particle_projects_to_its_mass(device, kernel, h, preset):
    """Every path conserves mass, to 1e-6: exact pixel integrals telescope, a sampled particle puts what
    its tabulated lattice sum missed on its own cell, and the pyramid's subdivision preserves lattice sums.
    No pixel goes below zero."""
    r = project(one_particle(h, kernel), device, preset=preset)
    assert r.renderer == "exact"
    x0, x1, y0, y1 = r.info()["extent"]
    assert np.sum(r.raw, dtype=np.float64) * (x1 - x0) * (y1 - y0) / r.raw.size == pytest.approx(2.0, rel=1e-6)
    assert r.raw.min() >= 0.0


_B = np.linspace(0.0, 1.0, 20001)
_F = {}


def exact_pixel_mean(h, offset, pixel, mass=2.0, n=400, kernel="cubic"):
    """The average of m σF(b/H)/H² over a pixel whose centre is ``offset`` from the particle (n² points)."""
    if kernel not in _F:
        _F[kernel] = K.line_integral(kernel, _B)
    g = (np.arange(n) + 0.5) / n * pixel - pixel / 2
    b = np.sqrt((g[:, None] + offset[0]) ** 2 + (g[None, :] + offset[1]) ** 2) / h
    return mass * np.interp(b, _B, _F[kernel], right=0.0).mean() / h**2


@pytest.mark.parametrize(("preset", "tolerance"), [("exact", 3e-3), ("quality", 6e-3), ("fast", 6e-3)])
def test_column_through_the_centre_is_analytic(device, preset, tolerance):
    """The exact preset integrates the pixel; a lone particle of 19 pixels is sparse enough that the
    pyramid samples it at the preset's finest (8 or 6 spacings per H: 9.6 of its second level for
    ``quality``, 9.6 of its first for ``fast``), which draws the peak to 0.4 % (Catmull–Rom at 4.8 spacings
    was a few per cent off)."""
    pixel = 1.0 / 64
    centre = 0.5 + 0.5 * pixel  # the centre of pixel (32, 31)
    h = 0.3
    r = project(one_particle(h, at=(centre, centre, 0.5)), device, preset=preset)
    analytic = 2.0 * K.line_integral("cubic", 0.0)[0] / h**2
    assert r.raw[31, 32] == pytest.approx(analytic, rel=tolerance)  # pixel average vs centre: O((Δ/H)²)
    assert r.raw[31, 32] == pytest.approx(exact_pixel_mean(h, (0, 0), pixel), rel=tolerance)


def test_pixels_hold_the_average_not_the_centre_sample(device):
    """A particle of 1.5 pixels: point sampling at pixel centres is off by tens of %, the average is not."""
    pixel = 1.0 / 64
    h = 1.5 * pixel
    at = 0.5 + 0.3 * pixel
    r = project(one_particle(h, at=(at, at, 0.5)), device)
    peak = float(r.raw.max())
    for dx, dy in [(0, 0), (1, 0), (-1, 1), (1, 1)]:
        px, py = 32 + dx, 31 - dy
        offset = ((px + 0.5) * pixel - at, (1 - (py + 0.5) * pixel) - at)
        exact = exact_pixel_mean(h, offset, pixel)
        centre_sample = 2.0 * K.line_integral("cubic", np.hypot(*offset) / h)[0] / h**2
        ours = abs(float(r.raw[py, px]) - exact)
        assert ours < 0.01 * peak and ours < abs(centre_sample - exact) / 3


def test_sub_pixel_particles_keep_their_mass_in_their_pixel(device):
    r = project(one_particle(0.0002, at=(0.503, 0.29, 0.5)), device)
    ys, xs = np.nonzero(r.raw)
    assert len(xs) == 1 and (xs[0], ys[0]) == (int(0.503 * 64), int((1 - 0.29) * 64))


def test_mass_weighted_projection_of_an_attribute(device):
    rng = np.random.default_rng(2)
    pos = rng.uniform(0.3, 0.7, (300, 3))
    temperature = np.full(300, 7.5)
    f = SphField(
        pos,
        np.full(300, 0.08),
        np.ones(300),
        attributes={"temperature": temperature},
        densities=np.ones(300),
        field="temperature",
    )
    r = project(f, device, size=32)
    finite = np.isfinite(r.raw)
    assert finite.sum() > 100
    np.testing.assert_allclose(r.raw[finite], 7.5, rtol=1e-5)  # a constant attribute projects to itself


def test_views_that_are_not_orthographic_project_along_each_ray(device):
    """A perspective, fisheye or 360° view takes the column along each ray (the line integral of the SPH
    density): seen from afar through a narrow field of view, a large particle's column image is its
    orthographic pixel-averaged one (to the pixels' averaging, ~(pixel / H)²)."""
    field = one_particle(0.3)
    ortho = project(field, device, size=32, height=0.8, preset="exact").raw
    far = 200.0
    fov = float(np.degrees(2 * np.arctan(0.4 / far)))
    cam = fs.Camera(projection="perspective", target=(0.5, 0.5, 0.5), distance=far, fov=fov, azimuth=0, elevation=0)
    settings = fs.RenderSettings(mode="projection", width=32, height=32, step=0.002)
    image = fs.render(fs.Scene(camera=cam, render=settings), field=field, device=device)
    centre = ortho > 0.05 * ortho.max()
    np.testing.assert_allclose(image.raw[centre], ortho[centre], rtol=2e-2)
    from fieldscope.errors import InvalidParameterError

    weighted = SphField(np.array([(0.5, 0.5, 0.5)]), np.array([0.3]), np.array([2.0]), densities=np.array([1.0]),
                        attributes={"temperature": np.array([5.0])}, field="temperature")  # fmt: skip
    with pytest.raises(InvalidParameterError, match="needs an orthographic camera"):
        fs.render(fs.Scene(camera=cam, render=settings), field=weighted, device=device)


def _chords(camera, size, lo, hi):
    """Length of each pixel-centre ray's chord through the box [lo, hi] (numpy, float64)."""
    eye, right, up, forward = camera.frame()
    x0, x1, y0, y1 = camera.extent(size, size)
    u = x0 + (np.arange(size) + 0.5) * (x1 - x0) / size
    v = y1 - (np.arange(size) + 0.5) * (y1 - y0) / size
    origin = u[None, :, None] * right + v[:, None, None] * up + (np.dot(eye, forward) * forward)[None, None, :]
    with np.errstate(divide="ignore"):
        inv = 1.0 / forward
    ta, tb = (lo - origin) * inv, (hi - origin) * inv
    t0 = np.minimum(ta, tb).max(axis=2)
    t1 = np.maximum(ta, tb).min(axis=2)
    return np.maximum(t1 - t0, 0.0)


def test_periodic_box_projects_its_chords_for_a_rotated_view(device):
    """A uniform lattice filling a periodic box: seen from an oblique direction, every pixel's column is
    ρ0 × (the ray's chord through the box). Particles a face cuts must wrap their cut-off parts back in,
    or the columns near every face come out short."""
    n, rho0 = 16, 3.0
    g = (np.arange(n) + 0.5) / n
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    mass = np.full(len(pos), rho0 / n**3)
    support = np.full(len(pos), 2.5 / n)
    cam = fs.Camera(
        projection="ortho", target=(0.5, 0.5, 0.5), ortho_height=2.0, distance=3.0, azimuth=30, elevation=20
    )
    size = 96
    settings = fs.RenderSettings(mode="projection", width=size, height=size)
    chords = _chords(cam, size, np.zeros(3), np.ones(3))
    inside = chords > 0.25
    images = {}
    for box in (1.0, None):
        f = SphField(pos, support, mass, densities=np.full(len(pos), rho0), box=box, kernel="cubic")
        images[box] = fs.render(fs.Scene(camera=cam, render=settings), field=f, device=device).raw
    pixel_area = (2.0 / size) ** 2
    # Every particle's mass lands once, all of it inside the box's silhouette.
    assert images[1.0].sum() * pixel_area == pytest.approx(rho0, rel=2e-3)
    assert np.abs(images[1.0][chords == 0]).max() < 1e-3 * rho0
    np.testing.assert_allclose(images[1.0][inside], rho0 * chords[inside], rtol=0.03)
    # Without the wrap the particles near the faces spill out of the silhouette.
    relative = np.abs(images[None][inside] / (rho0 * chords[inside]) - 1.0)
    assert relative.max() > 0.1


@pytest.mark.parametrize(("preset", "tolerance"), [("quality", 2e-3), ("fast", 4e-3)])
def test_pyramid_presets_approach_the_exact_projection(device, preset, tolerance):
    """On a clustered set (supports spanning two decades) the pyramid's interpolation errors average out."""
    from fieldscope.datasets import sph_clumps
    from fieldscope.render.integrators.sph_projection import project

    field = sph_clumps(20_000)
    cam = fs.Camera(projection="ortho", target=(0.5, 0.5, 0.5), ortho_height=1.0, distance=2.0, azimuth=0, elevation=0)
    exact = project(field, cam, 256, 256, device, preset="exact")
    approx = project(field, cam, 256, 256, device, preset=preset)
    assert np.abs(approx - exact).sum() / exact.sum() < tolerance
    assert approx.sum() == pytest.approx(exact.sum(), rel=5e-4)  # they differ only along the image edge


def test_a_recentred_cut_out_is_not_wrapped():
    """Files may carry a BoxSize but store a cut-out centred on 0 (the Gadget-2 example): wrapping those
    would tear the structure apart, so only particles inside [0, box] count as a periodic box."""
    pos = np.array([[-0.2, 0.1, 0.0], [0.3, -0.1, 0.2]])
    assert not SphField(pos, np.full(2, 0.1), np.ones(2), box=1.0).periodic
    assert SphField(pos + 0.5, np.full(2, 0.1), np.ones(2), box=1.0).periodic
    assert not SphField(pos + 0.5, np.full(2, 0.1), np.ones(2)).periodic


def _lattice_box(n=16, rho0=3.0, support=2.5):
    g = (np.arange(n) + 0.5) / n
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    mass = np.full(len(pos), rho0 / n**3)
    return SphField(pos, np.full(len(pos), support / n), mass, densities=np.full(len(pos), rho0), box=1.0)


@pytest.mark.parametrize(("azimuth", "elevation"), [(0, 0), (90, 0), (0, 90), (180, 0)])
def test_periodic_box_along_an_axis_is_uniform_and_cut_at_its_silhouette(device, azimuth, elevation):
    """Seen along a box axis, a uniform periodic lattice projects to ρ0 L in every pixel of the box's face
    (the images cut by faces parallel to the view deposit whole columns, those cut across it integrate
    inside the box), and to 0 outside it."""
    rho0, size = 3.0, 64
    cam = fs.Camera(
        projection="ortho", target=(0.5, 0.5, 0.5), ortho_height=1.5, distance=3.0, azimuth=azimuth, elevation=elevation
    )
    settings = fs.RenderSettings(mode="projection", width=size, height=size)
    image = fs.render(fs.Scene(camera=cam, render=settings), field=_lattice_box(rho0=rho0), device=device).raw
    centre = (np.arange(size) + 0.5) * 1.5 / size - 0.75  # pixel centres from the box centre
    inside = (np.abs(centre)[:, None] < 0.48) & (np.abs(centre)[None, :] < 0.48)
    outside = (np.abs(centre)[:, None] > 0.52) | (np.abs(centre)[None, :] > 0.52)
    np.testing.assert_allclose(image[inside], rho0, rtol=3e-3)
    assert np.abs(image[outside]).max() == 0.0
    assert image.sum() * (1.5 / size) ** 2 == pytest.approx(rho0, rel=1e-3)


def test_axis_views_of_a_periodic_box_match_the_general_path(device, monkeypatch):
    """The axis-aligned split of periodic images gives the image of the general (sub-pixel, whole-box) path."""
    from fieldscope.datasets import sph_clumps
    from fieldscope.render.integrators import sph_projection_inputs
    from fieldscope.render.integrators.sph_projection import project

    f = sph_clumps(20_000, seed=2)
    field = SphField(f.positions, f.support, f.masses, box=1.0, kernel=f.kernel)
    assert field.periodic
    cam = fs.Camera(projection="ortho", target=(0.5, 0.5, 0.5), ortho_height=1.0, distance=2.0, azimuth=0, elevation=0)
    fast = project(field, cam, 128, 128, device)
    monkeypatch.setattr(sph_projection_inputs, "view_axis", lambda forward: None)
    general = project(field, cam, 128, 128, device)
    assert np.abs(fast - general).sum() / general.sum() < 2e-3
    assert fast.sum() == pytest.approx(general.sum(), rel=1e-4)


@pytest.mark.parametrize(("preset", "bound"), [("quality", 2e-3), ("fast", 5e-3)])
def test_a_lone_large_particle_is_drawn_positive_and_close_to_exact(device, preset, bound):
    """Catmull–Rom refinement rang to −1 % of the peak outside a lone particle and drew it to 3–8 % (L1);
    B-spline subdivision has positive weights, and a sparse view samples it at 8 (``quality``) or 6.7
    (``fast``) coefficients per H: 0.1 % and 0.4 %."""
    field = one_particle(0.21, at=(0.513, 0.4871, 0.5))
    ref = project(field, device, size=128, preset="exact").raw.astype(np.float64)
    img = project(field, device, size=128, preset=preset).raw.astype(np.float64)
    assert img.min() >= 0.0
    assert np.abs(img - ref).sum() / ref.sum() < bound


def test_the_pyramid_samples_sparse_views_finely_and_dense_ones_cheaply():
    """:func:`lift_for` takes the finest sampling the deposit budget affords, and never costs more than
    the coarsest would."""
    from fieldscope.render.integrators.sph_projection_inputs import DEPOSIT_BUDGET, deposits, lift_for

    sparse = np.full(1000, 40.0)  # a thousand particles of 40 pixels
    assert lift_for(sparse, 4.0, 4.0, 8.0) == 8.0
    dense = np.random.default_rng(1).uniform(16.0, 64.0, 500_000)
    assert deposits(dense, 4.0, 4.0) > DEPOSIT_BUDGET
    assert lift_for(dense, 4.0, 4.0, 8.0) == 4.0
    for r in (sparse, dense, np.geomspace(0.5, 200.0, 5000)):
        lift = lift_for(r, 4.0, 4.0, 8.0)
        assert deposits(r, 4.0, lift) <= max(DEPOSIT_BUDGET, deposits(r, 4.0, 4.0))

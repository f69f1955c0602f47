"""Cameras beyond perspective and ortho (issue 20): fisheye, equirect 360°, stereo pairs and ODS, the eye
placed anywhere; the pixel ↔ direction mappings and the analytic oracles every renderer must meet."""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

import fieldscope as fs
from fieldscope.errors import InvalidParameterError
from fieldscope.fields import GridField
from fieldscope.render import camera as cameras
from fieldscope.render import renderers

BOUNDS = np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])


@wp.kernel
def _round_trip(cam: cameras.CameraParams, xs: wp.array(dtype=wp.vec2), dirs: wp.array(dtype=wp.vec3),
                origins: wp.array(dtype=wp.vec3), back: wp.array(dtype=wp.vec3)):  # fmt: skip
    i = wp.tid()
    o, d = cameras.generate_ray(cam, xs[i][0], xs[i][1])
    dirs[i] = d
    origins[i] = o
    back[i] = cameras.to_pixel(cam, o + d * 2.5)


def rays(cam: fs.Camera, width: int, height: int, xs: np.ndarray, device: str = "cpu"):
    """Directions, origins and the pixel each ray's point at distance 2.5 maps back to, for pixel positions
    ``xs`` (n × 2, pixels from the top-left)."""
    p = cam.params(width, height)
    n = len(xs)
    out = [wp.zeros(n, dtype=wp.vec3, device=device) for _ in range(3)]
    wp.launch(_round_trip, n, [p, wp.array(xs.astype(np.float32), dtype=wp.vec2, device=device), *out], device=device)
    return [a.numpy().astype(np.float64) for a in out]


def pixel_grid(width: int, height: int) -> np.ndarray:
    x, y = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    return np.stack([x.ravel(), y.ravel()], axis=1)


@pytest.mark.parametrize(
    "camera",
    [
        fs.Camera(projection="perspective", azimuth=30, elevation=20),
        fs.Camera(projection="ortho", azimuth=-50, elevation=70),
        fs.Camera(projection="fisheye", azimuth=10, elevation=-30),
        fs.Camera(projection="fisheye", fov=360),
        fs.Camera(projection="equirect", azimuth=120, elevation=45),
        fs.Camera(projection="perspective", stereo="side-by-side", stereo_eye="right", azimuth=15),
    ],
    ids=["perspective", "ortho", "fisheye-180", "fisheye-360", "equirect", "stereo-right-eye"],
)
def test_every_pixel_maps_to_a_unit_direction_and_back_to_itself(camera, device):
    width, height = (64, 32) if camera.projection == "equirect" else (48, 40)
    cam = camera.framed(BOUNDS, width / height)
    xs = pixel_grid(width, height)
    d, _, back = rays(cam, width, height, xs, device)
    seen = np.linalg.norm(d, axis=1) > 0
    np.testing.assert_allclose(np.linalg.norm(d[seen], axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(back[seen, :2], xs[seen], atol=2e-3)
    if camera.projection == "fisheye":  # the rest: outside the circle
        r = np.hypot(xs[:, 0] - width / 2, xs[:, 1] - height / 2) / (min(width, height) / 2)
        assert np.array_equal(seen, r <= 1)
    else:
        assert seen.all()


def test_the_180_fisheye_circle_is_the_hemisphere_in_front():
    cam = fs.Camera(projection="fisheye", azimuth=0, elevation=0).framed(BOUNDS, 1.0)
    assert cam.fov == 180 and cam.distance == 0  # the dome's defaults: the eye at the data's centre
    _, right, up, forward = cam.frame()
    size = 100
    angles = np.radians(np.arange(0, 360, 15))
    edge = np.stack([size / 2 + 0.5 * size * np.cos(angles), size / 2 - 0.5 * size * np.sin(angles)], axis=1)
    centre = np.array([[size / 2, size / 2]])
    inside = np.stack([size / 2 + 0.25 * size * np.cos(angles), size / 2 - 0.25 * size * np.sin(angles)], axis=1)
    d, o, _ = rays(cam, size, size, np.concatenate([centre, edge, inside]))
    np.testing.assert_allclose(o, 0.0, atol=1e-7)
    np.testing.assert_allclose(d[0], forward, atol=1e-6)
    rim = d[1 : 1 + len(angles)]
    np.testing.assert_allclose(rim @ forward, 0.0, atol=1e-6)  # the circle is 90° from the view
    np.testing.assert_allclose(rim @ right, np.cos(angles), atol=1e-6)
    np.testing.assert_allclose(rim @ up, np.sin(angles), atol=1e-6)
    np.testing.assert_allclose(d[1 + len(angles) :] @ forward, math.cos(math.pi / 4), atol=1e-6)  # equidistant
    d, _, _ = rays(cam, size, size, np.array([[1.0, 1.0], [size - 1.0, 2.0]]))
    assert np.all(d == 0)  # the corners see nothing


def test_the_equirect_image_spans_every_longitude_and_both_poles():
    cam = fs.Camera(projection="equirect", azimuth=0, elevation=0).framed(BOUNDS, 2.0)
    _, right, up, forward = cam.frame()
    w, h = 200, 100
    xs = np.array([[w / 2, h / 2], [w / 4, h / 2], [3 * w / 4, h / 2], [0.0, h / 2], [w / 2, 0.0], [w / 2, h]])
    d, _, _ = rays(cam, w, h, xs)
    np.testing.assert_allclose(d[0], forward, atol=1e-6)
    np.testing.assert_allclose(d[1], -right, atol=1e-6)  # a quarter to the left: 90° left
    np.testing.assert_allclose(d[2], right, atol=1e-6)
    np.testing.assert_allclose(d[3], -forward, atol=1e-6)  # the seam looks behind
    np.testing.assert_allclose(d[4], up, atol=1e-6)  # the top row: the north pole
    np.testing.assert_allclose(d[5], -up, atol=1e-6)
    # Every ray of a row has the row's latitude; the rows' solid angles add to the sphere's.
    d, _, _ = rays(cam, w, h, pixel_grid(w, h))
    lat = np.arcsin(np.clip(d @ up, -1, 1)).reshape(h, w)
    np.testing.assert_allclose(lat.std(axis=1), 0.0, atol=1e-5)  # (float32: arcsin loses digits at the poles)
    solid = (2 * np.pi / w) * (np.pi / h) * np.cos(lat).sum()
    assert solid == pytest.approx(4 * np.pi, rel=1e-4)


def test_ods_rays_start_on_the_eye_circle_tangent_to_their_direction():
    cam = fs.Camera(projection="equirect", stereo="top-bottom", eye_separation=0.2).framed(BOUNDS, 2.0)
    left, right_eye, w, h = cam.eyes(128, 128)
    assert (w, h) == (128, 64)
    for eye, sign in ((left, -1.0), (right_eye, 1.0)):
        eye = eye.framed(BOUNDS, w / h)
        centre, right, up, forward = eye.frame()
        d, o, _ = rays(eye, w, h, pixel_grid(w, h))
        offset = o - centre
        np.testing.assert_allclose(np.linalg.norm(offset, axis=1), 0.1, atol=1e-6)
        np.testing.assert_allclose(offset @ up, 0.0, atol=1e-6)
        np.testing.assert_allclose(np.einsum("ij,ij->i", offset, d), 0.0, atol=1e-6)  # tangent
        # the right eye is on the right of where its ray looks: offset ∝ d × up
        side = np.cross(d, up)
        assert np.all(sign * np.einsum("ij,ij->i", offset, side) >= -1e-7)


def test_stereo_eyes_are_parallel_and_agree_at_the_target():
    cam = fs.Camera(stereo="side-by-side", azimuth=20, elevation=10).framed(BOUNDS, 1.0)
    left, right, w, h = cam.eyes(96, 48)
    assert (w, h) == (48, 48)
    frames = [e.framed(BOUNDS, w / h) for e in (left, right)]
    (el, rl, ul, fl), (er, rr, ur, fr) = (f.frame() for f in frames)
    np.testing.assert_allclose(fl, fr)  # parallel eyes
    np.testing.assert_allclose(er - el, frames[0].eye_separation * rl, atol=1e-12)
    assert frames[0].eye_separation == pytest.approx(frames[0].distance / 30)
    target = np.array(frames[0].target)
    for f in frames:  # zero parallax at the target's depth: both eyes see it at their image centre
        d, o, _ = rays(f, w, h, np.array([[w / 2, h / 2]]))
        along = (target - o[0]) / np.linalg.norm(target - o[0])
        np.testing.assert_allclose(d[0], along, atol=1e-6)


def test_a_stereo_image_is_its_two_eyes_side_by_side_or_top_bottom(device):
    values = np.zeros((24, 24, 24), dtype=np.float32)
    values[4:20, 6:18, 8:16] = 1.0
    field = GridField(values, spacing=(1 / 24,) * 3)
    for layout, axis in (("side-by-side", 1), ("top-bottom", 0)):
        settings = fs.Scene(camera=fs.Camera(stereo=layout, azimuth=30), render=fs.RenderSettings(width=64, height=64))
        pair = fs.render(settings, field=field, device=device)
        assert pair.raw.shape == (64, 64, 4) and pair.scene.camera.stereo == layout
        halves = np.split(pair.raw, 2, axis=axis)
        assert not np.allclose(halves[0], halves[1])  # parallax
        for eye, half in zip(("left", "right"), halves, strict=True):
            cam = pair.scene.camera.model_copy(update=dict(stereo_eye=eye))
            size = dict(width=half.shape[1], height=half.shape[0])
            one = fs.render(pair.scene.model_copy(update=dict(camera=cam, render=pair.scene.render.model_copy(
                update=size))), field=field, device=device)  # fmt: skip
            np.testing.assert_array_equal(one.raw, half)


def sphere_grid(n: int = 96, radius: float = 0.8, rho: float = 2.0) -> GridField:
    """A uniform sphere of density ``rho`` and ``radius`` centred in [−1, 1]³, each voxel its volume fraction
    inside (4³ sub-samples), so the trilinear field's chords match the sphere's to O(voxel²)."""
    h = 2.0 / n
    sub = (np.arange(4) + 0.5) / 4 - 0.5
    c = -1.0 + (np.arange(n) + 0.5) * h
    frac = np.zeros((n, n, n), dtype=np.float64)
    for a in sub:
        for b in sub:
            for e in sub:
                x, y, z = np.meshgrid(c + a * h, c + b * h, c + e * h, indexing="ij")
                frac += (x * x + y * y + z * z <= radius * radius) / 64.0
    return GridField((rho * frac).astype(np.float32), spacing=(h,) * 3, origin=(-1.0, -1.0, -1.0))


@pytest.mark.parametrize("projection", ["equirect", "fisheye"])
def test_from_the_centre_of_a_uniform_sphere_every_pixel_sees_the_column_rho_r(projection, device):
    """The analytic oracle (issue 20): from the centre of a uniform sphere every direction's column is ρR, in
    a 360° view and inside a fisheye's circle; and under absorption alone each pixel's transmittance is
    e^{−κρR}."""
    field = sphere_grid()
    size = dict(width=64, height=32) if projection == "equirect" else dict(width=48, height=48)
    cam = fs.Camera(projection=projection, fov=200 if projection == "fisheye" else None, azimuth=17, elevation=11)
    column = fs.render(fs.Scene(camera=cam, render=fs.RenderSettings(mode="projection", step=0.005, **size)),
                       field=field, device=device).raw  # fmt: skip
    seen = column > 0
    if projection == "fisheye":
        y, x = np.mgrid[: size["height"], : size["width"]] + 0.5
        inside = np.hypot(x - 24, y - 24) <= 24
        assert np.array_equal(seen, inside)
    else:
        assert seen.all()
    np.testing.assert_allclose(column[seen], 2.0 * 0.8, rtol=5e-3)
    tf = fs.TransferFunction(colors=[(0, 1, 1, 1), (1, 1, 1, 1)], scale="linear", vmin=0, vmax=2.0,
                             opacity=[(0, 0), (1, 1)], unit_distance=1.0)  # fmt: skip
    dvr = fs.render(fs.Scene(camera=cam, transfer=tf, render=fs.RenderSettings(step=0.005, **size)),
                    field=field, device=device).raw  # fmt: skip
    # Opacity rises linearly to 1 per unit distance at ρ = vmax = 2: σ = ρ / 2, so τ = ρR / 2 = 0.8.
    np.testing.assert_allclose(dvr[..., 3][seen], 1 - np.exp(-0.8), rtol=5e-3)


def test_an_eye_inside_the_data_draws_the_box_around_it(device):
    """A constant field in a box seen from an eye inside it: each ray's column is the value × its distance to
    the box's faces (exact for a constant: the midpoint rule and the trilinear field are exact)."""
    field = GridField(np.full((8, 8, 8), 3.0, dtype=np.float32), spacing=(0.25,) * 3, origin=(-1, -1, -1))
    eye = (0.3, -0.2, 0.1)
    cam = fs.Camera(projection="equirect", eye=eye, azimuth=40, elevation=-20)
    w, h = 48, 24
    image = fs.render(fs.Scene(camera=cam, render=fs.RenderSettings(mode="projection", width=w, height=h, step=0.01)),
                      field=field, device=device)  # fmt: skip
    d, o, _ = rays(image.scene.camera, w, h, pixel_grid(w, h))
    with np.errstate(divide="ignore"):
        exit_t = np.min(np.where(d > 0, (1 - o) / d, np.where(d < 0, (-1 - o) / d, np.inf)), axis=1)
    np.testing.assert_allclose(image.raw.ravel(), 3.0 * exit_t, rtol=2e-4)


def test_camera_settings_that_cannot_be_drawn_are_refused_in_one_line():
    for bad, words in (
        (dict(projection="perspective", fov=200), "too wide for a perspective view"),
        (dict(projection="fisheye", fov=400), "camera.fov"),
        (dict(projection="ortho", stereo="side-by-side"), "no stereo pair"),
        (dict(projection="fisheye", stereo="top-bottom"), "no stereo pair"),
        (dict(up=(0.0, 0.0, 0.0)), "must not be zero"),
        (dict(eye_separation=-1.0), "camera.eye_separation"),
    ):
        with pytest.raises(InvalidParameterError, match=words) as e:
            fs.Camera(**bad)
        assert "\n" not in str(e.value)
    with pytest.raises(InvalidParameterError, match="even width"):
        fs.Camera(stereo="side-by-side").eyes(33, 32)


def test_cli_draws_fisheye_equirect_and_stereo_and_refuses_bad_cameras(tmp_path, capsys):
    from PIL import Image

    from fieldscope.cli import main

    base = ["render", "--demo", "marschner_lobb", "--json"]
    for extra, shape in (
        (["--camera", "equirect", "--width", "64", "--height", "32"], (32, 64)),
        (["--camera", "fisheye", "--fov", "220", "--width", "40", "--height", "40"], (40, 40)),
        (["--camera", "stereo", "--width", "64", "--height", "32"], (32, 64)),
        (["--camera", "equirect", "--stereo", "top-bottom", "--width", "64", "--height", "64"], (64, 64)),
        (["--eye", "0.1,0.2,3", "--target", "0,0,0", "--width", "32", "--height", "32"], (32, 32)),
    ):
        out = tmp_path / "view.png"
        assert main([*base, *extra, "-o", str(out)]) == 0, capsys.readouterr().err
        capsys.readouterr()
        assert np.asarray(Image.open(out)).shape[:2] == shape
    for extra, words in (
        (["--camera", "fisheye", "--fov", "400"], "camera.fov"),
        (["--camera", "ortho", "--stereo", "top-bottom"], "no stereo pair"),
        (["--camera", "stereo", "--width", "33"], "even width"),
        (["--eye", "1,2"], "--eye: expected 3 numbers"),
        (["--eye", "1,2,nan"], "--eye: numbers must be finite"),
    ):
        out = tmp_path / "bad.png"
        assert main([*base, *extra, "-o", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err and not out.exists()


RHO0 = 2.0
#: An eye inside the unit box, off every lattice plane.
INSIDE = (0.61, 0.43, 0.57)


def uniform_fields() -> dict:
    """The unit box at uniform density RHO0, as each field kind holds it (periodic where the kind has boxes,
    so an SPH lattice's density stays RHO0 up to the faces)."""
    from fieldscope.fields import SphField, VoronoiField
    from fieldscope.fields.sheet import SheetField

    n = 10
    c = (np.arange(n) + 0.5) / n
    lattice = np.stack(np.meshgrid(c, c, c, indexing="ij"), axis=-1).reshape(-1, 3)
    return {
        "grid": GridField(np.full((n, n, n), RHO0, dtype=np.float32), spacing=(1 / n,) * 3),
        "sph": SphField(
            lattice,
            np.full(n**3, 2.4 / n),
            np.full(n**3, RHO0 / n**3),
            densities=np.full(n**3, RHO0),
            kernel="wendland_c2",
            box=1.0,
        ),  # fmt: skip
        "voronoi": VoronoiField(
            lattice, np.full(n**3, 1.0 / n**3), {"density": np.full(n**3, RHO0)}, box=1.0, boundary="periodic"
        ),  # fmt: skip
        "sheet": SheetField(lattice, particle_mass=RHO0 / n**3, box=1.0),
    }


def box_exit(cam: fs.Camera, w: int, h: int, offset=(0.0, 0.0)) -> np.ndarray:
    """Each pixel-centre ray's distance to the unit box's faces (the eye inside it); with ``offset``, each ray
    through the pixel centre shifted by that many pixels."""
    d, o, _ = rays(cam, w, h, pixel_grid(w, h) + np.asarray(offset))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, (1 - o) / d, np.where(d < 0, -o / d, np.inf))
    return t.min(axis=1).reshape(h, w)


DRAWN = [(name, mode) for name in renderers.names() for mode in renderers.get(name).modes
         if mode in ("dvr", "projection")]  # fmt: skip


@pytest.mark.parametrize(("renderer", "mode"), DRAWN, ids=[f"{r}-{m}" for r, m in DRAWN])
def test_every_renderer_draws_a_360_view_from_inside_a_uniform_box(renderer, mode, device):
    """Every renderer and mode draws the equirect camera with the eye inside the data: each pixel's column is
    ρ₀ × its ray's distance to the box's faces, and under absorption alone its opacity is 1 − e^{−σ ρ₀ L}."""
    r = renderers.get(renderer)
    field = uniform_fields()[r.kinds[0]]
    w, h = 48, 24
    tf = ABSORBING if mode == "dvr" else fs.TransferFunction()
    scene = fs.Scene(camera=fs.Camera(projection="equirect", eye=INSIDE, azimuth=25, elevation=-15), transfer=tf,
                     render=fs.RenderSettings(mode=mode, width=w, height=h, renderer=renderer))  # fmt: skip
    image = fs.render(scene, field=field, device=device)
    length = box_exit(image.scene.camera, w, h)
    expected = RHO0 * length if mode == "projection" else 1 - np.exp(-RHO0 * length / (10.0 * 0.5))
    got = image.raw if mode == "projection" else image.raw[..., 3]
    error = np.abs(got - expected) / expected
    median, worst = BOUNDS_BY_RENDERER.get(renderer, (1e-3, 1e-2))
    assert np.median(error) < median and error.max() < worst, (np.median(error), error.max())


#: Absorption only, extinction linear in ρ: σ(ρ) = ρ / (vmax × unit_distance).
ABSORBING = fs.TransferFunction(colors=[(0, 1, 1, 1), (1, 1, 1, 1)], opacity=[(0, 0), (1, 1)], scale="linear",
                                vmin=0.0, vmax=10.0, unit_distance=0.5)  # fmt: skip
#: (median, largest) relative errors of the renderers whose box is not exactly uniform: an SPH lattice's sums
#: wiggle by ~1e-3 and fall near the faces, which the rays that leave the box soon see most of; Voronoi cells
#: drawn as SPH particles (yt's supports) are further from uniform.
BOUNDS_BY_RENDERER = {
    "exact": (3e-3, 0.15),
    "stochastic": (3e-3, 0.15),
    "resampled": (3e-3, 0.15),
    "sph-proxy": (4e-2, 0.35),
}


def test_an_image_offset_shifts_every_pixel_s_ray_and_maps_back():
    """A rasteriser's sub-pixel sample (``CameraParams.offset``): the ray of pixel position p is the unshifted
    ray of p + offset for every projection, and :func:`to_pixel` inverts it."""
    xs = pixel_grid(16, 8)
    for camera in (fs.Camera(projection=k, azimuth=20, elevation=10) for k in cameras.PROJECTIONS):
        cam = camera.framed(BOUNDS, 2.0)
        p = cam.params(16, 8)
        shift = np.array(cameras.subpixel(5))
        p.offset = wp.vec2(*shift)
        out = [wp.zeros(len(xs), dtype=wp.vec3) for _ in range(3)]
        wp.launch(_round_trip, len(xs), [p, wp.array(xs.astype(np.float32), dtype=wp.vec2), *out])
        d, o, back = (a.numpy().astype(np.float64) for a in out)
        d0, o0, _ = rays(cam, 16, 8, xs + shift)
        np.testing.assert_allclose(d, d0, atol=1e-6)
        np.testing.assert_allclose(o, o0, atol=1e-6)
        seen = np.linalg.norm(d, axis=1) > 0
        np.testing.assert_allclose(back[seen, :2], xs[seen], atol=2e-3)


def test_subpixel_offsets_start_at_the_centre_and_fill_the_pixel():
    offsets = np.array([cameras.subpixel(k) for k in range(64)])
    assert tuple(offsets[0]) == (0.0, 0.0)
    assert np.all((offsets >= -0.5) & (offsets < 0.5))
    cells = np.floor((offsets + 0.5) * 4).astype(int)  # every 4 × 4 sub-cell of the pixel is sampled
    assert len({tuple(c) for c in cells}) == 16
    np.testing.assert_allclose(offsets.mean(axis=0), 0.0, atol=0.02)


SHEET_VIEWS = [
    fs.Camera(projection="perspective", eye=INSIDE, azimuth=25, elevation=-15, fov=100),
    fs.Camera(projection="fisheye", eye=INSIDE, azimuth=25, elevation=-15),
    fs.Camera(projection="equirect", eye=INSIDE, azimuth=25, elevation=-15),
]


@pytest.mark.parametrize("renderer", ["psea", "psea-exact"])
@pytest.mark.parametrize("camera", SHEET_VIEWS, ids=[c.projection for c in SHEET_VIEWS])
def test_rasterised_sheet_frames_average_the_rays_over_each_pixel(camera, renderer, device):
    """``frames`` N draws the rasterised sheet N times at sub-pixel offsets: each pixel is the mean of ρ₀ ×
    the box-exit distance of the N shifted rays, through the scan lines (perspective) and the bounding-ball
    rectangles with the ray table (fisheye, equirect) alike."""
    field = uniform_fields()["sheet"]
    w, h = (48, 24) if camera.projection == "equirect" else (32, 32)
    frames = 3
    scene = fs.Scene(camera=camera, render=fs.RenderSettings(mode="projection", width=w, height=h, frames=frames,
                                                             renderer=renderer))  # fmt: skip
    image = fs.render(scene, field=field, device=device)
    assert image.extra["block_pairs"] > 0
    shifted = np.array([box_exit(image.scene.camera, w, h, cameras.subpixel(k)) for k in range(frames)])
    seen = np.isfinite(shifted)  # a fisheye's shifted rays leave its circle at its rim
    expected = RHO0 * np.where(seen, shifted, 0.0).mean(axis=0)
    assert np.array_equal(image.raw > 0, seen.any(axis=0))
    np.testing.assert_allclose(image.raw, expected, rtol=1e-3)

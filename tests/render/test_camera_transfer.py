"""Camera conventions, auto framing, and transfer-function defaults and baking."""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.errors import InvalidParameterError
from fieldscope.fields import GridField

BOUNDS = np.array([[0.0, 0.0, 0.0], [2.0, 4.0, 6.0]])


def test_azimuth_zero_looks_down_minus_z_with_x_right_y_up():
    cam = fs.Camera(azimuth=0, elevation=0).framed(BOUNDS, 1.0)
    eye, right, up, forward = cam.frame()
    np.testing.assert_allclose(forward, [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(right, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(up, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(eye[:2], [1.0, 2.0])


@pytest.mark.parametrize("up", ["+x", "-x", "+y", "-y", "+z", "-z"])
def test_every_up_axis_gives_a_right_handed_frame(up):
    cam = fs.Camera(up=up, azimuth=25, elevation=10).framed(BOUNDS, 1.0)
    _, right, cam_up, forward = cam.frame()
    np.testing.assert_allclose(np.cross(right, cam_up), -forward, atol=1e-12)
    axis = {"x": 0, "y": 1, "z": 2}[up[1]]
    assert np.sign(cam_up[axis]) == (1 if up[0] == "+" else -1)


def test_auto_framing_keeps_the_data_in_view():
    for projection in ("perspective", "ortho"):
        for az, el in [(0, 0), (45, 30), (170, -80)]:
            cam = fs.Camera(projection=projection, azimuth=az, elevation=el).framed(BOUNDS, 1.5)
            eye, right, up, forward = cam.frame()
            p = cam.params(150, 100)
            corners = np.array([[x, y, z] for x in BOUNDS[:, 0] for y in BOUNDS[:, 1] for z in BOUNDS[:, 2]])
            rel = corners - eye
            depth = rel @ forward
            assert np.all(depth > 0)
            u, v = rel @ right, rel @ up
            if projection == "perspective":
                u, v = u / depth, v / depth
            assert np.all(np.abs(u) <= p.half_w) and np.all(np.abs(v) <= p.half_h)


def test_camera_sees_what_it_should(device):
    """A blob at +x shows up on the right of the image, a blob at +y at the top."""
    v = np.zeros((16, 16, 16), dtype=np.float32)
    v[13, 8, 8] = 1.0  # +x
    v[8, 13, 8] = 0.5  # +y
    f = GridField(v)
    r = fs.render(
        fs.Scene(render=fs.RenderSettings(mode="mip", width=32, height=32, interpolation="nearest")),
        field=f,
        device=device,
    )
    iy, ix = np.unravel_index(np.nanargmax(r.raw), r.raw.shape)
    assert ix > 20 and 12 <= iy <= 19
    half = np.argwhere(np.isclose(r.raw, 0.5))
    assert half[:, 0].max() < 12  # the +y voxel is in the upper rows


def test_default_range_is_the_1st_to_99th_percentile():
    rng = np.random.default_rng(0)
    values = rng.normal(10, 2, (20, 20, 20)).astype(np.float32)
    tf = fs.TransferFunction().resolved(GridField(values))
    lo, hi = np.percentile(values, [1, 99])
    assert tf.vmin == pytest.approx(lo, rel=1e-6) and tf.vmax == pytest.approx(hi, rel=1e-6)


def test_histogram_counts_every_value():
    values = np.arange(1000, dtype=np.float32).reshape(10, 10, 10)
    counts, edges = GridField(values).histogram(bins=10)
    assert counts.sum() == 1000 and np.all(counts == 100) and edges[0] == 0 and edges[-1] == 999
    log_counts, log_edges = GridField(values).histogram(bins=3, log=True)
    assert log_counts.sum() == 999 and log_edges[0] == 0  # log10 of the positive values: 1 .. 999


def test_log_scale_uses_positive_values_and_rejects_bad_range():
    values = np.concatenate([np.zeros(500), np.logspace(-3, 3, 1500)]).reshape(20, 10, 10)
    tf = fs.TransferFunction(scale="log").resolved(GridField(values))
    assert tf.vmin > 0 and tf.vmax < 1000.1
    s = tf.normalise(np.array([tf.vmin, np.sqrt(tf.vmin * tf.vmax), tf.vmax, 0.0]))
    np.testing.assert_allclose(s, [0, 0.5, 1, 0], atol=1e-12)
    with pytest.raises(InvalidParameterError, match="vmin > 0"):
        fs.TransferFunction(scale="log", vmin=-1, vmax=1).resolved(GridField(values))


def test_bake_and_gaussians():
    tf = fs.TransferFunction(
        opacity=[(0, 0), (1, 0)], gaussians=[(0.5, 0.1, 2.0)], vmin=0, vmax=1, unit_distance=0.5, resolution=101
    )
    lut = tf.bake()
    assert lut.shape == (101, 4) and lut.dtype == np.float32
    assert lut[50, 3] == pytest.approx(4.0)  # height 2 / unit distance 0.5
    assert lut[0, 3] == pytest.approx(4.0 * np.exp(-12.5), rel=1e-5)
    assert tf.is_transparent(np.array([0.0]), np.array([0.0]))[0] == np.False_  # Gaussian tails are > 0
    step = fs.TransferFunction(opacity=[(0, 0), (0.5, 0), (0.6, 1), (1, 1)], vmin=0, vmax=1, unit_distance=1.0)
    assert list(step.is_transparent(np.array([0.0, 0.2, 0.45]), np.array([0.1, 0.55, 0.49]))) == [True, False, True]


def test_unknown_colormap_is_a_clear_error():
    with pytest.raises(InvalidParameterError, match="unknown colormap 'nope'"):
        fs.TransferFunction(colormap="nope")
    for name in ("\r", "a\nb"):  # a session's hostile name stays a one-line message (found by the fuzzer)
        with pytest.raises(InvalidParameterError) as e:
            fs.TransferFunction(colormap=name)
        assert "\n" not in str(e.value) and "\r" not in str(e.value)


def test_a_nearly_constant_positive_field_is_drawn_from_zero():
    """A liquid's density (±1 %) would turn its wiggles into colour noise; the auto range starts at 0.
    A field that really varies keeps its 1st–99th percentile range."""

    rng = np.random.default_rng(0)
    water = GridField(1000.0 + rng.uniform(-10, 10, (8, 8, 8)))
    tf = fs.TransferFunction().resolved(water)
    assert tf.scale == "linear" and tf.vmin == 0.0 and tf.vmax == pytest.approx(1010, abs=1)
    ramp = GridField(np.linspace(1.0, 100.0, 512).reshape(8, 8, 8))
    assert fs.TransferFunction().resolved(ramp).vmin == pytest.approx(np.percentile(ramp.values, 1), rel=1e-3)


@pytest.mark.parametrize(
    "camera",
    [dict(zoom=1e-40), dict(projection="ortho", zoom=1e-40), dict(distance=1e300), dict(target=(0.0, 0.0, 1e38))],
)
def test_a_view_beyond_single_precision_is_refused(camera):
    """Finite in float64, infinite as the device's float32: the rays would be NaN and the image silently blank."""
    field = GridField(np.ones((4, 4, 4), np.float32), spacing=(1.0, 1.0, 1.0))
    scene = fs.Scene(camera=fs.Camera(**camera), render=fs.RenderSettings(width=8, height=8))
    with pytest.raises(InvalidParameterError, match=r"^camera: the eye at \(.*\) .* is beyond single precision"):
        fs.render(scene, field=field, device="cpu")


def test_non_finite_transfer_functions_are_refused():
    with pytest.raises(InvalidParameterError, match=r"^transfer\.gaussians\.0\.2: Input should be a finite number"):
        fs.TransferFunction(gaussians=[(0.5, 0.1, float("inf"))])
    with pytest.raises(InvalidParameterError, match=r"^transfer\.gaussians: Value error, a gaussian's width must be"):
        fs.TransferFunction(gaussians=[(0.5, 0.0, 1.0)])  # today: a NaN opacity table
    with pytest.raises(InvalidParameterError, match=r"^transfer\.colors\.0\.1: Input should be a finite number"):
        fs.TransferFunction(colors=[(0.0, float("nan"), 0.0, 0.0)])


@pytest.mark.parametrize("scale", ["linear", "log"])
@pytest.mark.parametrize("colors", [[], [(0.0, 0.1, 0.2, 0.3), (1.0, 0.9, 0.5, 0.0)]])
def test_the_8_bit_mapping_is_the_rounded_float_mapping(scale, colors):
    """The 8-bit lookup table gives the bytes of rounding the float colours, background and all."""
    from fieldscope.render.film import to_uint8

    image = np.random.default_rng(3).lognormal(0.0, 2.0, (40, 50))
    image[3, 4], image[5, 6], image[0, 0] = np.nan, np.inf, 0.0
    tf = fs.TransferFunction(colormap="magma", colors=colors, scale=scale, vmin=0.05, vmax=20.0, unit_distance=1.0)
    background = (0.2, 0.4, 0.6)
    np.testing.assert_array_equal(tf.map_scalar8(image, background), to_uint8(tf.map_scalar(image, background)))

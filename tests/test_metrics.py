"""Image metrics against values computed by hand."""

from __future__ import annotations

import numpy as np
import pytest

from fieldscope import metrics
from fieldscope.errors import InvalidParameterError


def test_identical_images():
    a = np.random.default_rng(0).integers(0, 256, (32, 32, 3), dtype=np.uint8)
    m = metrics.compare(a, a.copy())
    assert m["rmse_255"] == 0 and m["psnr"] == np.inf and m["ssim"] == pytest.approx(1.0)


def test_rmse_and_psnr_known_values():
    a = np.zeros((10, 10), np.uint8)
    b = a.copy()
    b[:5] = 20  # half the pixels differ by 20: RMSE = sqrt(200)
    m = metrics.compare(a, b)
    assert m["rmse_255"] == pytest.approx(np.sqrt(200))
    assert m["rmse_linear"] == pytest.approx(np.sqrt(200) / 255)
    assert m["psnr"] == pytest.approx(20 * np.log10(255 / np.sqrt(200)))


def test_float_images_use_their_own_units():
    a = np.linspace(0, 2, 100).reshape(10, 10)
    m = metrics.compare(a + 0.1, a)
    assert m["rmse_255"] is None and m["rmse_linear"] == pytest.approx(0.1)
    assert m["psnr"] == pytest.approx(20 * np.log10(2 / 0.1))


def test_ssim_drops_with_noise_and_with_structure_change():
    rng = np.random.default_rng(1)
    x = np.tile(np.linspace(0, 255, 64), (64, 1))
    noisy = x + rng.normal(0, 20, x.shape)
    flipped = x[:, ::-1]
    s_noise, s_flip = metrics.ssim(noisy, x), metrics.ssim(flipped, x)
    assert 0.2 < s_noise < 0.99 and s_flip < s_noise


def test_ssim_matches_the_closed_form_for_constant_images():
    # Constant images: SSIM = (2 μa μb + C1) / (μa² + μb² + C1), the luminance term alone.
    a, b = np.full((20, 20), 100.0), np.full((20, 20), 120.0)
    b[0, 0] = 120.0 + 1e-9
    c1 = (0.01 * 255) ** 2
    expected = (2 * 100 * 120 + c1) / (100**2 + 120**2 + c1)
    assert metrics.ssim(a.astype(np.uint8), b.astype(np.uint8)) == pytest.approx(expected, rel=1e-9)


def test_shape_mismatch():
    with pytest.raises(InvalidParameterError, match="differ in shape"):
        metrics.compare(np.zeros((4, 4)), np.zeros((4, 5)))

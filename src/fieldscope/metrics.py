"""Image-quality metrics: RMSE (0–255 and linear), PSNR, SSIM and error maps.

Images are compared as float64. 8-bit images (PNG) are compared on the 0–255 scale and, "linear", on
[0, 1]; float images (``.npy``, e.g. ``--save-raw``) on their own values, with the reference's range as
the peak for PSNR and SSIM. SSIM follows Wang, Bovik, Sheikh & Simoncelli (2004, IEEE TIP 13(4)):
Gaussian window σ = 1.5 px, K1 = 0.01, K2 = 0.03, averaged over pixels and channels.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .errors import InvalidParameterError


def _pair(a, b) -> tuple[np.ndarray, np.ndarray, float, bool]:
    a, b = np.asarray(a), np.asarray(b)
    eight_bit = a.dtype == np.uint8 and b.dtype == np.uint8
    if a.ndim == 3 and b.ndim == 3 and a.shape[2] != b.shape[2]:
        n = min(a.shape[2], b.shape[2], 3)  # compare RGB when one image has alpha
        a, b = a[..., :n], b[..., :n]
    if a.shape != b.shape:
        raise InvalidParameterError(f"images differ in shape: {a.shape} vs {b.shape}")
    a, b = a.astype(np.float64), b.astype(np.float64)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        fin = np.isfinite(a) & np.isfinite(b)
        a, b = np.where(fin, a, 0.0), np.where(fin, b, 0.0)
    peak = 255.0 if eight_bit else float(b.max() - b.min()) or 1.0
    return a, b, peak, eight_bit


def rmse(a, b) -> float:
    """Root-mean-square difference in the images' own units (0–255 for 8-bit images)."""
    a, b, _, _ = _pair(a, b)
    return float(np.sqrt(np.mean((a - b) ** 2)))


def psnr(a, b) -> float:
    """Peak signal-to-noise ratio in dB (peak 255 for 8-bit images, else the range of ``b``)."""
    a, b, peak, _ = _pair(a, b)
    e = float(np.sqrt(np.mean((a - b) ** 2)))
    return math.inf if e == 0 else 20.0 * math.log10(peak / e)


def _gaussian_filter(x: np.ndarray, sigma: float = 1.5, radius: int = 5) -> np.ndarray:
    """Separable Gaussian blur of a 2-D array, edges reflected."""
    t = np.arange(-radius, radius + 1)
    w = np.exp(-0.5 * (t / sigma) ** 2)
    w /= w.sum()
    for axis in (0, 1):
        pad = [(radius, radius) if ax == axis else (0, 0) for ax in range(2)]
        p = np.pad(x, pad, mode="reflect")
        n = x.shape[axis]
        x = sum(w[i] * np.take(p, np.arange(i, i + n), axis=axis) for i in range(2 * radius + 1))
    return x


def ssim_map(a, b) -> np.ndarray:
    """Per-pixel SSIM (averaged over channels), H×W."""
    a, b, peak, _ = _pair(a, b)
    if a.ndim == 2:
        a, b = a[..., None], b[..., None]
    c1, c2 = (0.01 * peak) ** 2, (0.03 * peak) ** 2
    maps = []
    for c in range(a.shape[2]):
        x, y = a[..., c], b[..., c]
        mx, my = _gaussian_filter(x), _gaussian_filter(y)
        sxx = _gaussian_filter(x * x) - mx * mx
        syy = _gaussian_filter(y * y) - my * my
        sxy = _gaussian_filter(x * y) - mx * my
        maps.append(((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2)))
    return np.mean(maps, axis=0)


def ssim(a, b) -> float:
    """Mean structural similarity (1 = identical)."""
    return float(np.mean(ssim_map(a, b)))


def error_map(a, b) -> np.ndarray:
    """|a − b| (max over channels) coloured with ``magma`` as an 8-bit RGB image, full scale = max error."""
    import matplotlib

    a, b, _, _ = _pair(a, b)
    e = np.abs(a - b)
    if e.ndim == 3:
        e = e.max(axis=2)
    top = float(e.max()) or 1.0
    return (np.asarray(matplotlib.colormaps["magma"](e / top))[..., :3] * 255).round().astype(np.uint8)


def compare(a, b, error_image: str | Path | None = None) -> dict:
    """All metrics between the image ``a`` and the reference ``b``.

    Parameters
    ----------
    a, b : numpy.ndarray or str or pathlib.Path
        The images: arrays (H×W or H×W×C), PNG/JPEG files (compared as 8-bit) or ``.npy`` files (float, e.g.
        from ``--save-raw``). They must have the same height and width; when only one has an alpha
        channel, RGB is compared. Pixels non-finite in either image (NaN where a MIP ray met nothing) are
        set to 0 in both.
    error_image : str or pathlib.Path, optional
        Where to write the error map: ``|a − b|`` (maximum over channels) as an 8-bit ``magma`` PNG whose full
        scale is the largest error.

    Returns
    -------
    dict
        ``rmse_255``: root-mean-square difference on the 0–255 scale (``None`` unless both images are
        8-bit); ``rmse_linear``: the same on [0, 1] for 8-bit images, else in the images' own units;
        ``psnr``: peak signal-to-noise ratio in dB (peak 255 for 8-bit images, else the range of ``b``;
        ``inf`` for identical images); ``ssim``: mean structural similarity (Wang et al. 2004; 1 =
        identical); ``max_abs``: the largest absolute difference in the images' own units; ``shape``: the
        compared shape; and ``error_image``, the path written, when asked.

    Raises
    ------
    fieldscope.errors.InvalidParameterError
        The images differ in shape.
    fieldscope.errors.DataError
        A path is missing or is not a readable image or ``.npy`` file.
    """
    from .render.film import read_image

    a = read_image(a) if isinstance(a, (str, Path)) else np.asarray(a)
    b = read_image(b) if isinstance(b, (str, Path)) else np.asarray(b)
    x, y, _, eight_bit = _pair(a, b)
    e = rmse(a, b)
    out = {
        "rmse_255": e if eight_bit else None,
        "rmse_linear": e / 255.0 if eight_bit else e,
        "psnr": psnr(a, b),
        "ssim": ssim(a, b),
        "max_abs": float(np.max(np.abs(x - y))) if x.size else 0.0,
        "shape": list(x.shape),
    }
    if error_image is not None:
        from .render.film import write_png

        write_png(error_image, error_map(a, b))
        out["error_image"] = str(error_image)
    return out


def volume_psnr(a, b) -> float:
    """PSNR (dB) of the volume ``a`` against the reference ``b`` on ``b``'s value range (float64 sums)."""
    x, y = np.asarray(a, np.float64), np.asarray(b, np.float64)
    span = float(y.max() - y.min()) or 1.0
    e = math.sqrt(float(np.mean((x - y) ** 2)))
    return math.inf if e == 0 else 20.0 * math.log10(span / e)

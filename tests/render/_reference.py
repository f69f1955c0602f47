"""A plain numpy reference integrator of orthographic images, for any field with a point sampler.

Every ray is laid out and integrated the way the kernels do it (segments of ``render.step`` from the ray's
entry into the field's bounds, the last one shortened at the exit, one sample per segment at its midpoint)
but in float64, one pixel at a time, with the values from ``sample(points)``. DVR classifies each sample
through the transfer function's tables and composites front to back; ``mip`` takes the largest sample,
``projection`` the midpoint-rule integral, ``slice`` the value where the ray crosses the plane. Misses
follow :data:`fieldscope.render.renderer.MISS_CONVENTION`.
"""

from __future__ import annotations

import numpy as np


def pixel_rays(scene):
    """Origins ``(H, W, 3)`` and the direction of the orthographic camera's pixel-centre rays."""
    r, cam = scene.render, scene.camera
    assert cam.projection == "ortho"
    eye, right, up, forward = cam.frame()
    half_h = cam.ortho_height / 2
    half_w = half_h * r.width / r.height
    u = (2 * (np.arange(r.width) + 0.5) / r.width - 1) * half_w
    v = (1 - 2 * (np.arange(r.height) + 0.5) / r.height) * half_h
    origins = eye + right * u[None, :, None] + up * v[:, None, None]
    return origins, forward


def reference_image(scene, bounds, sample) -> np.ndarray:
    """The image of ``scene`` (resolved, orthographic) of the field inside ``bounds`` sampled by ``sample``."""
    r = scene.render
    origins, d = pixel_rays(scene)
    lo, hi = np.asarray(bounds[0], dtype=np.float64), np.asarray(bounds[1], dtype=np.float64)
    channels = 4 if r.mode == "dvr" else 1
    image = np.zeros((r.height, r.width, channels))
    for py in range(r.height):
        for px in range(r.width):
            image[py, px] = _pixel(scene, origins[py, px], d, lo, hi, sample)
    return image if channels == 4 else image[..., 0]


def _pixel(scene, o, d, lo, hi, sample):
    r = scene.render
    with np.errstate(divide="ignore", invalid="ignore"):
        ta, tb = (lo - o) / d, (hi - o) / d
    ta = np.where(np.abs(d) < 1e-20, np.where((o >= lo) & (o <= hi), -np.inf, np.inf), ta)
    tb = np.where(np.abs(d) < 1e-20, np.where((o >= lo) & (o <= hi), np.inf, -np.inf), tb)
    t0 = max(np.max(np.minimum(ta, tb)), 0.0)
    t1 = np.min(np.maximum(ta, tb))
    if r.mode == "slice":
        a = "xyz".index(r.slice_axis)
        if abs(d[a]) < 1e-20:
            return [np.nan]
        t = (r.slice_position - o[a]) / d[a]
        return [sample((o + d * t)[None])[0]] if t0 <= t <= t1 else [np.nan]
    if not t1 > t0:
        return [0.0, 0.0, 0.0, 0.0] if r.mode == "dvr" else [0.0 if r.mode == "projection" else np.nan]
    nseg, nfull = int(np.ceil((t1 - t0) / r.step)), int((t1 - t0) / r.step)
    k = np.arange(nseg)
    seg = np.where(k < nfull, r.step, t1 - (t0 + k * r.step))
    t = np.where(k < nfull, t0 + (k + 0.5) * r.step, t1 - 0.5 * seg)
    values = sample(o + d * t[:, None])
    if r.mode == "mip":
        return [values.max()]
    if r.mode == "projection":
        return [float((values * seg).sum())]
    return _composite(scene.transfer, r, values, seg, k < nfull)


def _composite(tf, r, values, seg, full):
    step_lut = tf.step_lut(r.step).astype(np.float64)
    lut = tf.bake().astype(np.float64)
    n = tf.resolution
    colour, trans = np.zeros(3), 1.0
    for v, s, whole in zip(values, seg, full, strict=True):
        uu = tf.normalise(np.asarray(v)) * (n - 1)
        i = min(int(uu), n - 2)
        f = uu - i
        if whole:
            e = step_lut[i] * (1 - f) + step_lut[i + 1] * f
        else:
            e = lut[i] * (1 - f) + lut[i + 1] * f
            a = 1 - np.exp(-e[3] * s)
            e = np.array([e[0] * a, e[1] * a, e[2] * a, a])
        colour += e[:3] * trans
        trans *= 1 - e[3]
        if trans < r.min_transmittance:
            break
    return [*colour, 1 - trans]

"""A numpy model of psea's resolve, to weigh depth-slice designs on the exact reference's event lists.

``bench_psea.py --options`` calls :func:`options`. Every pixel's events are drawn by the ``count`` and
``fill`` rasteriser passes of ``psea-exact`` and sorted; the k nearest are the k-buffer (it keeps exactly
those, in any order of arrival), the rest are binned into a slice layout and drawn the way a design would
draw them, in float64 (the kernels' float32 rounding is far below the designs' differences: the model's
plain slices and marks reproduce the kernels' RMSE to 0.01). Designs:

* the slices' layout: the view's depth range for every pixel, logarithmic from the eye (Kaehler 2018;
  psea before issue 19); the pixel's ray span through the data's box; that span from its k-th event on,
  which would take a pass before the rasteriser's (the bound of a layout starting behind the k-buffer);
* the spacing across the span: logarithmic from a virtual eye ``origin`` × span before its start (1e9: even;
  the kernels' :data:`~fieldscope.render.integrators.psea.SLICE_ORIGIN`);
* what a slice keeps: D and P only, drawn at the slice's mean density (``mean``); the depth of its nearest
  and farthest event, drawn between them (``marks``, 8-bit cells as the kernels keep them); or the first
  and second moments of its excess density, drawn as one box of that centroid and width (``moments``).

Memory at 512² and k = 16 caps the slices: 12 bytes each for D and P and 20 with moments, a double D each
(256 and 153 slices fill 800 MiB); 12 with marks, a pair of slices sharing a double D (254 slices; 14 bytes
and 218 slices with a double D each).
"""

from __future__ import annotations

import numpy as np
import warp as wp

import fieldscope as fs
from fieldscope.render.integrators import psea_plan

#: Image size of the modelled frames (the per-pixel error does not depend on it: 512² gave the same RMSE).
SIZE = 256
#: (label, k, slices, layout, spacing origin, what a slice keeps)
DESIGNS = [
    ("plain, view range, log from the eye, N=256 (before issue 19)", 16, 256, "view", None, "mean"),
    ("plain, ray span, origin 0.2, N=256", 16, 256, "span", 0.2, "mean"),
    ("plain, from the k-th event, origin 0.2, N=256 (a pre-pass)", 16, 256, "kth", 0.2, "mean"),
    ("moments box, ray span, origin 0.2, N=153", 16, 153, "span", 0.2, "moments"),
    ("marks, view range, log from the eye, N=254", 16, 254, "view", None, "marks"),
    ("marks, ray span, even, N=254", 16, 254, "span", 1e9, "marks"),
    ("marks, ray span, origin 1, N=254", 16, 254, "span", 1.0, "marks"),
    ("marks, ray span, origin 0.2, N=218 (a double D per slice)", 16, 218, "span", 0.2, "marks"),
    ("marks, ray span, origin 0.2, N=254 (the default)", 16, 254, "span", 0.2, "marks"),
    ("marks, ray span, origin 0.05, N=254", 16, 254, "span", 0.05, "marks"),
    ("marks, from the k-th event, origin 0.2, N=254 (a pre-pass)", 16, 254, "kth", 0.2, "marks"),
]


def events(field, scene, device: str) -> dict:
    """Every pixel's events sorted by depth (``z``, ``v``, ``counts``), the view's slice range and each
    pixel's ray span through the data's box, for ``scene`` (resolved) at :data:`SIZE`²."""
    cam = scene.camera.params(SIZE, SIZE)
    p = psea_plan.plan(field, cam, SIZE, SIZE, device, lod=False)
    tg = psea_plan._targets(device, False)
    tg.count = wp.zeros(SIZE * SIZE, dtype=wp.int32, device=device)
    psea_plan._raster("count", cam, field, p, tg, device)
    counts = tg.count.numpy().astype(np.int64)
    tg.count = wp.array((np.cumsum(counts) - counts).astype(np.int32), dtype=wp.int32, device=device)
    tg.events = wp.empty(max(int(counts.sum()), 1), dtype=wp.int64, device=device)
    psea_plan._raster("fill", cam, field, p, tg, device)
    keys = tg.events.numpy()[: counts.sum()]
    keys = keys[np.lexsort((keys, np.repeat(np.arange(SIZE * SIZE), counts)))]
    z = (keys >> 32).astype(np.int32).view(np.float32).astype(np.float64)
    v = (keys & 0xFFFFFFFF).astype(np.uint32).view(np.float32).astype(np.float64)
    # The rays the rasteriser samples, through the data's box (psea.slice_range_kernel).
    eye, right, up, fwd = (np.array(a, dtype=np.float64) for a in (cam.eye, cam.right, cam.up, cam.forward))
    x = (np.arange(SIZE) + 0.5 + 0.000731) * 2 / SIZE - 1
    y = 1 - (np.arange(SIZE) + 0.5 + 0.5 * 0.000731) * 2 / SIZE
    u, w = np.meshgrid(x * cam.half_w, y * cam.half_h)
    if cam.ortho:
        origin, d = eye + right * u[..., None] + up * w[..., None], np.broadcast_to(fwd, (SIZE, SIZE, 3))
    else:
        d = fwd + right * u[..., None] + up * w[..., None]
        origin, d = np.broadcast_to(eye, d.shape), d / np.linalg.norm(d, axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        ta, tb = (p.lo - origin) / d, (p.hi - origin) / d
    t0 = np.nanmax(np.minimum(ta, tb), axis=-1).ravel()
    t1 = np.nanmin(np.maximum(ta, tb), axis=-1).ravel()
    span_in = np.maximum(t0, p.z_near)
    span_out = np.minimum(t1 * (1 + 1e-5), p.z_far)
    return dict(z=z, v=v, counts=counts, start=np.cumsum(counts) - counts, z_near=p.z_near, z_far=p.z_far,
                span_in=span_in, span_out=span_out)  # fmt: skip


def classify(tf, rho: np.ndarray) -> np.ndarray:
    """(r, g, b, σ) of densities ``rho`` from the transfer function's LUT (transfer.classify)."""
    params = tf.params("cpu")
    lut = params.lut.numpy().astype(np.float64)
    x = np.log10(np.maximum(rho, 1e-30)) if params.log else rho
    pos = np.clip(x * params.scale + params.bias, 0.0, params.n - 1)
    i = np.minimum(pos.astype(np.int64), params.n - 2)
    f = (pos - i)[:, None]
    return lut[i] * (1 - f) + lut[i + 1] * f


def composite(tf, pix: np.ndarray, rho: np.ndarray, dz: np.ndarray, pixels: int) -> np.ndarray:
    """Premultiplied RGBA of intervals (pixel, density, length), sorted by pixel and in ray order, composited
    front to back exactly (α = 1 − exp(−σ Δz))."""
    c = classify(tf, rho)
    tau = c[:, 3] * np.maximum(dz, 0.0)
    total = np.cumsum(tau)
    first = np.flatnonzero(np.r_[True, pix[1:] != pix[:-1]])
    before = total - tau - np.repeat(total[first] - tau[first], np.diff(np.r_[first, len(pix)]))
    weight = np.exp(-before) * -np.expm1(-tau)
    image = np.zeros((pixels, 4))
    for ch in range(3):
        image[:, ch] = np.bincount(pix, weight * c[:, ch], minlength=pixels)
    image[:, 3] = -np.expm1(-np.bincount(pix, tau, minlength=pixels))
    return image


def draw(ev: dict, tf, k: int, slices: int, layout: str, origin: float | None, keeps: str) -> np.ndarray:
    """The image a design draws (premultiplied RGBA, pixels × 4); ``k`` = every event: the exact image."""
    z, v, counts, start = ev["z"], ev["v"], ev["counts"], ev["start"]
    pixels = len(counts)
    pix = np.repeat(np.arange(pixels), counts)
    rank = np.arange(len(z)) - np.repeat(start, counts)
    run = np.cumsum(v) - np.repeat(np.r_[0.0, np.cumsum(v)][start], counts)  # density after each event
    inner = np.flatnonzero((pix[1:] == pix[:-1]) & (rank[1:] < k))  # intervals between the k nearest
    parts = [(pix[inner], run[inner], z[inner + 1] - z[inner], rank[inner].astype(np.float64))]
    full = np.flatnonzero(counts > k)
    if len(full):
        at = np.full(pixels, -1)
        at[full] = np.arange(len(full))
        z_k, rho_k = z[start[full] + k - 1], run[start[full] + k - 1]
        out = rank >= k
        ep, ez, ev_v = at[pix[out]], z[out], v[out]
        if layout == "view":
            lo, hi = np.full(len(full), ev["z_near"]), np.full(len(full), ev["z_far"])
        else:
            lo = z_k.copy() if layout == "kth" else ev["span_in"][full]
            hi = ev["span_out"][full]
            hi = np.maximum(hi, lo * (1 + 1e-9))
        steps = np.arange(slices + 1)[None] / slices
        if origin is None:  # logarithmic from the eye: z_s = z_n (z_f / z_n)^(s / N)
            log = np.log(hi / lo)
            coord = slices * np.log(np.maximum(ez, lo[ep]) / lo[ep]) / log[ep]
            edges = lo[:, None] * np.exp(log[:, None] * steps)
        else:  # from a virtual eye origin × span before the span: z_s = lo + L expm1(ln(1 + 1 / origin) s / N)
            scale, log = origin * (hi - lo), np.log1p(1 / origin)
            coord = slices * np.log1p(np.maximum(ez - lo[ep], 0) / scale[ep]) / log
            edges = lo[:, None] + scale[:, None] * np.expm1(log * steps)
        s = np.clip(np.floor(coord), 0, slices - 1).astype(np.int64)
        cell = ep * slices + s
        n = len(full) * slices
        z_hi = edges[:, 1:].ravel()[cell]
        d = np.bincount(cell, ev_v, minlength=n).reshape(-1, slices)
        moment = np.bincount(cell, ev_v * (z_hi - ez), minlength=n).reshape(-1, slices)
        a = np.maximum(edges[:, :-1], z_k[:, None])  # P integrates from here (the k-th event, first slice)
        b = np.maximum(edges[:, 1:], a)
        width = b - a
        rho = rho_k[:, None] + np.cumsum(d, axis=1) - d  # the running density entering each slice
        safe = np.where(width > 0, width, 1.0)
        if keeps == "mean":
            pieces = [(rho + moment / safe, width)]
        elif keeps == "marks":
            frac = coord - s
            near = np.full(n, 255)
            np.minimum.at(near, cell, np.clip(np.floor(frac * 255), 0, 254).astype(np.int64))
            far = np.full(n, -1)
            np.maximum.at(far, cell, np.clip(np.floor(frac * 255), 0, 254).astype(np.int64))
            near, far = near.reshape(-1, slices), far.reshape(-1, slices)
            lo_s, full_s = edges[:, :-1], edges[:, 1:] - edges[:, :-1]
            m0 = np.clip(lo_s + full_s * near / 255, a, b)
            m1 = np.clip(lo_s + full_s * (far + 1) / 255, m0, b)
            span = np.where(far >= near, m1 - m0, 0.0)
            mid = rho + (moment - d * (b - m1)) / np.where(span > 0, span, 1.0)
            lost = span <= 0  # nothing marked, or a span lost to rounding: the mean, as the kernels do
            pieces = [
                (rho, np.where(lost, 0.0, m0 - a)),
                (np.where(lost, rho + moment / safe, mid), np.where(lost, width, span)),
                (rho + d, np.where(lost, 0.0, b - m1)),
            ]
        else:  # moments: ∫ f (z − a) and ∫ f (z − a)² over the slice, f the excess density its events add
            x, length = ez - a.ravel()[cell], width.ravel()[cell]
            m1 = np.bincount(cell, ev_v * (length**2 - x**2) / 2, minlength=n).reshape(-1, slices)
            m2 = np.bincount(cell, ev_v * (length**3 - x**3) / 3, minlength=n).reshape(-1, slices)
            with np.errstate(divide="ignore", invalid="ignore"):
                centre = m1 / moment
                box = np.sqrt(np.clip(12 * (m2 / moment - centre**2), 0, None))
            # One box of the excess where it is a bump (no step across the slice, a centroid inside it).
            bump = (moment > 0) & (np.abs(d) * width < 1e-3 * moment) & (box > 0) & (box < width)
            box = np.where(bump, box, width)
            start_box = np.where(bump, np.clip(centre - box / 2, 0, width - box), 0.0)
            pieces = [
                (rho, start_box),
                (rho + moment / np.where(box > 0, box, 1.0), box),
                (rho, np.maximum(width - start_box - box, 0.0)),
            ]
        for j, (rr, dd) in enumerate(pieces):
            keep = dd > 0
            order = k + np.arange(slices)[None, :] * len(pieces) + j + np.zeros_like(rr)
            parts.append((np.broadcast_to(full[:, None], rr.shape)[keep], rr[keep], dd[keep], order[keep]))
    p, r, dz, order = (np.concatenate(x) for x in zip(*parts, strict=True))
    o = np.lexsort((order, p))
    return composite(tf, p[o], r[o], dz[o], pixels)


def options(field, device: str, opaque: bool) -> dict[str, float]:
    """RMSE (0–255) against the exact image of every design in :data:`DESIGNS`, at :data:`SIZE`²."""
    base = fs.Scene(render=fs.RenderSettings(width=SIZE, height=SIZE, renderer="psea-exact"))
    if opaque:
        tf = fs.TransferFunction(scale="log", opacity=[(0, 0), (0.5, 0.05), (1, 1)], unit_distance=field.box / 100)
        base = base.model_copy(update=dict(transfer=tf))
    scene = fs.render(base, field=field, device=device).scene
    ev = events(field, scene, device)
    background = np.asarray(scene.render.background, dtype=np.float64)

    def rgb8(image):
        rgb = image[:, :3] + (1 - image[:, 3:4]) * background
        return np.clip(np.rint(rgb * 255), 0, 255)

    exact = rgb8(draw(ev, scene.transfer, int(ev["counts"].max()) + 1, 1, "view", None, "mean"))
    return {
        label: float(np.sqrt(np.mean((rgb8(draw(ev, scene.transfer, *design)) - exact) ** 2)))
        for label, *design in DESIGNS
    }

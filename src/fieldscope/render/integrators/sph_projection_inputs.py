"""The inputs of an SPH projection (:mod:`.sph_projection`): particles on the image plane, the kernel's tables
and the pyramid of lattices they scatter into.

Each particle's position is expressed in image-plane coordinates (u right, v up from the image's top-left
corner, depth along the view) in float64 before the float32 upload, so a view far from the origin keeps its
precision. Periodic boxes: particles whose support a box face cuts are replaced by their periodic images
(:func:`periodic_images`), and those images are integrated only inside the box.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ...errors import InvalidParameterError
from ...sph import pyramid
from ...sph.kernels import area_table, column_table, depth_table, lattice_sum_table


def periodic_images(pos, support, weights, box):
    """Particles of a periodic box with those a box face cuts replaced by their images overlapping the box.

    Positions lie in [0, box] (:attr:`~fieldscope.fields.sph.SphField.periodic`). Returns positions,
    supports, weights and a mask of the images the box cuts (which a projection integrates inside the box only).
    """
    box = np.asarray(box, dtype=np.float64)
    h = support[:, None]
    straddles = np.any((pos - h < 0.0) | (pos + h > box), axis=1)
    keep = ~straddles
    out_p, out_h, out_w = [pos[keep]], [support[keep]], [weights[keep]]
    sp, sh, sw = pos[straddles], support[straddles], weights[straddles]
    for shift in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T:
        q = sp + shift * box
        hits = np.all((q - sh[:, None] < box) & (q + sh[:, None] > 0.0), axis=1)
        out_p.append(q[hits])
        out_h.append(sh[hits])
        out_w.append(sw[hits])
    cut = np.zeros(sum(len(x) for x in out_h), dtype=bool)
    cut[int(keep.sum()) :] = True
    return np.concatenate(out_p), np.concatenate(out_h), np.concatenate(out_w), cut


def _tables(kernel: str, coarse: float | None, periodic: bool, device: str) -> dict:
    """The kernel's line-integral, area, depth and lattice-sum tables on ``device``."""
    return dict(
        column=wp.array(column_table(kernel), dtype=wp.float32, device=device),
        area=wp.array(area_table(kernel), dtype=wp.float32, device=device),
        # Only periodic images cut by a face need partial line integrals (a table that takes 0.6 s to build).
        depth=wp.array(
            depth_table(kernel) if periodic else np.zeros((2, 2), np.float32), dtype=wp.float32, device=device
        ),
        sums=wp.array(
            lattice_sum_table(kernel, coarse, 2.0 * coarse) if coarse else np.ones((2, 2, 2, 2), np.float32),
            dtype=wp.float32,
            device=device,
        ),
    )


def projection_inputs(struct, field, camera, width: int, height: int, device: str, weights=None, coarse=4.0):
    """Device structs of an SPH field's particles projected on ``camera``'s (orthographic) image plane.

    Parameters
    ----------
    struct
        The projection kernels' ``ProjectionData`` struct type (passed in by :mod:`.sph_projection`, which
        imports this module).
    field
        A :class:`~fieldscope.fields.sph.SphField`.
    camera
        The :class:`~fieldscope.render.camera.Camera`; must be orthographic.
    width, height
        Image size (pixels).
    weights
        What is projected, per particle (default the masses: column density).
    coarse
        The support, in lattice spacings, from which particles move up the pyramid (:mod:`.sph_projection`);
        ``None`` gives every particle the exact pixel integral on the image lattice (the reference).

    Returns
    -------
    regular, cut, size
        The regular particles, the periodic images a box face cuts (``None`` without a box) and the number of
        lattice floats.
    """
    if camera.projection != "ortho":
        raise InvalidParameterError("SPH projections need an orthographic camera (--camera ortho)")
    eye, right, up, forward = camera.frame()
    x0, x1, y0, y1 = camera.extent(width, height)
    pixel = (x1 - x0) / width
    w = field.masses if weights is None else np.asarray(weights, dtype=np.float64)
    pos, support, cut = field.positions, field.support, None
    if field.periodic:
        pos, support, w, cut = periodic_images(pos, support, w, field.box)
    # The image's top-left corner on the eye plane (the extent is in world right/up coordinates).
    corner = x0 * right + y1 * up + np.dot(eye, forward) * forward
    axes = np.stack([right, up, forward], axis=1)

    levels = 1 if coarse is None else pyramid.levels_for(float(support.max(initial=0.0)) / pixel, coarse)
    level_dims = pyramid.dims((width, height), levels)
    start = pyramid.starts(level_dims)
    shared = _tables(field.kernel, coarse, field.periodic, device)
    shared.update(
        level_start=wp.array(start[:-1].astype(np.int32), dtype=wp.int32, device=device),
        level_nx=wp.array(np.array([d[0] for d in level_dims], np.int32), dtype=wp.int32, device=device),
        level_ny=wp.array(np.array([d[1] for d in level_dims], np.int32), dtype=wp.int32, device=device),
    )
    lo, hi = (np.zeros(3), field.box) if field.periodic else (np.zeros(3), np.zeros(3))

    def particles(sel):
        p = struct()
        # Image-plane coordinates from the top-left corner (in float64, then float32: stays precise).
        uvd = pos[sel] @ axes - corner @ axes
        p.c = wp.array(uvd.astype(np.float32), dtype=wp.vec3, device=device)
        p.h = wp.array(support[sel].astype(np.float32), dtype=wp.float32, device=device)
        p.m = wp.array(w[sel].astype(np.float32), dtype=wp.float32, device=device)
        for k, v in shared.items():
            setattr(p, k, v)
        p.levels = levels
        p.pixel = pixel
        p.coarse = 1.0e30 if coarse is None else coarse
        p.corner, p.right, p.up, p.forward = (wp.vec3(*map(float, x)) for x in (corner, right, up, forward))
        p.box_lo, p.box_hi = wp.vec3(*map(float, lo)), wp.vec3(*map(float, hi))
        return p

    if cut is None:
        return particles(slice(None)), None, int(start[-1])
    return particles(~cut), particles(cut), int(start[-1])

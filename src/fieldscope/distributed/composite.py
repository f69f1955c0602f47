"""Sort-last compositing: the partial images of the ranks' boxes combined into the image of the whole.

Each mode has its operator (the same ones the clip-range tests check, ``tests/render/test_clip.py``): DVR
images are premultiplied RGBA composited front to back with *over*, C = C_f + (1 − α_f) C_b, in the
decomposition's visibility order (:meth:`~fieldscope.distributed.decompose.Node.visibility_order`);
projections (line integrals) add; MIP takes the NaN-aware maximum; a slice keeps the one box that drew each
pixel (the others are NaN there). *Over* is associative, so any grouping of an ordered sequence gives the
same image; addition and maximum need no order at all.
"""

from __future__ import annotations

import numpy as np


def combine(mode: str, front: np.ndarray, back: np.ndarray) -> np.ndarray:
    """Two partial images, ``front`` nearer the camera, as one."""
    if mode == "dvr":
        return front + (1.0 - front[..., 3:4]) * back
    if mode == "projection":
        return front + back
    if mode == "mip":
        return np.fmax(front, back)
    return np.where(np.isfinite(front), front, back)


def composite(mode: str, images: list[np.ndarray]) -> np.ndarray:
    """Partial images in visibility order (front first), folded into one."""
    if not images:
        raise ValueError("nothing to composite")
    out = images[0]
    for image in images[1:]:
        out = combine(mode, out, image)
    return out

"""Sort-last compositing: the partial images of the ranks' boxes combined into the image of the whole.

Each mode has its operator (the same ones the clip-range tests check, ``tests/render/test_clip.py``): DVR
images are premultiplied RGBA composited front to back with *over*, C = C_f + (1 − α_f) C_b, in the
decomposition's visibility order (:meth:`~fieldscope.distributed.decompose.Node.visibility_order`);
projections (line integrals) add; MIP takes the NaN-aware maximum; a slice keeps the one box that drew each
pixel (the others are NaN there). *Over* is associative, so any grouping of an ordered sequence gives the
same image; addition and maximum need no order at all.

Over MPI the images meet up the k-d tree (:func:`tree_reduce`): at each split the holder of one side's
composite sends it to the holder of the other's, which puts the front one over the back one; after
⌈log₂ N⌉ rounds rank 0 holds the whole. Every rank sends one image and rank 0 composites only the last
round, where gathering all N images on rank 0 (:func:`composite`) makes it composite N − 1 of them.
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


def tree_reduce(comm, tree, mode: str, image: np.ndarray, camera) -> np.ndarray | None:
    """Composite every rank's partial ``image`` up ``tree`` (a :class:`~fieldscope.distributed.decompose.Node`,
    the same on every rank, one leaf per rank of ``comm``); every rank calls it. Returns the whole image on
    rank 0 (the tree's first leaf), ``None`` elsewhere.

    A node's composite is held by the first rank below it: at each split the first rank of the upper side
    sends its composite to the first of the lower side, which combines the two, the camera's side in front
    (:meth:`~fieldscope.distributed.decompose.Node.lower_first`). Each pair meets at one node only, and a
    rank receives for a node only after its own side is done, so the sends cannot deadlock."""
    image = np.array(image, order="C")  # combined into in place: the caller's array stays as it was

    def walk(node) -> int:
        if node.axis is None:
            return node.rank
        lower, upper = walk(node.lower), walk(node.upper)
        if comm.rank == upper:
            comm.Send(image, dest=lower)
        elif comm.rank == lower:
            other = np.empty_like(image)
            comm.Recv(other, source=upper)
            front, back = (image, other) if node.lower_first(camera) else (other, image)
            image[...] = combine(mode, front, back)
        return lower

    holder = walk(tree)
    return image if comm.rank == holder else None

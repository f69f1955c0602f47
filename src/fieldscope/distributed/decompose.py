"""Spatial decomposition for sort-last rendering: a k-d tree of weighted median splits, one leaf per rank.

Each rank renders the part of every ray inside its leaf's box (the clip range, :mod:`fieldscope.render.clip`)
and the partial images are composited in visibility order. A k-d tree gives that order for any eye: at each
split the camera's side comes first (the standard binary-space-partition traversal; for an orthographic
camera, the side the view direction leaves). Splits work for any rank count, not only powers of two: a node
of N ranks gives ⌊N/2⌋ to its lower side and the rest to its upper side, and splits its elements at the
matching weighted quantile along its longest side, so every rank holds about the same number of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InvalidParameterError


@dataclass(frozen=True)
class Node:
    """One node of the tree: its box and either a split (``axis``, ``at``, ``lower``, ``upper``) or a rank.

    Attributes
    ----------
    lo, hi
        Corners of the node's box (field length units); the root's is the data's bounds.
    ranks
        The ranks below the node, ``range(first, first + count)``.
    axis, at
        The split plane x[axis] = at (``None`` at a leaf).
    lower, upper
        The children on each side of the plane (``None`` at a leaf).
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    ranks: range
    axis: int | None = None
    at: float | None = None
    lower: Node | None = None
    upper: Node | None = None

    @property
    def rank(self) -> int:
        """The rank of a leaf."""
        if self.axis is not None:
            raise ValueError("an inner node has no single rank")
        return self.ranks.start

    def leaves(self) -> list[Node]:
        """The leaves in rank order."""
        if self.axis is None:
            return [self]
        return self.lower.leaves() + self.upper.leaves()

    def leaf(self, rank: int) -> Node:
        """The leaf of ``rank``."""
        return self.leaves()[rank - self.ranks.start]

    def visibility_order(self, camera) -> list[int]:
        """Ranks front to back for ``camera`` (a resolved :class:`~fieldscope.render.camera.Camera`): at each
        split the side holding the eye first, or for an orthographic camera the side its rays cross first."""
        if self.axis is None:
            return [self.rank]
        near, far = (self.lower, self.upper) if self.lower_first(camera) else (self.upper, self.lower)
        return near.visibility_order(camera) + far.visibility_order(camera)

    def lower_first(self, camera) -> bool:
        """Whether this split's lower side is in front for ``camera``: the side holding the eye, or for an
        orthographic camera the side its rays cross first."""
        eye, _, _, forward = camera.frame()
        if camera.projection == "ortho":
            return bool(forward[self.axis] >= 0.0)
        return bool(eye[self.axis] < self.at)


#: Element positions the tree's medians are taken from, at most (a fixed stride through the elements; over all
#: ranks for a read in shares).
SAMPLE = 1_000_000


def decompose(points: np.ndarray, bounds, ranks: int, weights: np.ndarray | None = None) -> Node:
    """The k-d tree of ``ranks`` leaves over ``bounds`` that splits ``points`` (``(n, 3)``; a sample of the
    elements will do) by weighted median.

    Parameters
    ----------
    points : numpy.ndarray
        Element positions (or a sample of them), field length units.
    bounds : array_like
        ``(2, 3)`` corners of the root box: every element's support or cell must lie inside it.
    ranks : int
        Number of leaves (≥ 1).
    weights : numpy.ndarray, optional
        Per-point weights (default 1: element counts).

    Returns
    -------
    Node
        The root. A node's split lies along its box's longest side at the quantile ⌊N/2⌋ / N of its points'
        weights; a node without points splits its box at that fraction of its length.
    """
    if ranks < 1:
        raise InvalidParameterError(f"a decomposition needs at least one rank (got {ranks})")
    b = np.asarray(bounds, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    w = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=np.float64).ravel()
    return _split(p, w, b[0], b[1], range(0, ranks))


def _split(p: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray, ranks: range) -> Node:
    box = (tuple(map(float, lo)), tuple(map(float, hi)))
    if len(ranks) == 1:
        return Node(*box, ranks)
    axis = int(np.argmax(hi - lo))
    share = (len(ranks) // 2) / len(ranks)
    at = _quantile(p[:, axis], w, share) if w.sum() > 0 else lo[axis] + share * (hi[axis] - lo[axis])
    at = float(np.clip(at, lo[axis], hi[axis]))
    below = p[:, axis] < at
    lower_hi, upper_lo = hi.copy(), lo.copy()
    lower_hi[axis] = upper_lo[axis] = at
    half = ranks.start + len(ranks) // 2
    lower = _split(p[below], w[below], lo, lower_hi, range(ranks.start, half))
    upper = _split(p[~below], w[~below], upper_lo, hi, range(half, ranks.stop))
    return Node(*box, ranks, axis, at, lower, upper)


def _quantile(x: np.ndarray, w: np.ndarray, share: float) -> float:
    """The coordinate below which ``share`` of the weight lies: midway between the two elements it falls
    between, so no element sits on the plane."""
    order = np.argsort(x, kind="stable")
    xs, cum = x[order], np.cumsum(w[order])
    k = int(np.searchsorted(cum, share * cum[-1], side="left"))
    if k + 1 >= len(xs):
        return float(xs[-1])
    return float(0.5 * (xs[k] + xs[k + 1]))

"""Which ranks' boxes each particle's support sphere reaches: one kernel pass down the k-d tree per particle.

Each particle walks the tree from the root, going into every child box its sphere (or, in a periodic box,
the nearest periodic image of it along each axis) meets; the leaves it reaches are its ranks, in rank
order. A first pass counts them, a second writes them at each particle's offset (an exclusive scan of the
counts). Distances are in float64, as :func:`fieldscope.distributed.exchange.destinations` defines them.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import numpy as np
import warp as wp

from .. import device as devices
from ..device import KERNEL_OPTIONS, kernel_factory

#: Nodes a walk can hold pending: one sibling a level, so any tree under 2⁶³ ranks.
STACK = 64
Stack = wp.types.vector(length=STACK, dtype=wp.int32)


@wp.func
def box_gap2(p: wp.vec3d, lo: wp.vec3d, hi: wp.vec3d, box: wp.vec3d, periodic: int) -> wp.float64:
    """Squared distance from ``p`` (or, with ``periodic``, its nearest image in ``box``) to [lo, hi]."""
    zero = wp.float64(0.0)
    g = zero
    for k in range(3):
        d = wp.max(wp.max(lo[k] - p[k], p[k] - hi[k]), zero)
        if periodic != 0:
            for s in range(2):
                q = p[k] + box[k] * wp.float64(float(2 * s - 1))
                d = wp.min(d, wp.max(wp.max(lo[k] - q, q - hi[k]), zero))
        g += d * d
    return g


@kernel_factory(variants=lambda: [(False,), (True,)])
def reach_kernel(fill: bool) -> wp.Kernel:
    """Kernel ``(offset, x, h, scale, pad, lo, hi, lower, upper, leaf, box, periodic, start, count, ranks)``:
    particle i's sphere of radius ``h[i] · scale + pad`` against the tree's nodes (``lower``/``upper``: the
    children, −1 at a leaf; ``leaf``: a leaf's rank). Without ``fill`` it writes ``count[i]``, the leaves
    reached; with it, their ranks at ``ranks[start[i]:]``."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def reach(
        offset: int,
        x: wp.array(dtype=wp.vec3),
        h: wp.array(dtype=wp.float32),
        scale: wp.float64,
        pad: wp.float64,
        lo: wp.array(dtype=wp.vec3d),
        hi: wp.array(dtype=wp.vec3d),
        lower: wp.array(dtype=wp.int32),
        upper: wp.array(dtype=wp.int32),
        leaf: wp.array(dtype=wp.int32),
        box: wp.vec3d,
        periodic: int,
        start: wp.array(dtype=wp.int64),
        count: wp.array(dtype=wp.int32),
        ranks: wp.array(dtype=wp.int32),
    ):
        i = wp.tid() + offset
        xi = x[i]
        p = wp.vec3d(wp.float64(xi[0]), wp.float64(xi[1]), wp.float64(xi[2]))
        r = wp.float64(h[i]) * scale + pad
        r2 = r * r
        stack = Stack()
        stack[0] = 0
        top = int(1)
        n = int(0)
        while top > 0:
            top -= 1
            node = stack[top]
            if box_gap2(p, lo[node], hi[node], box, periodic) < r2:
                if lower[node] < 0:
                    if wp.static(fill):
                        ranks[start[i] + wp.int64(n)] = leaf[node]
                    n += 1
                else:  # the lower side pops first: leaves come in rank order
                    stack[top] = upper[node]
                    stack[top + 1] = lower[node]
                    top += 2
        if wp.static(not fill):
            count[i] = n

    return reach


def _flat(tree) -> dict:
    """The tree's nodes in preorder: boxes, children (−1 at a leaf) and leaf ranks."""
    nodes = []

    def visit(node) -> int:
        k = len(nodes)
        nodes.append([node, -1, -1])
        if node.axis is not None:
            nodes[k][1] = visit(node.lower)
            nodes[k][2] = visit(node.upper)
        return k

    visit(tree)
    return {
        "lo": np.array([n.lo for n, _, _ in nodes], np.float64),
        "hi": np.array([n.hi for n, _, _ in nodes], np.float64),
        "lower": np.array([a for _, a, _ in nodes], np.int32),
        "upper": np.array([b for _, _, b in nodes], np.int32),
        "leaf": np.array([n.ranks.start for n, _, _ in nodes], np.int32),
    }


def reached(tree, positions, support, scale: float, pad: float, box=None) -> tuple[np.ndarray, np.ndarray]:
    """``(counts, ranks)``: how many leaves of ``tree`` each particle's sphere (radius support × ``scale`` +
    ``pad``) reaches, and those leaves' ranks, particle by particle (each one's in rank order)."""
    n = len(positions)
    device = "cpu"  # the particles are host arrays, read from the file: all cores, no upload
    flat = _flat(tree)
    # The CPU device reads float32 arrays where they are (no copy); others are converted once.
    x = np.ascontiguousarray(positions, np.float32)
    h = np.ascontiguousarray(support, np.float32)
    args = [
        wp.array(x, dtype=wp.vec3, device=device, copy=False),
        wp.array(h, dtype=wp.float32, device=device, copy=False),
        float(scale),
        float(pad),
        wp.array(flat["lo"], dtype=wp.vec3d, device=device),
        wp.array(flat["hi"], dtype=wp.vec3d, device=device),
        wp.array(flat["lower"], dtype=wp.int32, device=device),
        wp.array(flat["upper"], dtype=wp.int32, device=device),
        wp.array(flat["leaf"], dtype=wp.int32, device=device),
        wp.vec3d(*(np.zeros(3) if box is None else np.broadcast_to(np.asarray(box, np.float64), (3,)))),
        0 if box is None else 1,
    ]
    count = wp.zeros(n, dtype=wp.int32, device=device)
    none64, none32 = wp.zeros(1, dtype=wp.int64, device=device), wp.zeros(1, dtype=wp.int32, device=device)
    devices.launch(reach_kernel(False), n, [*args, none64, count, none32], device)
    counts = count.numpy()
    start = np.zeros(n, np.int64)
    np.cumsum(counts[:-1], out=start[1:])
    ranks = wp.empty(int(counts.sum()), dtype=wp.int32, device=device)
    starts = wp.array(start, dtype=wp.int64, device=device, copy=False)
    devices.launch(reach_kernel(True), n, [*args, starts, count, ranks], device)
    return counts.copy(), ranks.numpy().copy()

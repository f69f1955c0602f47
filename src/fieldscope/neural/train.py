"""Training the neural field (:mod:`.hashgrid`): Adam (Kingma & Ba 2015, ``warp.optim``) on the mean
squared error between the network and the field's values at random points, the values mapped to [0, 1].

The points and their values come from a *draw* (:func:`grid_draw`: a grid's trilinear interpolant at new
uniform points each step; :func:`pool_draw`: batches from a pool of exact samples of any field, SPH and
Voronoi ones included, taken once). Deterministic for a seed on the CPU: the points, the initial
parameters and the tiles are fixed by it and the tiles' gradients are summed in order (CUDA's atomic sums
may differ in the last bits).

On the CPU each step's batch is cut into one tile per core. A tile has its own copy of the parameters and
its own ``wp.Tape`` (Warp's tape is one recorder per process, so each tile's launch is recorded with
``Tape.record_launch``), and the tiles run forward and backward at once; their gradients are summed into
the one set of parameters Adam steps.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import warp as wp
import warp.optim

from .. import progress
from ..device import concurrently, cpu_workers, tiles
from .hashgrid import Layout, network, squared_error_kernel

#: ``draw(rng, n) -> (points (n, 3) float32 in [0, 1]³, targets (n,) float32 in [0, 1])``.
Draw = Callable[[np.random.Generator, int], tuple[np.ndarray, np.ndarray]]


def grid_draw(values: np.ndarray, lo: float, span: float) -> Draw:
    """Uniform points in the grid's box and its trilinear interpolant there (voxel centres at (i + ½) / n
    per axis, clamped to the edge), as (value − lo) / span."""
    from scipy.ndimage import map_coordinates

    v = ((np.asarray(values, np.float64) - lo) / span).astype(np.float32)
    shape = np.array(v.shape, np.float64)

    def draw(rng: np.random.Generator, n: int):
        x = rng.random((n, 3)).astype(np.float32)
        coords = (x * shape - 0.5).T
        return x, map_coordinates(v, coords, order=1, mode="nearest").astype(np.float32)

    return draw


def pool_draw(points: np.ndarray, values: np.ndarray, lo: float, span: float) -> Draw:
    """Batches drawn with replacement from a pool of samples: ``points`` in [0, 1]³ and the field's exact
    ``values`` there, as (value − lo) / span."""
    pts = np.ascontiguousarray(points, np.float32)
    v = ((np.asarray(values, np.float64) - lo) / span).astype(np.float32)

    def draw(rng: np.random.Generator, n: int):
        pick = rng.integers(0, len(v), n)
        return pts[pick], v[pick]

    return draw


@dataclass
class _Tile:
    """One tile of each batch: its rows, its copy of the parameters (and their network) and its loss."""

    start: int
    count: int
    params: wp.array
    net: object
    loss: wp.array


def fit(draw: Draw, layout: Layout, steps: int = 2000, batch: int = 1 << 14, lr: float = 1e-2, seed: int = 0,
        device: str = "cpu") -> tuple[np.ndarray, list[float]]:  # fmt: skip
    """Parameters of a network fitted to the values ``draw`` gives, and the loss at each step.

    Parameters
    ----------
    draw : callable
        ``draw(rng, n)``: n points in [0, 1]³ and the normalised values there (:func:`grid_draw`,
        :func:`pool_draw`).
    layout : Layout
        The network's sizes.
    steps, batch : int
        Adam steps, and points a step.
    lr : float
        Adam's learning rate; it decays geometrically to a tenth over the second half of the steps (the
        last steps refine rather than wander).
    seed : int
        Seeds the initial parameters and the draws.
    device : str
        ``cpu`` (a tile a core) or ``cuda:N`` (one launch a step).
    """
    kernel = squared_error_kernel()
    wp.load_module(kernel.module, device=device)
    rng = np.random.default_rng(seed)
    params = wp.array(layout.initial(seed), dtype=wp.float32, device=device, requires_grad=True)
    opt = warp.optim.Adam([params], lr=lr)
    points = wp.zeros(batch, dtype=wp.vec3, device=device)
    targets = wp.zeros(batch, dtype=wp.float32, device=device)
    workers = cpu_workers() if device == "cpu" else 1
    parts = []
    for o, c in tiles(batch, workers, per_worker=1):
        copy = wp.clone(params, requires_grad=True)
        loss = wp.zeros(1, dtype=wp.float32, device=device, requires_grad=True)
        parts.append(_Tile(o, c, copy, network(copy, layout, device), loss))

    def run(t: _Tile) -> None:
        inputs = [t.start, t.net, points, targets, 1.0 / batch, t.loss]
        t.loss.zero_()
        t.params.grad.zero_()
        wp.launch(kernel, t.count, inputs, device=device)
        tape = wp.Tape()
        tape.record_launch(kernel, t.count, 0, inputs, [], device)
        tape.backward(t.loss)

    history = []
    with progress.stage("train", total=steps, what="steps") as bar:
        for k in range(steps):
            opt.lr = lr * 0.1 ** max(0.0, (2.0 * k - steps) / steps)
            x, y = draw(rng, batch)
            points.assign(x)
            targets.assign(y)
            if len(parts) == 1:
                run(parts[0])
            else:
                concurrently(run, parts)
            grad = parts[0].params.grad
            if len(parts) > 1:  # CPU tiles: summed in order, so a seed repeats the sum
                grad = wp.array(np.sum([t.params.grad.numpy() for t in parts], axis=0), device=device)
            opt.step([grad])
            for t in parts:
                wp.copy(t.params, params)
            history.append(float(sum(t.loss.numpy()[0] for t in parts)))
            bar.update()
    return params.numpy().copy(), history


def train(values: np.ndarray, layout: Layout, steps: int = 2000, batch: int = 1 << 14, lr: float = 1e-2,
          seed: int = 0, device: str = "cpu") -> tuple[np.ndarray, list[float]]:  # fmt: skip
    """Parameters of a network fitted to the grid ``values`` (normalised to [0, 1] by their range), and the
    loss at each step (:func:`fit` on :func:`grid_draw`)."""
    v = np.asarray(values)
    lo, span = float(v.min()), float(np.ptp(v)) or 1.0
    return fit(grid_draw(v, lo, span), layout, steps, batch, lr, seed, device)

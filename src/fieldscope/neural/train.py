"""Training the neural field (:mod:`.hashgrid`) on a grid: Adam (Kingma & Ba 2015) on the mean squared
error between the network and the grid's trilinear interpolant, at random points, the values mapped to
[0, 1] by the grid's range. Deterministic for a seed (the points and the initial parameters are drawn from
it; the gradient sums atomically, so CUDA may differ in the last bits)."""

from __future__ import annotations

import numpy as np
import warp as wp
import warp.optim

from .hashgrid import Layout, network, squared_error_kernel


def _targets(values: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The trilinear interpolant of ``values`` (voxel centres at (i + ½) / n per axis) at ``points`` in [0, 1]³."""
    from scipy.ndimage import map_coordinates

    coords = (np.asarray(points, np.float64) * np.array(values.shape) - 0.5).T
    return map_coordinates(values, coords, order=1, mode="nearest").astype(np.float32)


def train(values: np.ndarray, layout: Layout, steps: int = 2000, batch: int = 1 << 14, lr: float = 1e-2,
          seed: int = 0, device: str = "cpu") -> tuple[np.ndarray, list[float]]:  # fmt: skip
    """Parameters of a network fitted to the grid ``values`` (normalised to [0, 1] by their range), and the
    loss at each step."""
    v = np.asarray(values, np.float64)
    lo, span = float(v.min()), float(np.ptp(v)) or 1.0
    normalised = ((v - lo) / span).astype(np.float32)
    rng = np.random.default_rng(seed)
    params = wp.array(layout.initial(seed), dtype=wp.float32, device=device, requires_grad=True)
    net = network(params, layout, device)
    opt = warp.optim.Adam([params], lr=lr)
    loss = wp.zeros(1, dtype=wp.float32, device=device, requires_grad=True)
    points = wp.zeros(batch, dtype=wp.vec3, device=device)
    targets = wp.zeros(batch, dtype=wp.float32, device=device)
    kernel = squared_error_kernel()
    history = []
    for _ in range(steps):
        x = rng.random((batch, 3)).astype(np.float32)
        points.assign(x)
        targets.assign(_targets(normalised, x))
        loss.zero_()
        tape = wp.Tape()
        with tape:
            wp.launch(kernel, batch, [net, points, targets, 1.0 / batch, loss], device=device)
        tape.backward(loss)
        opt.step([params.grad])
        tape.zero()
        history.append(float(loss.numpy()[0]))
    return params.numpy().copy(), history

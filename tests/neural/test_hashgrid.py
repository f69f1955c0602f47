"""The neural field's network (Müller et al. 2022's hash encoding and a small MLP, in Warp): its values are
those of a plain float64 NumPy network, and the gradient ``wp.Tape`` gives for every parameter is the
finite-difference gradient of that network's loss, on levels both indexed directly and hashed."""

from __future__ import annotations

import numpy as np
import pytest

from fieldscope.neural.hashgrid import Layout, loss_and_gradient, reference_values, values_at

#: A small network: 64-entry tables, so the coarse levels (3³, 4³ corners) are indexed directly and the
#: finer ones (up to 17³ corners) hashed; 1,585 parameters.
LAYOUT = Layout(table=64, coarsest=2, finest=16)


def _params(seed: int = 0) -> np.ndarray:
    p = LAYOUT.initial(seed)
    p[: LAYOUT.tables] = np.random.default_rng(seed + 1).uniform(-0.5, 0.5, LAYOUT.tables)  # features that matter
    return p


def _batch(n: int = 48, seed: int = 3):
    rng = np.random.default_rng(seed)
    return rng.random((n, 3)), rng.random(n)


def test_both_indexings_are_used():
    sides = LAYOUT.resolutions() + 1
    assert np.any(sides**3 <= LAYOUT.table) and np.any(sides**3 > LAYOUT.table)


def test_the_network_is_the_numpy_network(device):
    import warp as wp

    p = _params()
    points, _ = _batch(200)
    points[:3] = [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.2, -0.1, 0.5]]  # the box's corners, and outside (clamped)
    got = values_at(wp.array(p, dtype=wp.float32, device=device), LAYOUT, points, device)
    np.testing.assert_allclose(got, reference_values(p, LAYOUT, points), rtol=1e-5, atol=1e-5)


def test_every_parameters_gradient_is_the_finite_difference_gradient(device):
    """Central differences of the float64 network's mean squared error, step 10⁻⁶: every parameter (the
    tables' entries the batch never reaches included, whose gradient is 0)."""
    p = _params()
    points, targets = _batch()
    _, grad = loss_and_gradient(p, LAYOUT, points, targets, device)

    def loss(q: np.ndarray) -> float:
        return float(np.mean((reference_values(q, LAYOUT, points) - targets) ** 2))

    base = p.astype(np.float64)
    fd = np.empty(LAYOUT.size)
    for i in range(LAYOUT.size):
        up, down = base.copy(), base.copy()
        up[i] += 1e-6
        down[i] -= 1e-6
        fd[i] = (loss(up) - loss(down)) / 2e-6
    scale = float(np.abs(fd).max())
    bad = np.flatnonzero(np.abs(grad - fd) > 1e-4 * scale + 2e-3 * np.abs(fd))
    assert bad.size == 0, [(int(i), float(grad[i]), float(fd[i])) for i in bad[:10]]
    assert np.count_nonzero(fd[: LAYOUT.tables]) < LAYOUT.tables  # some entries untouched, and zero both ways
    assert np.count_nonzero(grad[LAYOUT.w1 :]) > 0.5 * (LAYOUT.size - LAYOUT.w1)


@pytest.mark.parametrize("seed", [0, 1])
def test_initial_parameters_are_deterministic(seed):
    np.testing.assert_array_equal(LAYOUT.initial(seed), LAYOUT.initial(seed))
    assert not np.array_equal(LAYOUT.initial(0), LAYOUT.initial(1))

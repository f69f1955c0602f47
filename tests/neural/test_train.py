"""Training the neural field on a grid: Adam on the mean squared error drives the network towards the grid
(the loss falls a hundredfold, the volume PSNR passes 20 dB within 200 steps on a 24³ Marschner–Lobb), and a
seed makes it repeat exactly on the CPU."""

from __future__ import annotations

import numpy as np
import warp as wp

from fieldscope import datasets
from fieldscope.metrics import volume_psnr
from fieldscope.neural.hashgrid import Layout, values_at
from fieldscope.neural.train import train

LAYOUT = Layout(table=1 << 11, coarsest=4, finest=48)


def _grid() -> np.ndarray:
    return datasets.load_demo("marschner_lobb", n=24).values


def test_training_fits_the_grid():
    g = _grid()
    params, history = train(g, LAYOUT, steps=200, batch=2048, lr=1e-2, seed=0)
    assert history[-1] < history[0] / 100
    n = g.shape[0]
    centres = (np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5) / n
    fitted = values_at(wp.array(params, dtype=wp.float32, device="cpu"), LAYOUT, centres, "cpu")
    assert volume_psnr(fitted.reshape(g.shape) * np.ptp(g) + g.min(), g) > 20.0


def test_a_seed_repeats_the_training_on_the_cpu():
    g = _grid()
    a, ha = train(g, LAYOUT, steps=20, batch=512, seed=3)
    b, hb = train(g, LAYOUT, steps=20, batch=512, seed=3)
    c, _ = train(g, LAYOUT, steps=20, batch=512, seed=4)
    np.testing.assert_array_equal(a, b)
    assert ha == hb and not np.array_equal(a, c)

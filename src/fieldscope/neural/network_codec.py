"""The ``neural`` codec: a grid (or any field over a grid's box) as a trained hash-grid network
(:mod:`.hashgrid`), its parameters stored in fp16 or int8 (:mod:`.weights`).

Its size is its target: for ``--ratio R`` the tables get the most entries a level whose payload fits
4 · voxels / R bytes (the ratio counts the stored weights). The encoding's resolutions run from
:data:`COARSEST` (fewer for small grids) to the grid's largest side, past which a finer level sees nothing
new. A network bounds no voxel's error, so the codec takes a ratio, not an error bound; the error it
reaches is measured and stored with it.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError, InvalidParameterError
from .hashgrid import FEATURES, LEVELS, WIDTH, Layout
from .weights import FORMATS, dequantise, payload_bytes, quantise, table_bytes

#: The coarsest level's resolution (Müller et al. 2022 start at 16).
COARSEST = 16
#: Fewest table entries a level.
MIN_TABLE = 64
#: The weights' default form: int8 tables hold twice fp16's entries at one ratio, which measured 0.15 to
#: 6.5 dB better at ratio 300 on every benchmark volume (``benchmarks/bench_compress.py``).
WEIGHTS = "int8"
#: Training defaults: Adam steps, points a step, learning rate (decayed tenfold over the second half).
STEPS = 1500
BATCH = 1 << 14
LR = 1e-2


def layout_for(dims, ratio: float, weights: str = WEIGHTS) -> Layout:
    """The network whose ``weights``-form payload is at most 4 · voxels / ``ratio`` bytes (the most table
    entries that fit) for a grid of ``dims``."""
    if not ratio > 1:
        raise InvalidParameterError(f"--ratio must be above 1 (got {ratio})")
    largest = int(max(dims))
    coarsest = max(2, min(COARSEST, largest // 8))
    budget = 4.0 * float(np.prod(dims)) / ratio
    mlp = payload_bytes(Layout(1, coarsest, largest), weights) - LEVELS * FEATURES * table_bytes(weights)
    table = int((budget - mlp) // (LEVELS * FEATURES * table_bytes(weights)))
    if table < MIN_TABLE:
        least = 4.0 * float(np.prod(dims)) / payload_bytes(Layout(MIN_TABLE, coarsest, largest), weights)
        raise InvalidParameterError(
            f"--ratio {ratio:g} leaves the network no room on a {'x'.join(str(int(d)) for d in dims)} grid "
            f"(at most {least:.0f} with {weights} weights)"
        )
    return Layout(table, coarsest, max(largest, coarsest + 1))


def params_of(layout: Layout, weights: str, info: dict, training: dict) -> dict:
    """The codec parameters stored in the file: the network's sizes, the weight form and training."""
    return {
        "table": layout.table,
        "coarsest": layout.coarsest,
        "finest": layout.finest,
        "levels": LEVELS,
        "features": FEATURES,
        "width": WIDTH,
        "weights": weights,
        **info,
        "training": training,
    }


def layout_of(params: dict) -> Layout:
    """The :class:`Layout` a stored network's parameters name, refused if this fieldscope builds another."""
    built = {"levels": LEVELS, "features": FEATURES, "width": WIDTH}
    for key, value in built.items():
        if params.get(key) != value:
            raise DataError(f"the network has {key} {params.get(key)}; this fieldscope evaluates {value}")
    if params.get("weights") not in FORMATS:
        raise DataError(f"the network's weights are '{params.get('weights')}' (formats: {', '.join(FORMATS)})")
    return Layout(int(params["table"]), int(params["coarsest"]), int(params["finest"]))


def encode(draw, dims, ratio: float, weights: str = WEIGHTS, steps: int = STEPS, batch: int = BATCH,
           seed: int = 0, device: str = "cpu") -> tuple[bytes, dict, np.ndarray, Layout]:  # fmt: skip
    """Train a network of ``ratio``'s size on ``draw`` (:mod:`.train`) and store it: the payload, the codec
    parameters, the parameters as stored (quantised and back, what a reader evaluates) and the layout."""
    from .train import fit

    if weights not in FORMATS:
        raise InvalidParameterError(f"--weights must be one of {', '.join(FORMATS)} (got {weights})")
    if steps < 1 or batch < 1:
        raise InvalidParameterError(f"--steps and --batch must be positive (got {steps}, {batch})")
    layout = layout_for(dims, ratio, weights)
    params, history = fit(draw, layout, steps=steps, batch=batch, lr=LR, seed=seed, device=device)
    payload, info = quantise(params, layout, weights)
    training = {"steps": steps, "batch": batch, "lr": LR, "seed": seed, "final_loss": history[-1]}
    return payload, params_of(layout, weights, info, training), dequantise(payload, layout, weights, info), layout

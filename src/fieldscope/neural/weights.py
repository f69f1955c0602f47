"""The neural field's parameters stored small: the payload of the ``neural`` codec.

``fp16``: every parameter as an IEEE half (2 bytes; relative rounding 2⁻¹¹). ``int8``: each level's hash
table as signed bytes scaled by its largest magnitude / 127 (the tables are most of the parameters and
their entries are of one scale a level), the MLP's weights and biases as halves. The ratio a compressed
field reports counts these bytes, so it is what the file costs.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError, InvalidParameterError
from .hashgrid import FEATURES, LEVELS, Layout

#: Stored forms of the parameters.
FORMATS = ("fp16", "int8")


def table_bytes(weights: str) -> int:
    """Bytes a table entry's feature takes in ``weights`` form."""
    if weights not in FORMATS:
        raise InvalidParameterError(f"unknown weight format '{weights}' (formats: {', '.join(FORMATS)})")
    return 2 if weights == "fp16" else 1


def payload_bytes(layout: Layout, weights: str) -> int:
    """Bytes of the payload :func:`quantise` writes for ``layout``."""
    return layout.tables * table_bytes(weights) + (layout.size - layout.tables) * 2


def quantise(params: np.ndarray, layout: Layout, weights: str) -> tuple[bytes, dict]:
    """The payload of ``params`` in ``weights`` form, and what :func:`dequantise` needs besides (the tables'
    scales, for int8)."""
    p = np.asarray(params, np.float32)
    mlp = p[layout.tables :].astype(np.float16).tobytes()
    if table_bytes(weights) == 2:
        return p[: layout.tables].astype(np.float16).tobytes() + mlp, {}
    tables = p[: layout.tables].reshape(LEVELS, -1)
    scales = np.abs(tables).max(axis=1) / 127.0
    scales[scales == 0] = 1.0
    q = np.clip(np.rint(tables / scales[:, None]), -127, 127).astype(np.int8)
    return q.tobytes() + mlp, {"table_scales": [float(s) for s in scales]}


def dequantise(payload: bytes, layout: Layout, weights: str, info: dict) -> np.ndarray:
    """The float32 parameters of a payload written by :func:`quantise`."""
    need = payload_bytes(layout, weights)
    if len(payload) != need:
        raise DataError(f"the network payload holds {len(payload)} bytes; its layout needs {need}")
    cut = layout.tables * table_bytes(weights)
    mlp = np.frombuffer(payload[cut:], np.float16).astype(np.float32)
    if weights == "fp16":
        tables = np.frombuffer(payload[:cut], np.float16).astype(np.float32)
    else:
        scales = np.asarray(info.get("table_scales", []), np.float32)
        if scales.shape != (LEVELS,):
            raise DataError(f"an int8 network needs {LEVELS} table scales (got {scales.size})")
        q = np.frombuffer(payload[:cut], np.int8).reshape(LEVELS, layout.table * FEATURES)
        tables = (q.astype(np.float32) * scales[:, None]).reshape(-1)
    return np.concatenate([tables, mlp])

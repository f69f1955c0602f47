"""Error-bounded float compressors for regular grids: SZ3 (Di & Cappello 2016; Liang et al. 2022, the
prediction-based compressor) and ZFP (Lindstrom 2014, the transform-based one), through their maintained
Python bindings (``pysz``, ``zfpy``; the ``compress`` extra).

A codec turns a grid into a payload of bytes and back, with one of three targets:

* ``error_bound`` E: every voxel within E of its value (SZ3's absolute bound; ZFP's fixed accuracy, whose
  tolerance bounds the error too);
* ``psnr`` P (dB, on the data's range): the largest error bound whose volume PSNR is at least P (SZ3 has a
  PSNR mode; ZFP is searched);
* ``ratio`` R (against float32): the smallest error bound (the best quality) whose payload is at most
  4 n / R bytes (ZFP's fixed rate gives it directly: 32 / R bits a value).

Integer grids (CT scans) are compressed as float32: SZ3 takes no 8- or 16-bit integers, and the decoded
values are not integers anyway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InvalidParameterError
from ..metrics import volume_psnr

#: Bisection steps of a searched target (each a compression): the bound to 2⁻²⁴ of its bracket.
SEARCH_STEPS = 24


@dataclass(frozen=True)
class Encoded:
    """A codec's output: the payload and what decoding it needs (``params``, stored with it)."""

    payload: bytes
    params: dict


def _need(module: str, name: str):
    """Import codec ``name``'s binding ``module``, or say which extra installs it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise InvalidParameterError(f"the {name} codec needs {module}: pip install 'fieldscope[compress]'") from None


def _floats(values: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=np.float64 if values.dtype == np.float64 else np.float32)


class SZ3:
    """SZ3 with an absolute error bound (``pysz``)."""

    name = "sz3"

    def encode_bound(self, values: np.ndarray, bound: float) -> Encoded:
        return self._encode(values, "ABS", "absErrorBound", "error_bound", bound)

    def encode_psnr(self, values: np.ndarray, psnr: float) -> Encoded:
        return self._encode(values, "PSNR", "psnrErrorBound", "psnr_target", psnr)

    def _encode(self, values: np.ndarray, mode: str, setting: str, param: str, value: float) -> Encoded:
        """SZ3 in error-bound ``mode`` with its ``setting`` at ``value`` (kept in the params as ``param``)."""
        pysz = _need("pysz", "sz3")
        x = _floats(values)
        config = pysz.szConfig()
        config.errorBoundMode = getattr(pysz.szErrorBoundMode, mode)
        setattr(config, setting, float(value))
        payload, _ = pysz.sz.compress(x, config)
        return Encoded(payload.tobytes(), {param: float(value), "dtype": str(x.dtype)})

    def decode(self, payload: bytes, params: dict, shape) -> np.ndarray:
        pysz = _need("pysz", "sz3")
        data = np.frombuffer(payload, dtype=np.uint8)
        values, _ = pysz.sz.decompress(data, np.dtype(params["dtype"]), tuple(int(s) for s in shape))
        return values


class ZFP:
    """ZFP in fixed-accuracy (an error tolerance) or fixed-rate (bits a value) mode (``zfpy``)."""

    name = "zfp"

    def encode_bound(self, values: np.ndarray, bound: float) -> Encoded:
        zfpy = _need("zfpy", "zfp")
        x = _floats(values)
        return Encoded(zfpy.compress_numpy(x, tolerance=float(bound)), {"mode": "accuracy", "tolerance": float(bound)})

    def encode_rate(self, values: np.ndarray, rate: float) -> Encoded:
        zfpy = _need("zfpy", "zfp")
        x = _floats(values)
        return Encoded(zfpy.compress_numpy(x, rate=float(rate)), {"mode": "rate", "rate": float(rate)})

    def decode(self, payload: bytes, params: dict, shape) -> np.ndarray:
        zfpy = _need("zfpy", "zfp")
        values = zfpy.decompress_numpy(bytes(payload))
        return values.reshape(tuple(int(s) for s in shape))


CODECS = {"sz3": SZ3(), "zfp": ZFP()}


def codec(name: str):
    """The codec called ``name`` (one of :data:`CODECS`)."""
    try:
        return CODECS[name]
    except KeyError:
        raise InvalidParameterError(f"unknown codec '{name}' (codecs: {', '.join(CODECS)}, neural)") from None


def encode(name: str, values: np.ndarray, error_bound=None, psnr=None, ratio=None) -> Encoded:
    """``values`` compressed by codec ``name`` to one target: an ``error_bound`` (in the values' units), a
    volume ``psnr`` (dB) or a compression ``ratio`` against float32.

    Raises
    ------
    fieldscope.errors.InvalidParameterError
        No target or several, a target out of range, or the codec's binding is not installed.
    """
    given = [k for k, v in (("error_bound", error_bound), ("psnr", psnr), ("ratio", ratio)) if v is not None]
    if len(given) != 1:
        raise InvalidParameterError("give one target: --error-bound E, --psnr P or --ratio R")
    c = codec(name)
    span = float(np.max(values) - np.min(values)) or 1.0
    if error_bound is not None:
        if not error_bound > 0:
            raise InvalidParameterError(f"--error-bound must be positive (got {error_bound})")
        return c.encode_bound(values, error_bound)
    if psnr is not None:
        if not 0 < psnr < 300:
            raise InvalidParameterError(f"--psnr must be between 0 and 300 dB (got {psnr})")
        if isinstance(c, SZ3):
            return c.encode_psnr(values, psnr)

        def reaches(e: Encoded) -> bool:
            return volume_psnr(c.decode(e.payload, e.params, values.shape), values) >= psnr

        return _search(c, values, span, reaches, coarser_is_good=False)
    if not ratio > 1:
        raise InvalidParameterError(f"--ratio must be above 1 (got {ratio})")
    if isinstance(c, ZFP):
        return c.encode_rate(values, 32.0 / ratio)
    budget = 4.0 * values.size / ratio
    return _search(c, values, span, lambda e: len(e.payload) <= budget, coarser_is_good=True)


def _search(c, values: np.ndarray, span: float, good, coarser_is_good: bool) -> Encoded:
    """The best encoding meeting a target, by log-bisection of the error bound between 10⁻⁹ and 1 of the
    data's range: for a PSNR target (``good`` at fine bounds) the largest good bound, for a ratio target
    (``good`` at coarse bounds, ``coarser_is_good``) the smallest. Out of reach, the nearest there is."""
    fine, coarse = math.log(1e-9 * span), math.log(span)
    edge = c.encode_bound(values, math.exp(coarse if coarser_is_good else fine))
    if not good(edge):
        return edge
    best = edge
    for _ in range(SEARCH_STEPS):
        mid = 0.5 * (fine + coarse)
        e = c.encode_bound(values, math.exp(mid))
        if good(e):
            best = e
            coarse, fine = (mid, fine) if coarser_is_good else (coarse, mid)
        else:
            coarse, fine = (coarse, mid) if coarser_is_good else (mid, fine)
    return best

"""SZ3 and ZFP through their bindings: an error bound is honoured voxel by voxel, a PSNR target is reached
and a ratio target met, on real CT grids and on float32 fields; bad targets and a missing binding are
refused in one line."""

from __future__ import annotations

import numpy as np
import pytest

from fieldscope import datasets
from fieldscope.errors import InvalidParameterError
from fieldscope.metrics import volume_psnr
from fieldscope.neural import codecs

from ..conftest import data_file


def _tooth() -> np.ndarray:
    from fieldscope.io import load

    return load(data_file("grid/tooth_103x94x161_uint8.raw")).values


def _smooth() -> np.ndarray:
    return datasets.load_demo("marschner_lobb", n=48).values.astype(np.float32)


def _decoded(name: str, encoded: codecs.Encoded, shape) -> np.ndarray:
    return codecs.codec(name).decode(encoded.payload, encoded.params, shape)


@pytest.mark.parametrize("name", ["sz3", "zfp"])
@pytest.mark.parametrize("bound", [0.5, 4.0, 20.0])
def test_an_error_bound_is_honoured_voxel_by_voxel_on_a_ct_scan(name, bound):
    values = _tooth()
    encoded = codecs.encode(name, values, error_bound=bound)
    error = np.abs(_decoded(name, encoded, values.shape).astype(np.float64) - values)
    assert error.max() <= bound * (1 + 1e-6)
    assert len(encoded.payload) < values.size  # smaller than the uint8 scan itself


@pytest.mark.parametrize("name", ["sz3", "zfp"])
def test_an_error_bound_is_honoured_on_a_float32_field(name):
    values = _smooth()
    span = float(values.max() - values.min())
    for bound in (1e-4 * span, 1e-2 * span):
        error = np.abs(_decoded(name, codecs.encode(name, values, error_bound=bound), values.shape) - values)
        assert float(error.max()) <= bound * (1 + 1e-6)


@pytest.mark.parametrize("name", ["sz3", "zfp"])
@pytest.mark.parametrize("target", [30.0, 60.0])
def test_a_psnr_target_is_reached(name, target):
    values = _smooth()
    decoded = _decoded(name, codecs.encode(name, values, psnr=target), values.shape)
    assert volume_psnr(decoded, values) >= target - 0.05


@pytest.mark.parametrize("name", ["sz3", "zfp"])
@pytest.mark.parametrize("ratio", [8.0, 40.0])
def test_a_ratio_target_is_met_at_the_best_quality_the_search_finds(name, ratio):
    values = _smooth()
    encoded = codecs.encode(name, values, ratio=ratio)
    achieved = 4.0 * values.size / len(encoded.payload)
    assert achieved >= 0.9 * ratio  # ZFP's fixed rate carries a small header
    if name == "sz3":  # the smallest bound within the budget: twice finer would not fit
        finer = codecs.encode(name, values, error_bound=0.5 * encoded.params["error_bound"])
        assert 4.0 * values.size / len(finer.payload) < ratio


def test_volume_psnr_is_on_the_reference_range():
    reference = np.zeros((4, 4, 4))
    reference[0, 0, 0] = 10.0
    assert volume_psnr(reference + 0.1, reference) == pytest.approx(20 * np.log10(10.0 / 0.1))
    assert volume_psnr(reference, reference) == np.inf


@pytest.mark.parametrize(
    ("targets", "message"),
    [
        ({}, "give one target"),
        ({"error_bound": 1.0, "psnr": 40.0}, "give one target"),
        ({"error_bound": -1.0}, "must be positive"),
        ({"psnr": 0.0}, "between 0 and 300"),
        ({"ratio": 0.5}, "above 1"),
    ],
)
def test_bad_targets_are_refused_in_one_line(targets, message):
    with pytest.raises(InvalidParameterError, match=message):
        codecs.encode("sz3", _smooth(), **targets)


def test_an_unknown_codec_and_a_missing_binding_are_named(monkeypatch):
    with pytest.raises(InvalidParameterError, match="unknown codec 'lz4'"):
        codecs.encode("lz4", _smooth(), error_bound=1.0)
    import importlib

    real = importlib.import_module

    def without_zfpy(name, *args):
        if name == "zfpy":
            raise ImportError("no zfpy")
        return real(name, *args)

    monkeypatch.setattr(importlib, "import_module", without_zfpy)
    with pytest.raises(InvalidParameterError, match=r"needs zfpy: pip install 'fieldscope\[compress\]'"):
        codecs.encode("zfp", _smooth(), error_bound=1.0)

"""Shared fixtures: every kernel test runs on every available device; real data from ../shared/data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from fieldscope import device as devices

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("FIELDSCOPE_DATA", ROOT.parent / "shared" / "data"))
REQUIRE_DATA = os.environ.get("FIELDSCOPE_REQUIRE_DATA") == "1"

# Hypothesis profiles of the fuzz tests (tests/fuzz; property: a one-line FieldscopeError or a valid result,
# never another exception, never a hang): ``ci`` (the default, what .ci/run runs) 200 cases per target, ``fuzz``
# 2,000, chosen by ``pytest -m fuzz`` or ``--hypothesis-profile fuzz``; each case under a 5 s deadline.
_FUZZ = dict(
    deadline=5000,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture, HealthCheck.data_too_large],
)
settings.register_profile("ci", max_examples=200, **_FUZZ)
settings.register_profile("fuzz", max_examples=2000, **_FUZZ)
settings.load_profile("ci")


def pytest_configure(config):
    if config.getoption("markexpr", "") == "fuzz" and not config.getoption("hypothesis_profile", None):
        settings.load_profile("fuzz")


@pytest.fixture(params=devices.available_devices())
def device(request) -> str:
    """Each available Warp device: ``cpu`` always, ``cuda:N`` where present."""
    return request.param


def data_file(relative: str) -> Path:
    """Path of a file in ../shared/data; skips the test when absent (fails under FIELDSCOPE_REQUIRE_DATA=1)."""
    path = DATA / relative
    if not path.exists():
        message = f"shared data file missing: {path}"
        if REQUIRE_DATA:
            pytest.fail(message)
        pytest.skip(message)
    return path


@pytest.fixture
def ct_head() -> Path:
    return data_file("grid/vis_male_128x256x256_uint8.raw")

"""Shared fixtures: every kernel test runs on every available device; real data from ../shared/data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from fieldscope import device as devices

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("FIELDSCOPE_DATA", ROOT.parent / "shared" / "data"))
REQUIRE_DATA = os.environ.get("FIELDSCOPE_REQUIRE_DATA") == "1"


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

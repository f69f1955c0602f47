"""Voronoi cells → grid: refusals that keep the grid meaningful."""

from __future__ import annotations

import numpy as np
import pytest

from fieldscope.errors import InvalidParameterError
from fieldscope.fields import VoronoiField
from fieldscope.resample.voronoi_grid import resample


def test_a_cell_far_outside_the_rest_is_refused():
    rng = np.random.default_rng(4)
    pos = np.concatenate([rng.normal(0.5, 0.05, (300, 3)), [[1e6, 0.5, 0.5]]])
    cells = VoronoiField(pos, np.full(301, 1e-4), {"density": np.ones(301)}, field="density")
    with pytest.raises(InvalidParameterError, match=r"^1 of 301 cells lie far outside the rest: .* would take"):
        resample(cells, 32, "mean", "cpu")

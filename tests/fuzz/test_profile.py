"""The fuzz profiles themselves: ci runs at least 200 cases per target."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

_SEEN = []


@given(st.integers())
def test_ci_profile_runs_200_cases(n):
    _SEEN.append(n)


def test_profile_counts():
    assert settings().max_examples >= 200
    assert len(_SEEN) >= min(200, settings().max_examples)

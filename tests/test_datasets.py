"""Built-in demos are deterministic and have the structure their docs promise."""

from __future__ import annotations

import numpy as np
import pytest

from fieldscope import datasets
from fieldscope.cli import main
from fieldscope.errors import InvalidParameterError


def test_sph_clumps_is_deterministic_and_clustered():
    a, b = datasets.sph_clumps(20_000, seed=4), datasets.sph_clumps(20_000, seed=4)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.array_equal(a.positions, datasets.sph_clumps(20_000, seed=5).positions)
    assert abs(a.masses.sum() - 1.0) < 1e-12
    spread = np.percentile(a.support, 99) / np.percentile(a.support, 1)
    assert spread > 20  # clumps and background: supports span more than a decade
    assert "temperature" in a.field_names() and a.field_units["temperature"] == "K"


def test_clump_positions_are_the_demo_positions_without_the_neighbour_search():
    positions, centres, scales = datasets.clump_positions(20_000, seed=4)
    np.testing.assert_array_equal(positions, datasets.sph_clumps(20_000, seed=4).positions)
    assert centres.shape == (16, 3) and np.all((0.005 <= scales) & (scales <= 0.05))
    background = positions[20_000 - 6_000 :]  # the last ⌊0.3 n⌋ are uniform in the unit cube
    np.testing.assert_allclose(background.mean(axis=0), 0.5, atol=0.02)
    np.testing.assert_allclose(background.var(axis=0), 1 / 12, rtol=0.05)


def test_bubble_has_two_phases_and_a_light_bubble():
    b = datasets.bubble(8000)
    counts = np.bincount(b.phase)
    assert len(counts) == 2 and 0 < counts[1] < counts[0]
    assert b.densities[b.phase == 1].max() < 0.05 * b.densities[b.phase == 0].min()


def test_demo_field_selection_through_the_cli(tmp_path, capsys):
    out = tmp_path / "b.png"
    assert (
        main(
            [
                "render",
                "--demo",
                "bubble",
                "--field",
                "phase",
                "--width",
                "24",
                "--height",
                "24",
                "--json",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert '"field": "phase"' in capsys.readouterr().out
    assert main(["render", "--demo", "shells", "--field", "pressure", "-o", str(out)]) == 2


@pytest.mark.parametrize(
    "name, options, needle",
    [
        ("shells", {"n": 1e6}, "option n"),
        ("shells", {"n": "abc"}, "option n"),
        ("shells", {"seed": 1}, "option seed"),
        ("bubble", {"n": 1e9}, "option n"),
        ("bubble", {"radius": float("nan")}, "option radius"),
        ("sheet", {"bogus": 1}, "option bogus"),
        ("nosuch", {}, "unknown demo"),
    ],
)
def test_demo_options_are_bounded(name, options, needle):
    """A demo's options are validated with bounds before anything is allocated (sessions and explorer messages
    are hostile until checked)."""
    with pytest.raises(InvalidParameterError, match=needle) as info:
        datasets.load_demo(name, **options)
    assert "\n" not in str(info.value)


def test_demo_options_accept_integral_floats():
    """JSON numbers such as 1e3 are integers where the option is one."""
    assert datasets.demo_options("bubble", {"n": 1e3}) == {"n": 1000}
    assert datasets.load_demo("shells", n=8).values.shape == (8, 8, 8)

"""The public API's docstrings: numpydoc sections naming every parameter, with units for lengths and angles.

The API reference (``docs/``, built by ``.ci/run`` with warnings as errors) is made from these docstrings.
Sphinx checks that they parse; this checks what it cannot: that each public callable documents every
parameter it takes, and says the units of the ones that are lengths or angles.
"""

from __future__ import annotations

import dataclasses
import inspect
import re

import pytest

import fieldscope as fs
from fieldscope.fields import GridField, SphField, VoronoiField
from fieldscope.fields.sheet import SheetField

#: Parameters that are lengths (their description must name length units) and angles (degrees).
LENGTHS = {"positions", "support", "box", "spacing", "origin", "target", "distance", "ortho_height", "bounds"}
LENGTHS |= {"unit_distance", "step"}
ANGLES = {"azimuth", "elevation", "fov"}

#: Callables whose docstrings document every parameter.
DOCUMENTED = [
    fs.load,
    fs.describe,
    fs.render,
    fs.compare,
    fs.explore,
    fs.Camera,
    fs.Camera.framed,
    fs.Camera.params,
    fs.Camera.extent,
    fs.TransferFunction,
    fs.TransferFunction.resolved,
    fs.TransferFunction.normalise,
    fs.TransferFunction.colour,
    fs.TransferFunction.opacity_at,
    fs.TransferFunction.is_transparent,
    fs.TransferFunction.step_lut,
    fs.TransferFunction.params,
    fs.TransferFunction.map_scalar,
    GridField,
    GridField.device_values,
    SphField,
    SphField.select,
    SphField.particle_values,
    SphField.phase_values,
    SphField.summed_densities,
    VoronoiField,
    VoronoiField.cell_values,
    SheetField,
    SheetField.select,
    SheetField.cube_vertices,
    fs.Scene,
    fs.DataSource,
    fs.RenderSettings,
    fs.RenderResult,
]


def sections(doc: str) -> dict[str, dict[str, str]]:
    """The numpydoc sections of ``doc``: title -> {entry name -> its description}.

    An entry is a line at the section's indentation (``name`` or ``name : type``; ``a, b`` names two);
    its description is the indented text below it.
    """
    lines = inspect.cleandoc(doc).splitlines()
    out: dict[str, dict[str, str]] = {}
    entries: dict[str, str] | None = None
    names: list[str] = []
    for i, line in enumerate(lines):
        if re.fullmatch(r"-{3,}", line.strip()):
            continue
        if i + 1 < len(lines) and line.strip() and re.fullmatch(r"-{3,}", lines[i + 1].strip()):
            entries = out.setdefault(line.strip(), {})
            names = []
        elif entries is not None and line and not line[0].isspace():
            names = [n.strip().lstrip("*") for n in line.split(" : ")[0].split(",")]
            entries.update({n: "" for n in names})
        elif entries is not None:
            for n in names:
                entries[n] = (entries[n] + " " + line.strip()).strip()
    return out


def parameters(obj) -> list[str]:
    """The names a caller passes to ``obj``: a pydantic model's fields, else its signature's parameters."""
    if hasattr(obj, "model_fields"):
        return list(obj.model_fields)
    if dataclasses.is_dataclass(obj):
        return [f.name for f in dataclasses.fields(obj)]
    function = obj.__init__ if inspect.isclass(obj) else obj
    return [p for p in inspect.signature(function).parameters if p not in ("self", "cls")]


def name(obj) -> str:
    return obj.__qualname__


def check(obj) -> None:
    doc = inspect.getdoc(obj) if not inspect.isclass(obj) else obj.__doc__
    assert doc and doc.strip(), f"{name(obj)} has no docstring"
    documented = sections(doc).get("Parameters", {})
    missing = [p for p in parameters(obj) if p not in documented]
    assert not missing, f"{name(obj)}: Parameters does not document {missing}"
    for p, text in documented.items():
        if p in LENGTHS:
            assert re.search(r"length unit", text), f"{name(obj)}: '{p}' does not say its length units"
        if p in ANGLES:
            assert "degree" in text, f"{name(obj)}: '{p}' does not say it is in degrees"


@pytest.mark.parametrize("obj", DOCUMENTED, ids=name)
def test_parameters_documented_with_units(obj):
    check(obj)


def test_sections_parser():
    doc = """Summary.

    Parameters
    ----------
    a, b : float
        Two lengths in field length units.
    **options
        More.

    Returns
    -------
    float
        The sum.
    """
    parsed = sections(doc)
    assert set(parsed) == {"Parameters", "Returns"}
    assert parsed["Parameters"] == {
        "a": "Two lengths in field length units.",
        "b": "Two lengths in field length units.",
        "options": "More.",
    }
    assert list(parsed["Returns"]) == ["float"]

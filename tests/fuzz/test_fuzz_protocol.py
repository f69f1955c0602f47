"""Fuzzing the explorer's protocol: arbitrary messages through :func:`protocol.parse` and :func:`server.apply`.

Messages of every type with random and mistyped payloads, random objects and text that is not JSON, each
applied to a fresh viewer of a tiny demo. The property: a :class:`FieldscopeError` with a one-line message,
or success; never another exception. Demos are asked for with small sizes (or sizes out of bounds), so
each case stays in milliseconds.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import event, given
from hypothesis import strategies as st

from fieldscope import DataSource, RenderSettings, Scene
from fieldscope.app import protocol
from fieldscope.app.server import apply
from fieldscope.app.viewer import Viewer
from fieldscope.errors import FieldscopeError

SCENE = Scene(data=DataSource(demo="shells", options={"n": 16}), render=RenderSettings(width=32, height=32))

# Any JSON value, small.
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=12),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=8,
)
numbers = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False), st.integers(-5, 5000), st.sampled_from([0, -1, 1e308, 1e-308])
)
# What a page would send, mostly: plausible angles, sizes, names and points, with mistyped values mixed in.
plausible = st.one_of(
    st.floats(-400, 400),
    st.integers(0, 64),
    st.none(),
    st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    st.sampled_from([0.5, 1.0, 2.0, 1e-30, 1e30]),
)
maybe = st.one_of(plausible, plausible, numbers, values)


def payload(keys: list[str], value=maybe):
    """An object with some of ``keys`` (and now and then a key no model knows) set to ``value``."""
    return st.dictionaries(st.sampled_from([*keys, "bogus"]), value, max_size=5)


CAMERA = ["projection", "azimuth", "elevation", "zoom", "fov", "up", "target", "distance", "ortho_height"]
TRANSFER = ["colormap", "colors", "opacity", "gaussians", "scale", "vmin", "vmax", "unit_distance", "resolution"]
RENDER = ["mode", "renderer", "preset", "interpolation", "width", "height", "frames", "seed", "p_min", "p_max"]
RENDER += ["step", "skip_empty", "resample_grid", "min_transmittance", "k", "slice_axis", "slice_position"]
WORDS = st.sampled_from(
    ["dvr", "mip", "slice", "projection", "log", "linear", "viridis", "gray", "ortho", "perspective", "+z", "x"]
)
points = st.lists(st.lists(st.one_of(st.floats(-2, 2), values), min_size=1, max_size=5), max_size=4)
# Demo options: small sizes, sizes out of bounds, mistyped values, unknown options.
sizes = st.one_of(st.integers(2, 12), st.integers(1025, 10**12), st.floats(0, 1e7), values)
options = st.one_of(st.fixed_dictionaries({"n": sizes}, optional={"seed": maybe, "wobble": maybe}), values)
demos = st.sampled_from(["shells", "marschner_lobb", "sheet", "nope", None])
paths = st.one_of(
    st.sampled_from(["cube.npy", "./cube.npy", "../secret.npy", "/etc/passwd", "", ".", "missing.npy", "a\x00b"]),
    st.text(max_size=20),
    values,
)
data = st.one_of(
    st.fixed_dictionaries({"demo": demos, "options": options}, optional={"field": maybe, "bogus": maybe}),
    st.fixed_dictionaries({"path": paths}, optional={"field": maybe, "part": maybe}),
    values,
)
scene = st.fixed_dictionaries(
    {"data": data},
    optional={
        "version": st.one_of(st.integers(-2, 3), values),
        "camera": payload(CAMERA, st.one_of(maybe, WORDS)),
        "transfer": payload(TRANSFER, st.one_of(maybe, WORDS, points)),
        "render": payload(RENDER, st.one_of(st.integers(1, 64), maybe, WORDS)),
        "phases": st.lists(payload(TRANSFER), max_size=2),
    },
)
events = st.fixed_dictionaries(
    {"type": st.one_of(st.sampled_from(["LeftButtonPress", "MouseMove", "MouseWheel", "RightButtonRelease"]), values)},
    optional={"x": st.floats(-1, 2), "y": st.floats(-1, 2), "delta": maybe, "shiftKey": maybe, "altKey": maybe},
)


def message(kind: str, **fields):
    return st.fixed_dictionaries({"type": st.just(kind), **fields})


def mostly(good):
    """``good`` three times in four, else anything."""
    return st.one_of(good, good, good, maybe)


messages = st.one_of(
    message("camera", camera=payload(CAMERA, st.one_of(maybe, WORDS))),
    message("transfer", transfer=payload(TRANSFER, st.one_of(maybe, WORDS, points)), phase=mostly(st.none())),
    message("render", render=payload(RENDER, st.one_of(st.integers(1, 64), maybe, WORDS))),
    message("resize", width=mostly(st.integers(1, 96)), height=mostly(st.integers(1, 96))),
    message("interaction", event=mostly(events)),
    message("scene", scene=mostly(scene)),
    message("open", path=mostly(paths)),
    message("data", field=mostly(st.sampled_from(["density", "nope"])), part=mostly(st.none())),
    message(
        "range", to=mostly(st.sampled_from(["data", "visible"])), clip=mostly(st.floats(0, 49)), phase=mostly(st.none())
    ),
    message("session"),
    st.dictionaries(st.one_of(st.just("type"), st.text(max_size=8)), values, max_size=4),
)
texts = st.one_of(
    messages.map(json.dumps),
    messages.map(json.dumps),
    messages.map(json.dumps),
    st.text(max_size=40),
    st.sampled_from(['{"type": "camera", "camera": {"zoom": NaN}}', '{"type": "range", "clip": -Infinity}', "[[[", ""]),
)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """A data root with one small grid file (``cube.npy``)."""
    path = tmp_path_factory.mktemp("root")
    np.save(path / "cube.npy", np.arange(6 * 5 * 4, dtype=np.float32).reshape(6, 5, 4))
    return path


@given(text=texts)
def test_every_message_is_applied_or_refused_in_one_line(root, text):
    viewer = Viewer(SCENE, root, device="cpu")
    try:
        parsed = protocol.parse(text)
    except FieldscopeError as e:
        assert str(e) and "\n" not in str(e), repr(str(e))
        event("refused by parse")
        return
    try:
        apply(viewer, parsed)
        event(f"{parsed.type}: applied")
    except FieldscopeError as e:
        assert str(e) and "\n" not in str(e), repr(str(e))
        event(f"{parsed.type}: refused when applied")

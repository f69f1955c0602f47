"""Fuzzing session JSON: random and mistyped values for every key of the Scene schema.

The property: ``Scene.from_json`` of the text, and ``Scene.load`` of it written to a ``.json`` file, either
give a Scene or raise a FieldscopeError whose message is one line — never another exception.
"""

from __future__ import annotations

import json
import time

import pytest
from hypothesis import event, given, target
from hypothesis import strategies as st

from fieldscope.errors import DataError, FieldscopeError, InvalidParameterError
from fieldscope.scene import Scene

from . import _inputs as fx

DEFAULT = Scene().model_dump(mode="json")


def _leaf_paths(value, prefix=()):
    if isinstance(value, dict):
        yield prefix
        for k, v in value.items():
            yield from _leaf_paths(v, (*prefix, k))
    elif isinstance(value, list):
        yield prefix
        for i, v in enumerate(value):
            yield from _leaf_paths(v, (*prefix, i))
    else:
        yield prefix


#: Every key of the schema (with a few list elements of the defaults), as paths into the scene object.
PATHS = sorted(set(_leaf_paths(DEFAULT)) - {()}, key=str)
texts = st.text(max_size=12) | st.sampled_from(["", "../x", "/etc/passwd", "a\x00b", "nan", "inferno", "psea"])
numbers = st.integers(-(2**70), 2**70) | st.floats() | st.sampled_from([0, -1, 1e308, 2**31, 2**63])
json_values = st.recursive(
    st.none() | st.booleans() | numbers | texts,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(texts, inner, max_size=3),
    max_leaves=10,
)


def _alike(default):
    """Values of the default's own JSON type (most pass the schema, so the checks after it run too)."""
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, int | float) or default is None:
        return numbers | st.none()
    if isinstance(default, str):
        return texts
    if isinstance(default, list):
        return st.lists(numbers | st.lists(numbers, max_size=4), max_size=4)
    return json_values


def _default_at(path):
    value = DEFAULT
    for key in path:
        value = value[key]
    return value


def _set(scene, path, value):
    target = scene
    for key in path[:-1]:
        target = target[key]
    if isinstance(target, list) and path[-1] >= len(target):
        target.append(value)
    else:
        target[path[-1]] = value


def _mutated(data) -> object:
    scene = json.loads(json.dumps(DEFAULT))
    for path in data.draw(st.lists(st.sampled_from(PATHS), min_size=1, max_size=4), label="keys"):
        try:
            values = st.one_of(json_values, _alike(_default_at(path)))
            _set(scene, path, data.draw(values, label=".".join(map(str, path))))
        except (KeyError, IndexError, TypeError):  # an earlier change replaced the object holding this key
            pass
    if data.draw(st.integers(0, 9), label="unknown key?") == 0:
        section = data.draw(st.sampled_from([None, "data", "transfer", "camera", "render"]))
        target = scene if section is None or not isinstance(scene.get(section), dict) else scene[section]
        target[data.draw(texts)] = data.draw(json_values)
    if data.draw(st.integers(0, 19), label="not an object?") == 0:
        scene = data.draw(json_values)
    return scene


def _one_line_or_scene(read, *args) -> None:
    start = time.perf_counter()
    with fx.time_bound():
        try:
            scene = read(*args)
        except FieldscopeError as e:
            message = str(e)
            assert message and "\n" not in message and "\r" not in message, repr(message)
            event(f"{read.__name__}: {type(e).__name__}")
        else:
            assert isinstance(scene, Scene)
            event(f"{read.__name__}: read")
    target(time.perf_counter() - start, label="seconds per case")


@given(data=st.data())
def test_fuzz_session_from_json(data):
    _one_line_or_scene(Scene.from_json, json.dumps(_mutated(data)))


@given(data=st.data(), text=st.booleans())
def test_fuzz_session_file(data, text, tmp_path_factory):
    """Scene.load of a .json file: mutated scenes, or arbitrary text (not JSON, not UTF-8)."""
    content = json.dumps(_mutated(data)).encode() if text else data.draw(st.binary(max_size=64))
    with fx.case_dir(tmp_path_factory) as tmp:
        path = tmp / "session.json"
        path.write_bytes(content)
        _one_line_or_scene(Scene.load, path)


# ------------------------------------------------------------------ crashes the fuzzers found (plain regressions)
def test_a_key_with_a_control_character_is_named_on_one_line():
    """An unknown key "\\r" made a two-line message (the key is part of where the error is)."""
    with pytest.raises(InvalidParameterError) as err:
        Scene.from_json(json.dumps({**DEFAULT, "\r": None}))
    assert "Extra inputs are not permitted" in str(err.value) and "\r" not in str(err.value)


def test_a_data_path_with_a_nul_byte_is_refused(tmp_path):
    """A relative data path is resolved against the session's folder: a NUL byte made a ValueError."""
    path = tmp_path / "session.json"
    path.write_text(json.dumps({"data": {"path": "a\x00b.raw"}}))
    with pytest.raises(DataError, match=r"data.path 'a\\x00b.raw' is not a usable path"):
        Scene.load(path)

"""Explorer messages: JSON control messages from the page, binary frames back.

A client sends JSON text messages, each an object with a ``type``:

* ``scene`` — a whole scene (the session schema of :class:`fieldscope.Scene`);
* ``camera`` — camera fields to change (``azimuth``, ``elevation``, ``zoom``, ...);
* ``transfer`` — transfer-function fields to change, of the field's TF or, with ``phase``, of one phase's;
* ``render`` — render settings to change (``mode``, ``renderer``, ``preset``, ...);
* ``resize`` — the view's size in pixels;
* ``interaction`` — a pointer event in the trame remote-controlled-area vocabulary
  (``LeftButtonPress``, ``MouseMove``, ``LeftButtonRelease``, ``MouseWheel``, with ``x``, ``y`` in [0, 1]
  of the view, ``shiftKey``, and the wheel's ``delta``);
* ``open`` — a file under the server's data root (``path``, relative to the root; optional ``field``, ``part``,
  and ``region``, six finite numbers x0, y0, z0, x1, y1, z1 with each lower corner below the upper, to read one
  box of a snapshot);
* ``data`` — another ``field`` (or particle type ``part``) of the data shown;
* ``range`` — rescale a transfer function (of ``phase``, if given) to the ``clip`` … 100 − ``clip``
  percentiles of the values in the field (``to: "data"``) or in view (``to: "visible"``);
* ``session`` — ask for the resolved scene (the session to save);
* ``keyframe`` — ``add`` the current view to the scene's camera path (at ``index``, default the end),
  ``delete`` keyframe ``index``, or ``clear`` them; the reply is the ``path``;
* ``movie`` — render the path (``frames`` at ``fps``) on the server, at the view's size or, with
  ``preview``, small; the reply is a ``movie`` message with the URL of the MP4 (``/movies/…``).

The server answers with binary frames — a 4-byte little-endian header length, a JSON header
(``id``, ``version``, ``frames``, ``converged``, ``ms``, ``width``, ``height``, ``format``) and a JPEG
(while interacting) or PNG (converged, with the scene embedded) image — and with JSON text messages of
``type`` ``error`` (``message``), ``status`` (``message``, and ``done`` of ``total`` steps where known:
while a file loads, and for each stage of reading and preparation running over half a second), ``info`` (the field's
description, the fields and renderers to choose from, the resolved scene, histograms, colormap previews)
or ``session`` (the resolved scene). Data paths in the scenes a client sends and receives are relative to
the data root.

Every message is checked here before it is applied: its type, its fields' types and bounds (numbers are
finite: ``NaN`` and ``Infinity`` are not JSON); the fields of ``camera``, ``transfer`` and ``render`` are
checked against the scene's own models when applied. Anything malformed is one
:class:`~fieldscope.errors.InvalidParameterError` line, which the server sends back as an ``error``.
"""

from __future__ import annotations

import json
import struct
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from ..errors import InvalidParameterError
from ..models import one_line

#: Largest control message accepted (bytes).
MAX_MESSAGE_BYTES = 1 << 20
#: Largest view accepted (pixels per side).
MAX_SIDE = 4096
#: Most frames a progressive DVR image may average.
MAX_FRAMES = 1024
#: Largest pointer coordinate accepted, in view widths (a captured drag may leave the view).
MAX_POINTER = 100.0
#: Longest name accepted (paths, fields, particle types, event types).
MAX_NAME = 4096
#: Most frames a movie rendered for a client may have.
MAX_MOVIE_FRAMES = 3600

_Name = Annotated[str, Field(max_length=MAX_NAME)]
_Coordinate = Annotated[float, Field(ge=-MAX_POINTER, le=MAX_POINTER, allow_inf_nan=False)]


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SceneMessage(_Message):
    type: Literal["scene"]
    scene: dict[str, Any]


class CameraMessage(_Message):
    type: Literal["camera"]
    camera: dict[str, Any]


class TransferMessage(_Message):
    type: Literal["transfer"]
    transfer: dict[str, Any]
    phase: int | None = Field(None, ge=0)


class RenderMessage(_Message):
    type: Literal["render"]
    render: dict[str, Any]


class ResizeMessage(_Message):
    type: Literal["resize"]
    width: int = Field(gt=0, le=MAX_SIDE)
    height: int = Field(gt=0, le=MAX_SIDE)


class InteractionEvent(BaseModel):
    """A pointer event (trame's vocabulary; keys this viewer does not use, such as ``altKey``, are ignored)."""

    model_config = ConfigDict(extra="ignore")

    type: _Name
    x: _Coordinate = 0.5
    y: _Coordinate = 0.5
    delta: float = Field(0.0, allow_inf_nan=False)
    shiftKey: bool = False  # noqa: N815 - the DOM's name


class InteractionMessage(_Message):
    type: Literal["interaction"]
    event: InteractionEvent


class OpenMessage(_Message):
    type: Literal["open"]
    path: _Name
    field: _Name | None = None
    part: _Name | None = None
    #: checked as :class:`~fieldscope.scene.DataSource` checks it (finite, lower corner below the upper)
    region: list[Annotated[float, Field(allow_inf_nan=False)]] | None = Field(None, min_length=6, max_length=6)


class DataMessage(_Message):
    type: Literal["data"]
    field: _Name | None = None
    part: _Name | None = None


class RangeMessage(_Message):
    type: Literal["range"]
    to: Literal["data", "visible"] = "data"
    clip: float = Field(1.0, ge=0, lt=50, allow_inf_nan=False)
    phase: int | None = Field(None, ge=0)


class SessionMessage(_Message):
    type: Literal["session"]


class KeyframeMessage(_Message):
    type: Literal["keyframe"]
    action: Literal["add", "delete", "clear"]
    index: int | None = Field(None, ge=0, le=10_000)


class MovieMessage(_Message):
    type: Literal["movie"]
    frames: int = Field(120, ge=1, le=MAX_MOVIE_FRAMES)
    fps: float = Field(30.0, gt=0, le=120, allow_inf_nan=False)
    preview: bool = False


Message = Annotated[
    SceneMessage
    | CameraMessage
    | TransferMessage
    | RenderMessage
    | ResizeMessage
    | InteractionMessage
    | OpenMessage
    | DataMessage
    | RangeMessage
    | SessionMessage
    | KeyframeMessage
    | MovieMessage,
    Field(discriminator="type"),
]
#: Messages that load data (the page shows a progress indicator until the reply).
LOADING = ("scene", "open", "data")
_ADAPTER = TypeAdapter(Message)


def parse(text: str | bytes):
    """The message in ``text``; a one-line :class:`InvalidParameterError` for anything malformed."""
    if len(text) > MAX_MESSAGE_BYTES:
        raise InvalidParameterError(f"message of {len(text)} bytes exceeds {MAX_MESSAGE_BYTES}")
    try:
        raw = json.loads(text, parse_constant=_not_a_number)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InvalidParameterError(f"message is not JSON ({_one_line(e)})") from None
    except RecursionError:
        raise InvalidParameterError("message is nested too deeply") from None
    if not isinstance(raw, dict):
        raise InvalidParameterError(f"message is a JSON {type(raw).__name__}, not an object with a 'type'")
    try:
        return _ADAPTER.validate_python(raw)
    except ValidationError as e:
        raise InvalidParameterError(one_line(e)) from None


def _not_a_number(name: str):
    raise InvalidParameterError(f"message is not JSON ({name} is not a JSON number)")


def _one_line(text) -> str:
    """``text`` on one line, at most 200 characters (a message may quote what it refuses)."""
    line = " ".join(str(text).split())
    return line if len(line) <= 200 else line[:199] + "…"


def pack_frame(header: dict, image: bytes) -> bytes:
    """A binary frame: header length (uint32 LE), the JSON header, the image bytes."""
    head = json.dumps(header).encode()
    return struct.pack("<I", len(head)) + head + image


def unpack_frame(data: bytes) -> tuple[dict, bytes]:
    """Header and image bytes of a binary frame (the inverse of :func:`pack_frame`)."""
    (n,) = struct.unpack_from("<I", data)
    return json.loads(data[4 : 4 + n]), data[4 + n :]

"""The base of fieldscope's JSON models (scene, data source, camera, transfer function, render settings).

Every model is strict the same way: unknown keys are refused, and so is NaN or ±inf in any float (an
infinite azimuth or a NaN opacity point can only give a wrong image or none). A model built directly in
Python (``fs.Camera(azimuth=float("inf"))``) raises the one-line :class:`InvalidParameterError` the CLI
prints; validating nested data (:meth:`BaseModel.model_validate`) keeps pydantic's ``ValidationError`` for
callers that add their own context, and :func:`one_line` words it the same way.
"""

from __future__ import annotations

from typing import ClassVar

from pydantic import BaseModel, ConfigDict, ValidationError

from .errors import InvalidParameterError


def one_line(error: ValidationError, prefix: str = "") -> str:
    """The first problem of ``error`` as ``where: what (got value)`` on one line."""
    err = error.errors()[0]
    where = ".".join(str(x) for x in ((prefix,) if prefix else ()) + tuple(err["loc"])) or "value"
    value = err.get("input")
    got = ""
    if value is None or isinstance(value, int | float | str):
        text = repr(value)
        got = f" (got {text if len(text) <= 40 else text[:37] + '...'})"
    line = " ".join(f"{where}: {err['msg']}{got}".split())  # keys may hold any control character
    return line if len(line) <= 300 else line[:299] + "…"  # and be of any length


class Model(BaseModel):
    """A strict JSON model whose constructor reports bad values as one :class:`InvalidParameterError` line."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    #: The name errors give this model's fields (``camera.zoom``); empty for the scene itself.
    where: ClassVar[str] = ""

    def __init__(self, /, **data):
        try:
            super().__init__(**data)
        except ValidationError as e:
            raise InvalidParameterError(one_line(e, self.where)) from None

"""Renderer plugins: one module per renderer, each registering a :class:`~.base.Renderer`.

The modules of this package are found by walking it, so a new renderer is one new module (and its tests):
it appears in ``--renderer``, its options become command-line flags and explorer controls, and sessions
store them as ``render.renderer = {"name": ..., ...}``. A plugin imports its integrator only when it prepares
a render: every command imports the session schema, which needs no more than the options models (the
integrators' kernel modules cost 0.1 s of start-up).
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import Annotated, Union

from pydantic import Field

from ...errors import InvalidParameterError
from .base import REGISTRY, Plan, Renderer, RendererOptions, Target, register

for _module in pkgutil.iter_modules(__path__):
    if _module.name != "base" and not _module.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_module.name}")

__all__ = [
    "REGISTRY",
    "Plan",
    "Renderer",
    "RendererOptions",
    "Target",
    "default_for",
    "get",
    "options_type",
    "register",
]


def _ordered() -> list[Renderer]:
    position = {name: i for i, name in enumerate(REGISTRY)}
    return sorted(REGISTRY.values(), key=lambda r: (r.rank, position[r.name]))


def get(name: str) -> Renderer:
    """The renderer called ``name``, or a one-line error listing the others."""
    if name not in REGISTRY:
        raise InvalidParameterError(f"unknown renderer '{name}' (available: {', '.join(names())})")
    return REGISTRY[name]


def names() -> list[str]:
    """Renderer names in the order ``--help`` and the explorer list them."""
    return [r.name for r in _ordered()]


def default_for(kind: str, mode: str) -> Renderer:
    """The renderer that draws ``mode`` images of ``kind`` fields when the scene names none."""
    for r in _ordered():
        if (kind, mode) in r.preferred:
            return r
    for r in _ordered():
        if r.draws(kind, mode):
            return r
    modes = sorted({m for r in REGISTRY.values() if kind in r.kinds for m in r.modes})
    hint = f" (use --mode {' or '.join(modes)})" if modes else ""
    raise InvalidParameterError(f"no renderer draws '{mode}' images of {kind} fields yet{hint}")


def options_type():
    """The type of ``render.renderer`` in a scene: the options of every renderer, told apart by ``name``."""
    models = tuple(REGISTRY[n].options for n in names())
    return Annotated[Union[models], Field(discriminator="name")]  # noqa: UP007 (a tuple of types)

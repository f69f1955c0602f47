"""Conversions between field kinds, in one table: what a renderer of another kind needs of a field.

Each conversion is built once and cached on the source field (a Voronoi mesh of 10⁶ cells takes a minute).
"""

from __future__ import annotations

from ..errors import InvalidParameterError

#: (from kind, to kind) -> the conversion (a method name of the source field's class).
CONVERSIONS = {
    ("sph", "voronoi"): "voronoi",  # moving-mesh gas (Arepo) read as particles: its cells, m / ρ each
    ("voronoi", "sph"): "as_particles",  # cells as particles, yt's convention (the sph-proxy renderer)
    ("sph", "sheet"): "sheet",  # dark-matter particles with IDs: their phase-space sheet
}


def convert(field, kinds: tuple[str, ...]):
    """``field`` itself when its kind is one of ``kinds``, else its conversion to the first of ``kinds`` the
    table offers; a one-line error when there is none."""
    if field.kind in kinds:
        return field
    for kind in kinds:
        method = CONVERSIONS.get((field.kind, kind))
        if method is not None:
            return getattr(field, method)()
    raise InvalidParameterError(f"{field.kind} fields cannot be drawn as {' or '.join(kinds)}")


def targets(kind: str) -> list[str]:
    """The kinds a ``kind`` field converts to."""
    return [b for a, b in CONVERSIONS if a == kind]

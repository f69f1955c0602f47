"""Conversions between field kinds, in one table: what a renderer of one kind can make of a field of another.

* **SPH → Voronoi**: particles with densities as the generators of Voronoi cells of volume m / ρ (moving-mesh
  gas, or any SPH set drawn as cells);
* **Voronoi → SPH**: cells as SPH particles of support H = 2 (3V / 4π)^(1/3), yt's convention for Arepo data
  (offered for comparison; ``--renderer sph-proxy``);
* **SPH → sheet**: dark-matter particles on their initial Lagrangian lattice as a phase-space sheet (Abel,
  Hahn & Kaehler 2012), ordered by particle ID.

A renderer asks :func:`convert` for the kinds it draws, in its order of preference. Each conversion is built
once per source field and kept on it (a Voronoi mesh costs ~80 s per 10⁶ cells, and the mesh belongs to the
converted field); the cells and particles follow the source's selected field on every call.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import DataError, InvalidParameterError
from .base import Field
from .sheet import SheetField
from .sph import SphField
from .tetra import lagrangian_order
from .voronoi import VoronoiField


def sph_to_voronoi(field: SphField) -> VoronoiField:
    """The particles as Voronoi cells: each generator's cell volume is m / ρ, its fields those of the particle
    (vectors as vectors: the cells draw their norm; ``CenterOfMass`` is a position)."""
    if field.densities is None:
        raise InvalidParameterError(
            f"{field.source or 'particles'}: Voronoi rendering needs each cell's Density (volume = m / ρ)"
        )
    names = [name for name in field.field_names() if name != "smoothing_length"]
    fields = {name: field.attributes.get(name, field.particle_values(name)) for name in names}
    return VoronoiField(
        field.positions,
        np.asarray(field.masses, dtype=np.float64) / np.asarray(field.densities, dtype=np.float64),
        {k: v for k, v in fields.items() if v is not None},
        units={**field.field_units, "length": field.length_units},
        box=field.box,
        source=field.source,
        meta={k: v for k, v in field.meta.items() if k != "support_convention"},
    )


def voronoi_to_sph(cells: VoronoiField) -> SphField:
    """The cells as SPH particles of support H = 2 (3V / 4π)^(1/3) (yt's convention for Arepo data), with
    the cells' masses (ρ V where they have none) and densities, and the box only where the cells fill it; the
    cubic spline kernel unless the reader was asked for another (``meta["sph_kernel"]``)."""
    density = cells.cell_values("density")
    support = 2.0 * (3.0 * cells.volumes / (4.0 * np.pi)) ** (1.0 / 3.0)
    masses = cells.attributes.get("masses")
    return SphField(
        cells.positions,
        support,
        density * cells.volumes if masses is None else masses,
        attributes={k: v for k, v in cells.attributes.items() if k not in ("density", "masses")},
        densities=density,
        kernel=cells.meta.get("sph_kernel", "cubic"),  # a reader's choice (--kernel), else yt's
        units=cells.field_units,
        length_units=cells.length_units,
        box=cells.box if cells.boundary == "periodic" else None,
        source=cells.source,
        meta={**cells.meta, "support_convention": "Voronoi cells as particles: H = 2 (3V / 4π)^(1/3)"},
    )


def sph_to_sheet(field: SphField) -> SheetField:
    """Dark-matter particles as a phase-space sheet: ordered onto their Lagrangian grid by ID
    (``id − base = (i n + j) n + k``, or x fastest with the ``lagrangian="kji"`` load option; files without
    IDs must store the particles in grid order), one mass per particle, the file's periodic box (or, for a
    file whose header has none, the box its reader names in ``meta["sheet_box"]``)."""
    ids, code = field.ids, field.meta.get("lagrangian", "ijk")
    try:
        order = np.arange(len(field.positions)) if ids is None else lagrangian_order(ids, code)
    except DataError as e:
        where = f"{field.source or 'particles'}: {field.part} particles as a phase-space sheet"
        raise DataError(f"{where}: {e}") from None
    masses = np.asarray(field.masses, dtype=np.float64)
    if not np.allclose(masses, masses[0], rtol=1e-6):
        raise InvalidParameterError(f"{field.source or 'particles'}: a phase-space sheet needs equal masses")
    box = None if field.box is None else float(field.box[0])
    positions = field.positions[order]
    if box is None and "sheet_box" in field.meta:
        lo, box = field.meta["sheet_box"]["lo"], field.meta["sheet_box"]["size"]
        positions = np.mod(positions - lo, box)
    return SheetField(
        positions,
        float(masses[0]),
        box=box,
        units={"length": field.length_units, "density": field.field_units.get("density", "")},
        source=field.source,
        meta={"part": field.part},
    )


@dataclass(frozen=True)
class Conversion:
    """One entry of :data:`CONVERSIONS`: the builder, and whether the result follows the source's selected
    field (cells and particles carry the same fields; a sheet has only its own)."""

    build: Callable[[Field], Field]
    follows_selection: bool


#: ``(from kind, to kind) -> Conversion``: every conversion between field kinds.
CONVERSIONS = {
    ("sph", "voronoi"): Conversion(sph_to_voronoi, follows_selection=True),
    ("voronoi", "sph"): Conversion(voronoi_to_sph, follows_selection=True),
    ("sph", "sheet"): Conversion(sph_to_sheet, follows_selection=False),
}


def targets(kind: str) -> tuple[str, ...]:
    """The kinds a field of ``kind`` converts to (what ``fieldscope renderers`` lists beside each kind)."""
    return tuple(to for (source, to) in CONVERSIONS if source == kind)


def convert(field: Field, kinds: str | tuple[str, ...]) -> Field:
    """``field`` as one of ``kinds``: itself when its kind is among them, else its conversion to the first of
    ``kinds`` (in order) that :data:`CONVERSIONS` has, built once and kept on ``field``.

    Raises
    ------
    InvalidParameterError
        When ``field`` is none of ``kinds`` and converts to none of them.
    """
    kinds = (kinds,) if isinstance(kinds, str) else tuple(kinds)
    if field.kind in kinds:
        return field
    kind = next((k for k in kinds if (field.kind, k) in CONVERSIONS), None)
    if kind is None:
        others = ", ".join(targets(field.kind)) or "no other kind"
        raise InvalidParameterError(
            f"{getattr(field, 'source', None) or 'the data'}: a {field.kind} field cannot be drawn as "
            f"{' or '.join(kinds)} (it converts to {others})"
        )
    conversion = CONVERSIONS[(field.kind, kind)]
    kept = field.__dict__.setdefault("_conversions", {})
    if kind not in kept:
        kept[kind] = conversion.build(field)
    return kept[kind].select(field.name) if conversion.follows_selection else kept[kind]

"""A regular grid over the ranks: each keeps the sub-block of voxels its box's samples interpolate.

A rank's box is drawn on the whole grid's sample lattice (:class:`~fieldscope.render.clip.Clip` with the
lattice box), and a segment that the box's face cuts keeps its sample, up to one ray step outside the box
(:func:`fieldscope.render.integrators.common.segment`). Trilinear interpolation at a sample reads the eight
voxel centres around it, and gradient shading one voxel further; so the block holds the voxels whose
centres lie within a step and two voxels of the box, clamped to the grid. Samples inside the box then read
exactly the values the whole grid gives them, and the composite is the one-rank image.

Every rank resolves the scene against the whole grid before it cuts its block (camera framing, transfer
function range, step, slice plane), as one rank does; the block's own bounds are the data box its rays enter.
"""

from __future__ import annotations

import numpy as np

from .decompose import Node

#: Voxels past the samples' reach a block keeps: one for trilinear interpolation, one for gradients.
APRON = 2


def block_range(field, lo, hi, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxel index ranges ``[i0, i1)`` per axis of ``field`` (a grid) that samples within ``reach`` of the
    box ``lo``–``hi`` (field units) interpolate."""
    origin, spacing, dims = field.origin, field.spacing, field.dims
    first = np.floor((np.asarray(lo, np.float64) - reach - origin) / spacing - 0.5).astype(np.int64) - (APRON - 1)
    last = np.floor((np.asarray(hi, np.float64) + reach - origin) / spacing - 0.5).astype(np.int64) + APRON
    return np.clip(first, 0, dims), np.clip(last + 1, 0, dims)


def block(field, tree: Node, rank: int, reach: float):
    """``rank``'s sub-block of the grid ``field`` (a :class:`~fieldscope.fields.grid.GridField`) for the
    boxes of ``tree``, with samples up to ``reach`` (field units, the ray step) outside its box; the whole
    itself where the block would be all of it."""
    from ..fields.grid import GridField

    leaf = tree.leaf(rank)
    i0, i1 = block_range(field, leaf.lo, leaf.hi, reach)
    if np.all(i0 == 0) and np.all(i1 == field.dims):
        return field
    values = np.ascontiguousarray(field.values[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]])
    return GridField(
        values,
        spacing=field.spacing,
        origin=field.origin + i0 * field.spacing,
        name=field.name,
        units=field.units,
        length_units=field.length_units,
        source=field.source,
        meta={**field.meta, "block": [i0.tolist(), i1.tolist()]},
    )

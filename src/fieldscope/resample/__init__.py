"""Resampling fields to points and regular grids (SPH → grid, Voronoi → grid)."""

from __future__ import annotations


def grid_of(field, n: int, method: str | None = None, device: str = "auto"):
    """``field`` (particles or cells) resampled onto a grid of ``n`` voxels along its longest side, over its
    framing (a region read's box, else its bounds): SPH by ``method`` (``exact``, the mass-conserving kernel
    integrals, by default), Voronoi cells by the cell means (``exact``) or nearest cells, Arepo gas read as
    particles by its cells with ``voronoi-mean`` or ``voronoi-nearest``.

    Raises
    ------
    fieldscope.errors.InvalidParameterError
        ``field`` is a grid already, or ``method`` does not apply.
    """
    from ..errors import InvalidParameterError

    method = method or "exact"
    if method.startswith("voronoi-"):  # Arepo gas as its cells
        from ..fields.convert import convert
        from .voronoi_grid import resample as resample_cells

        cells = convert(field, ("voronoi",))
        return resample_cells(cells, n, method.removeprefix("voronoi-"), device, bounds=field.framing)
    if field.kind == "voronoi":
        from .voronoi_grid import resample as resample_cells

        return resample_cells(field, n, "mean" if method == "exact" else "nearest", device, bounds=field.framing)
    if field.kind != "sph":
        raise InvalidParameterError(f"resampling needs particles or cells; this is a {field.kind} field")
    from .sph_grid import resample

    return resample(field, n, method, device, bounds=field.framing)  # a region's grid covers the region

"""Checks of particle arrays, shared by every particle reader, :class:`~fieldscope.fields.sph.SphField` and the
Voronoi cells the Arepo reader builds.

A file can hold arrays of the wrong length, strings where numbers belong, NaN/inf, massless particles, or
values so large that single-precision arithmetic on the device overflows. Each is refused here with one line
naming the file and the dataset, before anything is computed from the array.
"""

from __future__ import annotations

import numpy as np

from ..arrays import column_range
from ..errors import DataError
from .aliases import canonical

#: Largest |coordinate| (and |coordinate| + support radius) accepted: squared distances between two such
#: points, summed over three axes, stay below float32's 3.4e38 (the device computes in single precision).
MAX_COORDINATE = 1e18
#: A support radius above this many times the data's extent (or the median support, for a tight clump)
#: makes the field's bounds, and so the view, that large: the particles shrink to a point in the image.
MAX_SUPPORT_OVER_EXTENT = 100.0

#: Labels of the arrays in messages when a reader names no dataset.
DEFAULT_LABELS = {
    "positions": "positions",
    "support": "support radii",
    "masses": "masses",
    "densities": "densities",
    "ids": "particle IDs",
    "phase": "phase ids",
}


def kind_name(dtype: np.dtype) -> str:
    """What an array of ``dtype`` holds, in words (``strings``, ``booleans``, or the dtype)."""
    return {
        "S": "strings",
        "U": "strings",
        "O": "objects",
        "b": "booleans",
        "V": "records",
        "c": "complex numbers",
    }.get(dtype.kind, f"{dtype}")


def numeric_array(
    values, where: str, label: str, n: int | None = None, width: int | None = None, integer: bool = False
) -> np.ndarray:
    """``values`` as an array of numbers of shape (n,) (``width`` None) or (n, width); DataError otherwise.

    Parameters
    ----------
    values
        The array as read (any dtype).
    where, label
        The file (or ``"particles"``) and the dataset, for the message.
    n
        The particle count it must match (``None``: any).
    width
        Columns per particle (3 for positions), ``None`` for one value per particle.
    integer
        Whether the values must be integers (IDs, phases).
    """
    arr = np.asarray(values)
    kinds = "iu" if integer else "iuf"
    if arr.dtype.kind not in kinds:
        wanted = "integers" if integer else "numbers"
        raise DataError(f"{where}: {label} holds {kind_name(arr.dtype)} ({arr.dtype}), not {wanted}")
    shape = "(N,)" if width is None else f"(N, {width})"
    if arr.ndim != (1 if width is None else 2) or (width is not None and arr.shape[1] != width):
        raise DataError(f"{where}: {label} has shape {arr.shape}, expected {shape}, one row per particle")
    if n is not None and len(arr) != n:
        raise DataError(f"{where}: {label} has {len(arr)} values for {n} particles")
    return arr


def _particles(count: int) -> str:
    return f"{count} particle" + ("" if count == 1 else "s")


def _finite(arr: np.ndarray, where: str, label: str) -> tuple[float, float]:
    """The smallest and largest of ``arr``, refused where any value is NaN or infinite.

    Two reductions, no temporaries: a minimum or maximum is NaN when any value is, and ±inf when the extreme
    is; only then are the bad values counted for the message."""
    lo, hi = (float(arr.min()), float(arr.max())) if arr.size else (0.0, 0.0)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise DataError(f"{where}: {label}: {bad} NaN/inf values")
    return lo, hi


def check_positions(positions: np.ndarray, where: str, label: str) -> None:
    """Finite positions whose squared distances fit in single precision."""
    lo, hi = column_range(positions)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        _finite(positions, where, label)
    big = float(max(-lo.min(initial=0.0), hi.max(initial=0.0), 0.0))
    if big > MAX_COORDINATE:
        raise DataError(
            f"{where}: {label}: a coordinate of {big:.3g} is beyond ±{MAX_COORDINATE:.0e} "
            "(squared distances would overflow single precision)"
        )


def check_masses(masses: np.ndarray, where: str, label: str) -> None:
    """Finite, positive masses: a massless or negative particle is no matter to draw or integrate."""
    lo, _ = _finite(masses, where, label)
    if lo <= 0:
        bad = int(np.count_nonzero(masses <= 0))
        raise DataError(
            f"{where}: {label}: {_particles(bad)} with zero or negative mass (min {lo:.3g}); "
            "every particle needs a positive mass"
        )


def check_support(support: np.ndarray, positions: np.ndarray, where: str, label: str) -> None:
    """Finite, positive support radii no larger than the data allows (see :data:`MAX_SUPPORT_OVER_EXTENT`)."""
    smallest, largest = _finite(support, where, label)
    if smallest <= 0:
        bad = int(np.count_nonzero(support <= 0))
        raise DataError(f"{where}: {label}: {_particles(bad)} with smoothing length <= 0")
    lo, hi = column_range(positions)
    scale = float((hi - lo).max(initial=0.0))
    if largest > MAX_SUPPORT_OVER_EXTENT * scale:  # the median only where the extent alone would refuse
        scale = max(scale, float(np.median(support)))
    if largest > MAX_SUPPORT_OVER_EXTENT * scale:
        count = int(np.count_nonzero(support > MAX_SUPPORT_OVER_EXTENT * scale))
        raise DataError(
            f"{where}: {label}: {_particles(count)} with a support radius up to {largest:.3g}, more than "
            f"{MAX_SUPPORT_OVER_EXTENT:g} times the data's extent ({scale:.3g}); the view would be that large"
        )
    reach = float(max(-lo.min(initial=0.0), hi.max(initial=0.0), 0.0)) + largest
    if reach > MAX_COORDINATE:
        raise DataError(
            f"{where}: {label}: particles reach {reach:.3g} with their support, beyond ±{MAX_COORDINATE:.0e} "
            "(squared distances would overflow single precision)"
        )


def check_densities(densities: np.ndarray, where: str, label: str) -> None:
    """Densities without NaN/inf (zero or negative ones are replaced by summation, as placeholders)."""
    _finite(densities, where, label)


def checked_particles(positions, support, masses, densities, phase, ids, source, part, datasets):
    """The particle arrays as numbers of one length, finite, with positive masses and sane supports.

    Every reader and the Python API pass through here; messages name the file (``source``) and the dataset
    (``datasets``, by role: see :data:`DEFAULT_LABELS`). Returns ``(positions, support, masses, densities,
    phase, ids)``, the per-particle floats as float32 or float64 as given (other numbers as float64; ``None``
    stays ``None``).
    """
    where = source or "particles"
    labels = {**DEFAULT_LABELS, **(datasets or {})}
    positions = numeric_array(positions, where, labels["positions"], width=3)
    n = len(positions)
    if n == 0:
        raise DataError(f"no {part} particles in {source or 'the data'}")
    if positions.dtype not in (np.float32, np.float64):
        positions = positions.astype(np.float64)
    check_positions(positions, where, labels["positions"])
    per_particle = {}
    for role, values in (("masses", masses), ("support", support), ("densities", densities)):
        if values is not None:
            values = np.asarray(values)
            values = np.full(n, values) if values.ndim == 0 else values
            values = numeric_array(values, where, labels[role], n)
            # Single precision as read stays so (what the device gets): a float64 copy is 4 bytes a particle
            # more per array, for precision no kernel uses.
            per_particle[role] = values if values.dtype in (np.float32, np.float64) else values.astype(np.float64)
    check_masses(per_particle["masses"], where, labels["masses"])
    if support is not None:
        check_support(per_particle["support"], positions, where, labels["support"])
    if densities is not None:
        check_densities(per_particle["densities"], where, labels["densities"])
    phase = None if phase is None else numeric_array(phase, where, labels["phase"], n, integer=True)
    ids = None if ids is None else numeric_array(ids, where, labels["ids"], n, integer=True)
    return positions, per_particle.get("support"), per_particle["masses"], per_particle.get("densities"), phase, ids


def checked_attributes(attributes: dict, n: int, source) -> dict:
    """Per-particle fields by canonical name (:mod:`fieldscope.fields.aliases`): numeric arrays of ``n`` rows
    (other datasets cannot be drawn and are left out)."""
    out = {}
    for k, v in attributes.items():
        v = np.asarray(v)
        if v.dtype.kind not in "biuf":
            continue
        if v.ndim not in (1, 2) or len(v) != n:
            raise DataError(f"{source or 'particles'}: field '{k}' has shape {v.shape} for {n} particles")
        out[canonical(k)] = v
    return out

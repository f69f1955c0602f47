"""Region reads: the particles or cells of one box of a snapshot, read by chunks, with the bytes counted.

A :class:`Region` is an axis-aligned box in the file's own length units, as the file stores positions
(comoving and per h for a cosmological Gadget/Arepo run; SWIFT's comoving internal units), before any
``physical`` conversion. :func:`read_rows` reads a particle group of an HDF5 snapshot (one file, or every
piece of a multi-file one) keeping the rows whose **support sphere meets the box**: particle i is kept when
the distance from its position to the box is at most its selection radius R_i, which the reader supplies:

* SPH particles: R_i = H_i, the kernel's support (the file's smoothing length times the code's factor), so
  every particle that contributes anywhere inside the box is read, and an image of the box drawn from the
  region equals the whole file's image clipped to the box;
* Voronoi cells (Arepo gas): R_i = :data:`CELL_MARGIN` × the cell's radius (3V/4π)^⅓ from V = m/ρ. The mesh
  of a region needs *ghost generators* beyond the box: a cell is exact when all its Delaunay neighbours are
  read, which a margin of a few cell radii gives where the spacing varies slowly over a few cells; cells
  near the margin's outer edge are not exact, but they lie outside the box;
* particles without smoothing lengths (dark matter): a fixed margin from the mean spacing, as the supports
  come from the nearest neighbours *of the particles read*; near the box faces they may differ from the
  whole file's.

Where the rows are found
------------------------
* SWIFT snapshots with top-level cell metadata (``Cells/Meta-data`` attributes ``size`` and ``dimension``,
  ``Cells/Centres``, ``Cells/Counts/PartTypeN``, ``Cells/OffsetsInFile/PartTypeN``, ``Cells/Files/PartTypeN``
  for multi-file snapshots; the SWIFT manual's "Quick access to particles via hash-tables"): only the
  particle ranges of the cells that can hold a kept particle are read. A cell's extent is the bounding box
  of its particles (``Cells/MinPositions`` / ``MaxPositions``) where the file has them, or else the cell
  grown by :data:`SWIFT_DRIFT` cell lengths (particles drift out of their cell between tree rebuilds, by
  less than a cell length). The box is grown by the largest selection radius among the particles read,
  and more cells are read until no new cell meets it (a fixed point).
* Every other file (Gadget, Arepo, TNG, SWIFT without metadata): a chunked scan of the positions (and of
  what the selection radius needs) in windows of whole HDF5 chunks of about :data:`SCAN_ROWS` rows. TNG's
  offset tables (group catalogues' ``SnapByType``) give the rows of each FoF group and subhalo, not of a
  region of space, so they do not narrow a box; the scan is what finds it.

The other datasets are then read only over the selected rows, as runs of rows (runs closer than
:data:`GAP_ROWS` merged into one read), never by scattered point selections.

A periodic file (a ``BoxSize`` and every position read in [0, box]) wraps: a box crossing a face of the
periodic box is filled with the periodic images of the particles across it, each particle placed at its
image nearest the box's centre (so the box may be at most the periodic box wide). The field a region read
returns is never periodic itself.

:class:`ReadCounter` counts the bytes of every read issued (the arrays the reads return, metadata
included); HDF5 reads whole chunks from disk, so the disk's bytes round up to the chunks touched.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..arrays import column_range
from ..errors import DataError, InvalidParameterError
from ..fields.particle_checks import numeric_array

#: Rows of one window of the chunked scan (rounded to whole HDF5 chunks): 2²¹ rows of float32 positions
#: are 24 MiB, so a window's arrays stay small while each read is large enough to run at the disk's speed.
SCAN_ROWS = 1 << 21
#: Selected rows closer than this many rows are read in one run (a few kB of unneeded rows cost less than
#: one more HDF5 read call).
GAP_ROWS = 1024
#: A Voronoi cell's selection radius, in its own radius (3V/4π)^⅓: the cells meeting the box and all their
#: Delaunay neighbours (up to about two radii further in a slowly varying mesh), with room to spare.
CELL_MARGIN = 4.0
#: How far, in cell lengths, a SWIFT particle may lie outside its top-level cell when the file has no
#: per-cell particle bounds (the SWIFT manual: "not by more than one cell-length").
SWIFT_DRIFT = 1.0


@dataclass(frozen=True)
class Region:
    """An axis-aligned box in the file's length units (as stored: comoving for cosmological runs).

    Attributes
    ----------
    lo, hi
        The lower and upper corners (three finite numbers each, ``lo < hi`` on every axis).
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self):
        lo, hi = (np.asarray(v, dtype=np.float64) for v in (self.lo, self.hi))
        if lo.shape != (3,) or hi.shape != (3,):
            raise InvalidParameterError("region: the corners need three numbers each")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise InvalidParameterError(f"region: numbers must be finite (got {[*lo.tolist(), *hi.tolist()]})")
        if not np.all(lo < hi):
            axis = "xyz"[int(np.argmin(hi - lo))]
            raise InvalidParameterError(
                f"region: x0,y0,z0 must be below x1,y1,z1 on every axis ({axis}: {lo['xyz'.index(axis)]:g} "
                f"is not below {hi['xyz'.index(axis)]:g})"
            )
        object.__setattr__(self, "lo", tuple(float(x) for x in lo))
        object.__setattr__(self, "hi", tuple(float(x) for x in hi))

    @classmethod
    def parse(cls, value, what: str = "region") -> Region:
        """A region from a :class:`Region`, six numbers ``x0, y0, z0, x1, y1, z1`` (a sequence, or a string
        of them separated by commas) or a pair of corners ``(lo, hi)``; a one-line error otherwise."""
        if isinstance(value, Region):
            return value
        if isinstance(value, str):
            try:
                numbers = [float(x) for x in value.split(",")]
            except ValueError:
                raise InvalidParameterError(
                    f"{what}: expected six numbers x0,y0,z0,x1,y1,z1 separated by ',' (got '{value}')"
                ) from None
        else:
            try:
                numbers = np.asarray(value, dtype=np.float64).ravel().tolist()
            except (TypeError, ValueError):
                raise InvalidParameterError(
                    f"{what}: expected six numbers x0,y0,z0,x1,y1,z1 or corners (lo, hi) (got {value!r:.60})"
                ) from None
        if len(numbers) != 6:
            raise InvalidParameterError(f"{what}: expected six numbers x0,y0,z0,x1,y1,z1 (got {len(numbers)})")
        try:
            return cls(tuple(numbers[:3]), tuple(numbers[3:]))
        except InvalidParameterError as e:
            raise InvalidParameterError(str(e).replace("region", what, 1)) from None

    @classmethod
    def around(cls, centre, radius: float) -> Region:
        """The cube of half-side ``radius`` centred on ``centre`` (file length units)."""
        c = np.asarray(centre, dtype=np.float64).ravel()
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise InvalidParameterError(f"--centre: expected three finite numbers (got {np.ravel(centre).tolist()})")
        if not (np.isfinite(radius) and radius > 0):
            raise InvalidParameterError(f"--radius must be a positive number (got {radius:g})")
        return cls(tuple(c - radius), tuple(c + radius))

    @property
    def numbers(self) -> list[float]:
        """``[x0, y0, z0, x1, y1, z1]``."""
        return [*self.lo, *self.hi]

    @property
    def box(self) -> np.ndarray:
        """The corners as a (2, 3) float64 array."""
        return np.array([self.lo, self.hi], dtype=np.float64)

    def scaled(self, factor: float) -> Region:
        """The region in units ``factor`` times smaller (comoving to physical: × a/h)."""
        return Region(tuple(np.multiply(self.lo, factor)), tuple(np.multiply(self.hi, factor)))


@dataclass
class ReadCounter:
    """Bytes and calls of the reads a region read issues (the sizes of the arrays they return)."""

    bytes: int = 0
    reads: int = 0

    def read(self, path: Path, dataset, rows: slice | None = None) -> np.ndarray:
        """``dataset[rows]`` (all of it for ``None``), counted; a one-line error for a damaged file."""
        import h5py

        from .grid_formats import reason

        try:
            values = dataset[()] if rows is None else dataset[rows]
        except (OSError, KeyError, ValueError, TypeError) as e:
            raise DataError(f"{path}: {dataset.name} cannot be read (truncated or corrupt: {reason(e)})") from None
        values = np.empty(0) if isinstance(values, h5py.Empty) else np.asarray(values)
        self.bytes += values.nbytes
        self.reads += 1
        return values


#: ``radius(read, a, b)``: the selection radii of rows [a, b) of one file's group, in length units, where
#: ``read(name, a, b)`` reads rows of the group's dataset of lower-case ``name`` (counted).
RadiusOf = Callable[[Callable[[str, int, int], np.ndarray], int, int], np.ndarray]


@dataclass
class Selection:
    """The rows a region keeps in one file: their indices and positions (with their periodic shifts)."""

    indices: list = field(default_factory=list)
    positions: list = field(default_factory=list)
    scanned: int = 0
    largest: float = 0.0
    #: whether a position scanned lay outside [0, box]: a cut-out stored with a BoxSize, not to be wrapped
    outside: bool = False

    def add(self, start: int, rows: np.ndarray, positions: np.ndarray, radii: np.ndarray) -> None:
        """Record the kept ``rows`` (relative to ``start``) of a window of ``len(radii)`` rows scanned."""
        self.indices.append(start + rows)
        self.positions.append(positions)
        self.scanned += len(radii)
        if len(radii):
            self.largest = max(self.largest, float(np.max(radii)))

    def rows(self) -> np.ndarray:
        return np.concatenate(self.indices) if self.indices else np.zeros(0, dtype=np.int64)


def kept(positions: np.ndarray, radii: np.ndarray, region: Region, box: np.ndarray | None):
    """The rows that meet ``region`` (their sphere of radius ``radii`` reaches the box) and their positions,
    moved to the periodic image nearest the region's centre when ``box`` (the periodic box) is given.

    A coarse pass of comparisons in the positions' own precision keeps the rows inside the box grown by the
    largest radius (and its periodic images), with a slack above that precision's rounding; the exact
    sphere-box test, in float64, then runs on those alone (over 10⁷ rows the float64 test alone cost 1.8 s).
    """
    p = np.asarray(positions)
    reach = np.asarray(radii)
    grow = float(reach.max()) if len(reach) else 0.0
    lo = np.asarray(region.lo) - grow
    width = np.subtract(region.hi, region.lo) + 2.0 * grow
    p_lo, p_hi = column_range(p)
    scale = float(max(np.abs(p_lo).max(initial=0.0), np.abs(p_hi).max(initial=0.0))) if len(p) else 1.0
    slack = 1e-5 * max(scale + float(np.max(np.abs(lo) + width)), 1e-300)
    # Axis by axis, each on the rows the axes before kept: a small region's later axes see few rows.
    rows = np.arange(len(p))
    for axis in range(3):
        if box is not None and width[axis] + 2.0 * slack >= box[axis]:
            continue  # the grown region spans the periodic box along this axis: every row may meet it
        x = p[rows, axis]
        inside = np.zeros(len(x), dtype=bool)
        for a, b in _intervals(lo[axis], width[axis], None if box is None else box[axis], slack):
            inside |= (x >= a) & (x <= b)
        rows = rows[inside]
    q = p[rows].astype(np.float64)
    r = np.asarray(reach[rows], dtype=np.float64)
    rlo, rhi = np.asarray(region.lo), np.asarray(region.hi)
    if box is not None:
        q = q + box * np.round((0.5 * (rlo + rhi) - q) / box)
    gap = np.maximum(np.maximum(rlo - q, q - rhi), 0.0)
    inside = np.einsum("ij,ij->i", gap, gap) <= r * r
    return rows[inside], q[inside]


def _intervals(lo: float, width: float, box: float | None, slack: float) -> list[tuple[float, float]]:
    """[lo, lo + width] widened by ``slack``, as intervals of positions: itself, or for a periodic box its
    images in [0, box] (two where it crosses a face)."""
    if box is None:
        return [(lo - slack, lo + width + slack)]
    a = lo % box
    out = [(a - slack, a + width + slack)]
    if a + width + slack > box:
        out.append((-slack, a + width + slack - box))
    if a - slack < 0:
        out.append((a - slack + box, box + slack))
    return out


def _windows(start: int, stop: int, dataset) -> list[tuple[int, int]]:
    """[start, stop) cut into scan windows of whole HDF5 chunks (about :data:`SCAN_ROWS` rows)."""
    chunk = dataset.chunks[0] if dataset.chunks else 1
    step = max(1, SCAN_ROWS // chunk) * chunk
    edges = [start, *range(start - start % step + step, stop, step), stop]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def runs(rows: np.ndarray, gap: int = GAP_ROWS, longest: int = SCAN_ROWS) -> list[tuple[int, int]]:
    """Sorted row indices as runs [a, b) of rows to read, runs closer than ``gap`` rows merged, none longer
    than ``longest`` rows (a file in no spatial order merges into one run: read it a window at a time)."""
    if len(rows) == 0:
        return []
    cut = np.flatnonzero(np.diff(rows) > gap)
    starts = np.concatenate([[rows[0]], rows[cut + 1]])
    stops = np.concatenate([rows[cut], [rows[-1]]]) + 1
    out = []
    for a, b in zip(starts.tolist(), stops.tolist(), strict=True):
        out.extend((u, min(u + longest, b)) for u in range(a, b, longest))
    return out


@dataclass
class RegionRead:
    """What :func:`read_rows` read: the group's datasets over the kept rows (lower-case keys), their names
    as the file spells them, and the facts of the read (``facts``: method, rows scanned and kept, bytes)."""

    data: dict
    names: dict
    facts: dict


def read_rows(path: Path, files: list[Path], group: str, region: Region, radius_of: RadiusOf, box) -> RegionRead:
    """The rows of ``group`` whose selection sphere meets ``region``, from ``files`` (the snapshot's pieces
    in order, or the one file).

    Parameters
    ----------
    path : pathlib.Path
        The file named by the user (for messages; its ``Cells/`` metadata, when present, covers every piece).
    files : list of pathlib.Path
        The files holding the particles, in the snapshot's order.
    group : str
        The particle group (``PartType0``).
    region : Region
        The box, in the file's length units.
    radius_of : callable
        The selection radii of a window of rows (:data:`RadiusOf`).
    box : numpy.ndarray or None
        The periodic box (3,), or ``None``: no wrapping.

    Returns
    -------
    RegionRead
        The datasets over the kept rows, positions moved to their periodic images in ``coordinates``.

    Raises
    ------
    fieldscope.errors.InvalidParameterError
        The region is wider than the periodic box, or holds no particle.
    fieldscope.errors.DataError
        A dataset or the cell metadata cannot be read or is inconsistent.
    """
    import h5py

    counter = ReadCounter()
    try:
        with h5py.File(path, "r") as h5:
            cells = _cell_table(path, h5, group, counter) if "Cells" in h5 else None
    except OSError as e:
        raise DataError(f"{path}: cannot open HDF5 file ({e})") from None
    selections = [Selection() for _ in files]
    wrapped = box is not None
    if cells is None:
        for k, file in enumerate(files):
            _scan(file, group, region, radius_of, box, counter, selections[k], None)
    else:
        _scan_cells(files, group, region, radius_of, box, counter, selections, cells)
    if wrapped and any(s.outside for s in selections):
        # A BoxSize with a cut-out stored around 0 (the field's own rule): no periodic images after all.
        return read_rows(path, files, group, region, radius_of, None)
    if wrapped:
        _check_periodic(region, box)
    kept_rows = sum(len(s.rows()) for s in selections)
    if kept_rows == 0:
        raise InvalidParameterError(
            f"region {region.numbers} holds no {group} particles (see fieldscope info for the data's bounds)"
        )
    data, names = _gather(files, group, selections, counter)
    data["coordinates"] = np.concatenate([p for s in selections for p in s.positions])
    facts = {
        "region": region.numbers,
        "method": "cells" if cells is not None else "scan",
        "periodic": bool(wrapped and box is not None),
        "rows_scanned": int(sum(s.scanned for s in selections)),
        "rows_kept": int(kept_rows),
        "bytes_read": int(counter.bytes),
        "reads": int(counter.reads),
    }
    return RegionRead(data, names, facts)


def _check_periodic(region: Region, box: np.ndarray) -> None:
    """Refuse a region of a periodic box that is wider than the box (a particle would have several images in
    it) or lies wholly outside it."""
    if np.any(np.subtract(region.hi, region.lo) > box):
        raise InvalidParameterError(
            f"region {region.numbers} is wider than the periodic box {box.tolist()}: read the whole file"
        )
    if np.any(np.asarray(region.hi) < 0) or np.any(np.asarray(region.lo) > box):
        raise InvalidParameterError(
            f"region {region.numbers} lies outside the periodic box from 0 to {box.tolist()} (a region crossing "
            "its faces wraps)"
        )


def _group_of(file: Path, h5, group: str):
    import h5py

    g = h5.get(group)
    if g is None:
        return None  # a piece may hold no particles of this type
    if not isinstance(g, h5py.Group):
        raise DataError(f"{file}: {group} is not a group of datasets")
    if "Coordinates" not in g:
        raise DataError(f"{file}: {group} has no Coordinates")
    return g


def _reader(file: Path, g, counter: ReadCounter):
    """``read(name, a, b)``: rows [a, b) of the group's dataset of lower-case ``name``, one number a row."""
    spelled = {name.lower(): name for name in g}

    def read(name: str, a: int, b: int) -> np.ndarray:
        if name not in spelled:
            raise DataError(f"{file}: {g.name} has no {name} (the selection of a region needs it)")
        values = counter.read(file, g[spelled[name]], slice(a, b))
        return numeric_array(values, str(file), f"{g.name}/{spelled[name]}", n=b - a)

    return read


def _scan(file: Path, group: str, region: Region, radius_of: RadiusOf, box, counter: ReadCounter,
          selection: Selection, ranges: list[tuple[int, int]] | None) -> None:  # fmt: skip
    """Scan ``ranges`` of rows (all rows for ``None``) of one file's group into ``selection``."""
    import h5py

    try:
        with h5py.File(file, "r") as h5:
            g = _group_of(file, h5, group)
            if g is None:
                return
            coords = g["Coordinates"]
            if coords.ndim != 2 or coords.shape[1] != 3:
                raise DataError(f"{file}: {group}/Coordinates has shape {coords.shape}, expected (N, 3)")
            read = _reader(file, g, counter)
            for a, b in ranges if ranges is not None else [(0, coords.shape[0])]:
                if b > coords.shape[0]:
                    raise DataError(f"{file}: cell metadata names rows up to {b}, but {group} has {coords.shape[0]}")
                for u, v in _windows(a, b, coords):
                    p = numeric_array(counter.read(file, coords, slice(u, v)), str(file), coords.name, width=3)
                    r = radius_of(read, u, v)
                    # Column extremes are NaN or ±inf exactly when a value is: one pass a column, no (n, 3) masks.
                    p_lo, p_hi = column_range(p)
                    finite_p = bool(np.all(np.isfinite(p_lo)) and np.all(np.isfinite(p_hi)))
                    if not (finite_p and np.isfinite(r.min(initial=0.0)) and np.isfinite(r.max(initial=0.0))):
                        what = "positions" if not finite_p else "smoothing lengths (or cell sizes)"
                        raise DataError(f"{file}: {group} has {what} that are not finite (rows {u} to {v})")
                    if box is not None and len(p) and (p_lo.min() < 0 or np.any(p_hi > box)):
                        selection.outside = True
                    with np.errstate(over="ignore", invalid="ignore"):  # huge supports: every row a candidate
                        rows, moved = kept(p, r, region, box)
                    selection.add(u, rows, moved, r)
    except OSError as e:
        raise DataError(f"{file}: snapshot cannot be read ({e})") from None


# ----------------------------------------------------------------------------------- SWIFT cell metadata
@dataclass
class CellTable:
    """SWIFT's top-level cells for one particle type: each cell's particle extent, file and row range."""

    lo: np.ndarray
    hi: np.ndarray
    files: np.ndarray
    offsets: np.ndarray
    counts: np.ndarray


def _cell_table(path: Path, h5, group: str, counter: ReadCounter) -> CellTable | None:
    """The ``Cells/`` metadata of ``group`` (``None`` when the file has none for it); one-line errors for
    metadata that does not fit together."""
    import h5py

    cells = h5["Cells"]
    need = ("Centres", f"Counts/{group}", f"OffsetsInFile/{group}")
    if not isinstance(cells, h5py.Group) or "Meta-data" not in cells or not all(n in cells for n in need):
        return None
    try:
        size = np.asarray(cells["Meta-data"].attrs.get("size", np.zeros(0)), dtype=np.float64).ravel()
    except (TypeError, ValueError):
        size = np.zeros(0)
    if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
        raise DataError(f"{path}: attribute Cells/Meta-data/size is {size.tolist()}, expected three positive numbers")
    centres = _table(path, cells, "Centres", counter)
    if centres.ndim != 2 or centres.shape[1] != 3 or not np.all(np.isfinite(centres)):
        raise DataError(f"{path}: Cells/Centres has shape {centres.shape}, expected finite numbers (Ncells, 3)")
    n = len(centres)
    columns = {}
    for name in ("Counts", "OffsetsInFile", "Files"):
        key = f"{name}/{group}"
        values = _table(path, cells, key, counter).ravel() if key in cells else np.zeros(n, np.int64)
        if len(values) != n or values.dtype.kind not in "iu" or np.any(values < 0):
            raise DataError(f"{path}: Cells/{key} must hold {n} whole numbers ≥ 0, one per cell")
        columns[name] = values.astype(np.int64)
    counts, offsets, files = columns["Counts"], columns["OffsetsInFile"], columns["Files"]
    lo, hi = centres - (0.5 + SWIFT_DRIFT) * size, centres + (0.5 + SWIFT_DRIFT) * size
    bounds = (f"MinPositions/{group}", f"MaxPositions/{group}")
    if all(b in cells for b in bounds):
        low, high = (_table(path, cells, b, counter) for b in bounds)
        if low.shape != (n, 3) or high.shape != (n, 3):
            raise DataError(f"{path}: Cells/MinPositions and MaxPositions of {group} must be (Ncells, 3) numbers")
        known = np.all(np.isfinite(low) & np.isfinite(high) & (low <= high), axis=1)  # others: the drift rule
        lo[known], hi[known] = low[known], high[known]
    full = counts > 0
    return CellTable(lo[full], hi[full], files[full], offsets[full], counts[full])


def _table(path: Path, cells, name: str, counter: ReadCounter) -> np.ndarray:
    """A dataset of the ``Cells`` group as numbers; a one-line error for anything else."""
    import h5py

    ds = cells.get(name)
    if not isinstance(ds, h5py.Dataset):
        raise DataError(f"{path}: Cells/{name} is not a dataset")
    values = counter.read(path, ds)
    if values.dtype.kind not in "iuf":
        raise DataError(f"{path}: Cells/{name} holds {values.dtype}, not numbers")
    return values


def _cells_meeting(cells: CellTable, region: Region, margin: float, box) -> np.ndarray:
    """Whether each cell's particle extent meets the region grown by ``margin`` (with periodic images)."""
    lo, hi = cells.lo, cells.hi
    rlo, rhi = np.asarray(region.lo) - margin, np.asarray(region.hi) + margin
    if box is not None:
        shift = box * np.round((0.5 * (rlo + rhi) - 0.5 * (lo + hi)) / box)
        lo, hi = lo + shift, hi + shift
    return np.all((lo <= rhi) & (hi >= rlo), axis=1)


def _scan_cells(files: list[Path], group: str, region: Region, radius_of: RadiusOf, box, counter: ReadCounter,
                selections: list[Selection], cells: CellTable) -> None:  # fmt: skip
    """Scan the cells that can hold a kept particle: those meeting the region grown by the largest selection
    radius read so far, until no new cell meets it."""
    done = np.zeros(len(cells.counts), dtype=bool)
    if np.any(cells.files >= len(files)):
        raise DataError(f"{files[0]}: Cells/Files/{group} names file {int(cells.files.max())} of {len(files)}")
    margin = 0.0
    while True:
        new = _cells_meeting(cells, region, margin, box) & ~done
        if not np.any(new):
            return
        done |= new
        for k in np.unique(cells.files[new]):
            mine = new & (cells.files == k)
            order = np.argsort(cells.offsets[mine])
            starts, stops = cells.offsets[mine][order], (cells.offsets[mine] + cells.counts[mine])[order]
            ranges = _merged(starts, stops)
            _scan(files[k], group, region, radius_of, box, counter, selections[k], ranges)
        margin = max(margin, max(s.largest for s in selections))


def _merged(starts: np.ndarray, stops: np.ndarray) -> list[tuple[int, int]]:
    """Row ranges sorted by start, adjacent or overlapping ones joined."""
    out: list[list[int]] = []
    for a, b in zip(starts.tolist(), stops.tolist(), strict=True):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


# ----------------------------------------------------------------------------------- the other datasets
def _gather(files: list[Path], group: str, selections: list[Selection], counter: ReadCounter) -> tuple[dict, dict]:
    """Every dataset of the group over the kept rows of each file, joined in the snapshot's order."""
    import h5py

    parts: dict[str, list] = {}
    names: dict[str, str] = {}
    for file, selection in zip(files, selections, strict=True):
        rows = selection.rows()
        order = np.argsort(rows, kind="stable")
        if np.any(np.diff(rows) < 0):  # cells read out of row order: keep the file's order
            rows = rows[order]
            selection.indices = [rows]
            selection.positions = [np.concatenate(selection.positions)[order]]
        try:
            with h5py.File(file, "r") as h5:
                g = _group_of(file, h5, group)
                if g is None:
                    continue
                n = g["Coordinates"].shape[0]
                for name in g:
                    ds = g[name]
                    if not isinstance(ds, h5py.Dataset) or name == "Coordinates":
                        names.setdefault(name.lower(), name)
                        continue
                    names[name.lower()] = name
                    if ds.shape is None or ds.ndim == 0 or ds.shape[0] != n:
                        values = counter.read(file, ds)  # not one row per particle: as the whole-file reader does
                    else:
                        values = _rows_of(file, ds, rows, counter)
                    parts.setdefault(name.lower(), []).append(values)
        except OSError as e:
            raise DataError(f"{file}: snapshot cannot be read ({e})") from None
    data = {}
    for key, values in parts.items():
        shapes = {v.shape[1:] for v in values}
        if len(shapes) > 1:
            raise DataError(f"{files[0]}: {group}/{names[key]} has rows of shapes {sorted(shapes)} in different pieces")
        data[key] = np.concatenate(values) if len(values) > 1 else values[0]
    return data, names


def _rows_of(file: Path, ds, rows: np.ndarray, counter: ReadCounter) -> np.ndarray:
    """``ds[rows]`` for sorted ``rows``, read as runs of rows (:func:`runs`) and masked."""
    pieces = []
    for a, b in runs(rows):
        block = counter.read(file, ds, slice(a, b))
        inside = rows[np.searchsorted(rows, a) : np.searchsorted(rows, b)]
        pieces.append(block[inside - a])
    if not pieces:
        return np.zeros((0, *ds.shape[1:]), dtype=ds.dtype)
    return np.concatenate(pieces)

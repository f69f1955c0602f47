"""Readers, chosen by sniffing the file.

``load(path)`` returns a :class:`~fieldscope.fields.Field`; ``describe(path)`` returns what
``fieldscope info`` prints. Grid formats live in :mod:`.grid_formats`, SPH particle formats in
:mod:`.sph_formats` (HDF5: SWIFT, Gadget, Arepo, PySPH), :mod:`.binary_formats` (Gadget-2, TIPSY) and
:mod:`.phantom_format` (Phantom native dumps);
compressed fields (``fieldscope compress``) in :mod:`fieldscope.neural.container`.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

from .. import progress
from ..errors import DataError, FieldscopeError, InvalidParameterError
from ..neural import container
from . import binary_formats, grid_formats, phantom_format, sph_formats

__all__ = ["load", "describe", "split_dataset_path"]


def split_dataset_path(path: str | Path) -> tuple[Path, str | None]:
    """Split ``file.h5:/group/dataset`` into the file and the dataset path."""
    text = str(path)
    for ext in (".h5:", ".hdf5:", ".hdf:", ".he5:"):
        i = text.lower().find(ext)
        if i >= 0:
            cut = i + len(ext) - 1
            return Path(text[:cut]), text[cut + 1 :] or None
    return Path(text), None


def _check_exists(path: Path) -> None:
    if not path.exists():
        raise DataError(f"{path}: no such file")
    if path.is_dir():
        raise DataError(f"{path}: is a directory, not a data file")


def _naming_the_file(function):
    """Every error of a reader names the file it was reading (checks deep in a field may not know it)."""

    @functools.wraps(function)
    def wrapper(path, *args, **kwargs):
        try:
            return function(path, *args, **kwargs)
        except FieldscopeError as e:
            file = str(split_dataset_path(path)[0])
            if file in str(e):
                raise
            raise type(e)(f"{file}: {e}") from None

    return wrapper


def source_key(source) -> str:
    """What names the field a :class:`~fieldscope.scene.DataSource` loads: the demo and its options, or the
    file with its modification time (a file rewritten since is read again), field, part, options and region."""
    if source.path is None:
        return json.dumps(["demo", source.demo, source.field, source.options], sort_keys=True)
    file, _ = split_dataset_path(source.path)
    mtime = file.stat().st_mtime_ns if file.exists() else None
    return json.dumps([source.path, mtime, source.field, source.part, source.options, source.region], sort_keys=True)


@_naming_the_file
@progress.staged("read", what=lambda path, *args, **kwargs: split_dataset_path(path)[0].name)
def load(path: str | Path, field: str | None = None, **options):
    """Read ``path`` into a field, the reader chosen by sniffing the file.

    Parameters
    ----------
    path : str or pathlib.Path
        A data file: ``.raw`` (Open SciVis naming, ``name_XxYxZ_dtype.raw``), ``.npy``, ``.nrrd``/``.nhdr``,
        ``.nii``/``.nii.gz``, ``file.h5:/dataset`` (a 3-D HDF5 dataset), or a particle file: SWIFT, Gadget or
        Arepo HDF5 (single or multi-file), PySPH HDF5, Gadget-2 binary (formats 1 and 2), TIPSY, Phantom
        native binary dump.
    field : str, optional
        Field (dataset) name, for files holding several, matched case-insensitively, with the common aliases
        (``density``, ``masses``, ``temperature``, ``smoothing_length``); ``None`` = the file's only field,
        or density for particles.
    **options
        Reader options. Raw files without a conforming name: ``dims`` (x, y, z voxel counts), ``dtype``
        (numpy name) and ``spacing`` (voxel size along x, y, z, in the file's length units; also for the
        other grid formats). Particle files: ``part`` (``gas``, ``dm``, ``stars``; for PySPH an array name
        or ``all``; for Phantom also ``dust``, ``boundary``, ``bulge``, ``sinks`` and ``all``), ``kernel``
        (:data:`fieldscope.sph.kernels.KERNELS`), ``physical`` (SWIFT/Gadget/Arepo HDF5: comoving, per-h
        lengths, masses and densities to physical units: × a/h, / h, × h²/a³),
        ``centre`` (a point in the file's length units to re-centre a periodic box on) and ``lagrangian``
        (the ID → grid map of dark matter drawn as a phase-space sheet: ``"ijk"``,
        id − base = (i N + j) N + k, x slowest, the default; ``"kji"``, x fastest). SWIFT/Gadget/Arepo
        HDF5 also ``region``: a :class:`~fieldscope.io.region.Region`, six numbers x0, y0, z0, x1, y1, z1 or
        corners ``(lo, hi)`` in the file's length units as stored (comoving), to read only the particles
        or cells whose support meets that box (:mod:`fieldscope.io.region`; the field's ``meta["region"]``
        says how, and ``meta["bytes_read"]`` how much was read).

    Returns
    -------
    fieldscope.fields.Field
        A :class:`~fieldscope.fields.GridField` for grids, a :class:`~fieldscope.fields.SphField` for
        particles, a :class:`~fieldscope.fields.VoronoiField` for moving-mesh gas (Arepo: its cells, the
        mesh built on first use). Values keep the file's units, recorded in ``units``;
        positions and bounds are in the file's length units (``length_units`` where the file names them).

    Raises
    ------
    fieldscope.errors.DataError
        The file is missing, unreadable or of an unknown format.
    fieldscope.errors.FieldNotFoundError
        ``field`` is not in the file.
    fieldscope.errors.InvalidParameterError
        An option does not apply (``part`` for a grid) or has a bad value.
    """
    file, dataset = split_dataset_path(path)
    _check_exists(file)
    reader = _particle_reader(file) if dataset is None else None
    if reader is container.read:
        return container.read(file, field=field, **options)
    if options.get("region") is not None and reader is not sph_formats.read_gadget_hdf5:
        raise InvalidParameterError(
            f"{file}: region reads apply to SWIFT, Gadget and Arepo HDF5 snapshots; read this file whole"
        )
    if options.get("region") is None:
        options.pop("region", None)
    if reader is not None:
        lagrangian = options.pop("lagrangian", None)
        particles = reader(file, field=field, **options)
        if lagrangian is not None:
            particles.meta["lagrangian"] = lagrangian  # the ID → grid map of particles drawn as a sheet
        return particles
    reader = grid_formats.reader_for(file)
    if reader is None:
        raise DataError(f"{file}: unrecognised file format (supported: {SUPPORTED})")
    part = options.pop("part", None)
    if part is not None:
        raise InvalidParameterError(f"{file}: --part {part} applies to particle files; this is a regular grid")
    return reader(file, dataset=dataset, field=field, **options)


SUPPORTED = "SWIFT/Gadget/Arepo HDF5, PySPH HDF5, TIPSY, Gadget-2 binary, Phantom; " + grid_formats.SUPPORTED


def _particle_reader(file: Path):
    """The SPH reader for ``file`` (or a compressed field's, :func:`fieldscope.neural.container.read`), or
    None when it is not a particle file."""
    if grid_formats.is_hdf5(file):
        import h5py

        try:
            with h5py.File(file, "r") as h5:
                if container.is_compressed(h5):
                    return container.read
                if sph_formats.is_gadget_hdf5(h5):
                    return sph_formats.read_gadget_hdf5
                if sph_formats.is_pysph(h5):
                    return sph_formats.read_pysph
        except OSError as e:
            raise DataError(f"{file}: cannot open HDF5 file ({grid_formats.reason(e)})") from None
        return None
    if grid_formats.reader_for(file) is not None:
        return None
    if phantom_format.is_phantom(file):  # first: its file id is unambiguous, the others' sniffs less so
        return phantom_format.read_phantom
    if binary_formats.gadget_binary_format(file):
        return binary_formats.read_gadget_binary
    if binary_formats.tipsy_header(file):
        return binary_formats.read_tipsy
    return None


@_naming_the_file
def describe(path: str | Path, region=None) -> dict:
    """A summary of ``path``: what ``fieldscope info`` prints.

    Parameters
    ----------
    path : str or pathlib.Path
        A data file, as for :func:`load` (an HDF5 file without a dataset path lists its datasets).
    region : optional
        Describe only the particles a region read of this box gets (as for :func:`load`).

    Returns
    -------
    dict
        JSON-serialisable: ``file`` and ``kind`` (``grid``, ``sph``, ``hdf5`` for a listing of datasets, ...);
        for a field, its fields with their units and value ranges, ``bounds`` (lower and upper corner, in the
        file's length units) and ``length_units``, plus what the kind knows (grid ``dims``, ``spacing`` and
        ``origin``; particle counts, ``box``, phases).

    Raises
    ------
    fieldscope.errors.DataError
        The file is missing, unreadable or of an unknown format.
    """
    file, dataset = split_dataset_path(path)
    _check_exists(file)
    reader = _particle_reader(file) if dataset is None else None
    if reader is container.read and region is None:
        return container.describe(file)
    options = {} if region is None else {"region": region}
    if reader is sph_formats.read_gadget_hdf5:
        return {"file": str(file), **sph_formats.describe_gadget_hdf5(file), **load(path, **options).describe()}
    if reader is None and grid_formats.is_hdf5(file) and dataset is None and region is None:
        return grid_formats.describe_hdf5(file)
    d = load(path, **options).describe()
    d["file"] = str(file)
    return d

"""Readers, chosen by sniffing the file.

``load(path)`` returns a :class:`~fieldscope.fields.Field`; ``describe(path)`` returns what
``fieldscope info`` prints. Grid formats live in :mod:`.grid_formats`; particle and cell formats join
here as their field kinds arrive.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import DataError, InvalidParameterError
from . import grid_formats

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


def load(path: str | Path, field: str | None = None, **options):
    """Read ``path`` into a field.

    Parameters
    ----------
    path
        A data file: ``.raw`` (Open SciVis naming), ``.npy``, ``.nrrd``/``.nhdr``, ``.nii``/``.nii.gz``,
        or ``file.h5:/dataset``.
    field
        Field (dataset) name, for files holding several.
    options
        Reader options (``spacing``, ``dims``, ``dtype`` for raw files without a conforming name).
    """
    file, dataset = split_dataset_path(path)
    _check_exists(file)
    reader = grid_formats.reader_for(file)
    if reader is None:
        raise DataError(f"{file}: unrecognised file format (supported: {grid_formats.SUPPORTED})")
    part = options.pop("part", None)
    if part is not None:
        raise InvalidParameterError(f"{file}: --part {part} applies to particle files; this is a regular grid")
    return reader(file, dataset=dataset, field=field, **options)


def describe(path: str | Path) -> dict:
    """A summary of ``path``: kind, dimensions, fields, units, bounds."""
    file, dataset = split_dataset_path(path)
    _check_exists(file)
    if grid_formats.is_hdf5(file) and dataset is None:
        return grid_formats.describe_hdf5(file)
    d = load(path).describe()
    d["file"] = str(file)
    return d

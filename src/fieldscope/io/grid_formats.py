"""Regular-grid readers: Open SciVis ``.raw`` (+ JSON sidecar), ``.npy``, NRRD, NIfTI, HDF5 datasets.

Every reader returns a :class:`~fieldscope.fields.grid.GridField` indexed ``[x, y, z]`` with the file's
voxel spacing, and raises :class:`~fieldscope.errors.DataError` with one line for a missing, truncated or
corrupt file.
"""

from __future__ import annotations

import gzip
import json
import re
import zlib
from pathlib import Path

import numpy as np

from ..errors import DataError, FieldNotFoundError, InvalidParameterError
from ..fields.grid import GridField

SUPPORTED = ".raw (name_XxYxZ_dtype.raw), .npy, .nrrd/.nhdr, .nii/.nii.gz, .h5/.hdf5 (file.h5:/dataset)"

_RAW_NAME = re.compile(r"^(?P<stem>.*?)_(?P<x>\d+)x(?P<y>\d+)x(?P<z>\d+)_(?P<dtype>[a-z]+\d+)$", re.I)
_RAW_DTYPES = {
    "uint8": "u1", "int8": "i1", "uint16": "<u2", "int16": "<i2", "uint32": "<u4", "int32": "<i4",
    "float32": "<f4", "float64": "<f8",
}  # fmt: skip
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def reason(error: BaseException) -> str:
    """A library's exception text on one line (h5py, nrrd and nibabel messages can span several)."""
    return " ".join(str(error).split()) or type(error).__name__


def is_hdf5(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(8) == _HDF5_MAGIC
    except OSError:
        return False


def reader_for(path: Path):
    name = path.name.lower()
    if name.endswith(".raw"):
        return read_raw
    if name.endswith(".npy"):
        return read_npy
    if name.endswith((".nrrd", ".nhdr")):
        return read_nrrd
    if name.endswith((".nii", ".nii.gz")):
        return read_nifti
    if is_hdf5(path):
        return read_hdf5
    return None


def _sidecar(path: Path, stem: str | None = None) -> dict:
    """JSON metadata next to ``path`` (``<stem>.json`` or ``<file stem>.json``), or {}."""
    candidates = [path.with_suffix(".json")]
    if stem:
        candidates.insert(0, path.with_name(stem + ".json"))
    for c in candidates:
        if c.exists():
            try:
                return json.loads(c.read_text())
            except json.JSONDecodeError as e:
                raise DataError(f"{c}: sidecar is not valid JSON ({e.msg}, line {e.lineno})") from None
    return {}


def _spacing(option, meta: dict, default=(1.0, 1.0, 1.0)):
    sp = option if option is not None else meta.get("spacing", default)
    try:
        sp = [float(x) for x in np.broadcast_to(np.asarray(sp, dtype=np.float64), (3,))]
    except (TypeError, ValueError):
        raise InvalidParameterError(f"spacing must be 1 or 3 numbers (got {sp!r})") from None
    return sp


def _checked_name(path: Path, field: str | None, available: str) -> None:
    if field is not None and field.lower() not in (available.lower(), "value", "density", "intensity"):
        raise FieldNotFoundError(f"{path}: no field '{field}' (this file holds one field: '{available}')")


def read_raw(path: Path, dataset=None, field=None, spacing=None, dims=None, dtype=None, **_):
    """Open SciVis raw: ``name_XxYxZ_dtype.raw``, x fastest, little-endian; spacing from ``name.json``."""
    m = _RAW_NAME.match(path.name[:-4])
    meta = _sidecar(path, m.group("stem") if m else None)
    if dims is None:
        if m:
            dims = (int(m.group("x")), int(m.group("y")), int(m.group("z")))
        elif "size" in meta:
            dims = tuple(int(x) for x in meta["size"])
        else:
            raise DataError(f"{path}: cannot tell the dimensions (name it name_XxYxZ_uint8.raw or pass dims)")
    dtype_name = (dtype or (m.group("dtype") if m else meta.get("type", ""))).lower()
    if dtype_name not in _RAW_DTYPES:
        raise DataError(f"{path}: unknown voxel type '{dtype_name}' (known: {', '.join(_RAW_DTYPES)})")
    dt = np.dtype(_RAW_DTYPES[dtype_name])
    nx, ny, nz = dims
    if min(dims) <= 0:
        raise DataError(f"{path}: bad dimensions {dims}")
    expected = nx * ny * nz * dt.itemsize
    size = path.stat().st_size
    if size != expected:
        what = "truncated" if size < expected else "larger than its name says"
        raise DataError(f"{path}: file is {what}: {nx}x{ny}x{nz} {dtype_name} needs {expected} bytes, found {size}")
    data = np.fromfile(path, dtype=dt).reshape(nz, ny, nx).transpose(2, 1, 0)
    name = meta.get("name") or (m.group("stem") if m else path.stem)
    _checked_name(path, field, "value")
    return GridField(
        data,
        spacing=_spacing(spacing, meta),
        name="value",
        units=meta.get("units", ""),
        source=str(path),
        meta={"format": "raw", "title": name, "category": meta.get("category", "")},
    )


def read_npy(path: Path, dataset=None, field=None, spacing=None, **_):
    """A 3-D ``.npy`` array indexed ``[x, y, z]``; optional ``<stem>.json`` with ``spacing``, ``origin``,
    ``field``, ``units`` (as ``fieldscope resample`` writes)."""
    try:
        data = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise DataError(f"{path}: not a readable .npy file ({e})") from None
    if data.ndim != 3:
        raise DataError(f"{path}: expected a 3-D array, found shape {data.shape}")
    meta = _sidecar(path)
    name = meta.get("field", "value")
    _checked_name(path, field, name)
    return GridField(
        np.asarray(data),
        spacing=_spacing(spacing, meta),
        origin=meta.get("origin", (0.0, 0.0, 0.0)),
        name=name,
        units=meta.get("units", ""),
        length_units=meta.get("length_units", ""),
        source=str(path),
        meta={"format": "npy"},
    )


# --------------------------------------------------------------------------- NRRD
_NRRD_TYPES = {
    "uchar": "u1", "unsigned char": "u1", "uint8": "u1", "uint8_t": "u1",
    "signed char": "i1", "char": "i1", "int8": "i1", "int8_t": "i1",
    "short": "i2", "short int": "i2", "signed short": "i2", "int16": "i2", "int16_t": "i2",
    "ushort": "u2", "unsigned short": "u2", "uint16": "u2", "uint16_t": "u2",
    "int": "i4", "signed int": "i4", "int32": "i4", "int32_t": "i4",
    "uint": "u4", "unsigned int": "u4", "uint32": "u4", "uint32_t": "u4",
    "float": "f4", "double": "f8",
}  # fmt: skip


def _nrrd_pattern_files(path: Path, spec: str) -> list[Path] | None:
    """Files of a ``data file: name.%d min max step [subdim]`` pattern, or None for a single file."""
    parts = spec.split()
    if len(parts) >= 4 and "%" in parts[0]:
        lo, hi, step = (int(x) for x in parts[1:4])
        return [path.parent / (parts[0] % i) for i in range(lo, hi + 1 if step > 0 else hi - 1, step)]
    return None


def read_nrrd(path: Path, dataset=None, field=None, spacing=None, **_):
    """NRRD with an attached or detached header, including ``data file`` slice patterns."""
    import nrrd

    try:
        with open(path, "rb") as fh:
            header = nrrd.read_header(fh)
    except (nrrd.NRRDError, UnicodeDecodeError, ValueError) as e:
        raise DataError(f"{path}: not a valid NRRD header ({e})") from None
    sizes = [int(x) for x in header.get("sizes", [])]
    if len(sizes) != 3:
        raise DataError(f"{path}: expected a 3-D NRRD, found sizes {sizes}")
    spec = header.get("data file") or header.get("datafile")
    files = _nrrd_pattern_files(path, spec) if spec else None
    if files is None:
        try:
            data, header = nrrd.read(str(path), index_order="F")
        except (nrrd.NRRDError, ValueError, OSError, EOFError, zlib.error) as e:
            raise DataError(f"{path}: cannot read NRRD data ({e})") from None
    else:
        data = _read_nrrd_slices(path, header, sizes, files)
    if spacing is None:
        if "spacings" in header:
            spacing = [float(x) for x in header["spacings"]]
        elif "space directions" in header:
            spacing = [float(np.linalg.norm(v)) for v in np.asarray(header["space directions"], dtype=float)]
    origin = [float(x) for x in header.get("space origin", (0.0, 0.0, 0.0))]
    _checked_name(path, field, "value")
    return GridField(
        np.asarray(data),
        spacing=_spacing(spacing, {}),
        origin=origin,
        name="value",
        source=str(path),
        meta={"format": "nrrd"},
    )


def _read_nrrd_slices(path: Path, header: dict, sizes: list[int], files: list[Path]) -> np.ndarray:
    type_name = str(header.get("type", "")).lower()
    if type_name not in _NRRD_TYPES:
        raise DataError(f"{path}: unsupported NRRD type '{type_name}'")
    dt = np.dtype(_NRRD_TYPES[type_name])
    if dt.itemsize > 1:
        dt = dt.newbyteorder("<" if header.get("endian", "little") == "little" else ">")
    encoding = str(header.get("encoding", "raw")).lower()
    if encoding not in ("raw", "gzip", "gz"):
        raise DataError(f"{path}: NRRD encoding '{encoding}' is not supported for slice files")
    per_file = int(np.prod(sizes)) // len(files)
    chunks = []
    for f in files:
        if not f.exists():
            raise DataError(f"{path}: slice file {f.name} is missing")
        try:
            raw = gzip.decompress(f.read_bytes()) if encoding != "raw" else f.read_bytes()
        except (OSError, EOFError, zlib.error) as e:
            raise DataError(f"{f}: corrupt gzip slice ({e})") from None
        if len(raw) != per_file * dt.itemsize:
            raise DataError(f"{f}: slice is {len(raw)} bytes, expected {per_file * dt.itemsize} (truncated?)")
        chunks.append(np.frombuffer(raw, dtype=dt))
    flat = np.concatenate(chunks)
    return flat.reshape(sizes[::-1]).transpose(2, 1, 0).astype(dt.newbyteorder("="))


# --------------------------------------------------------------------------- NIfTI
def read_nifti(path: Path, dataset=None, field=None, spacing=None, **_):
    """NIfTI-1/2 (``.nii``, ``.nii.gz``): voxel axes as stored, spacing from ``pixdim``."""
    import nibabel

    try:
        img = nibabel.load(str(path))
        data = np.asanyarray(img.dataobj)
    except (nibabel.filebasedimages.ImageFileError, OSError, EOFError, ValueError, zlib.error) as e:
        raise DataError(f"{path}: cannot read NIfTI ({e})") from None
    if data.ndim == 4 and data.shape[3] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise DataError(f"{path}: expected a 3-D image, found shape {data.shape}")
    zooms = img.header.get_zooms()[:3]
    units = img.header.get_xyzt_units()[0] if hasattr(img.header, "get_xyzt_units") else ""
    _checked_name(path, field, "value")
    return GridField(
        data,
        spacing=_spacing(spacing, {"spacing": zooms}),
        name="value",
        length_units=units or "",
        source=str(path),
        meta={"format": "nifti"},
    )


# --------------------------------------------------------------------------- HDF5
def _datasets(h5) -> dict[str, tuple]:
    import h5py

    found = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            found["/" + name] = (obj.shape, str(obj.dtype))

    h5.visititems(visit)
    return found


def _open_hdf5(path: Path):
    import h5py

    try:
        return h5py.File(path, "r")
    except OSError as e:
        raise DataError(f"{path}: cannot open HDF5 file ({e})") from None


def read_hdf5(path: Path, dataset=None, field=None, spacing=None, **_):
    """A 3-D dataset of an HDF5 file (``file.h5:/group/name``), indexed ``[x, y, z]`` as stored.

    Without a dataset path the file must hold exactly one 3-D dataset (or ``field`` names one).
    Spacing comes from the dataset's ``spacing`` or ``element_size_um`` attribute when present.
    """
    with _open_hdf5(path) as h5:
        grids = {k: v for k, v in _datasets(h5).items() if len(v[0]) == 3}
        name = dataset or field
        if name is not None:
            key = name if name.startswith("/") else "/" + name
            match = [k for k in grids if k.lower() == key.lower() or k.lower().endswith(key.lower())]
            if not match:
                have = ", ".join(grids) or "none"
                raise FieldNotFoundError(f"{path}: no 3-D dataset '{name}' (3-D datasets: {have})")
            key = match[0]
        elif len(grids) == 1:
            key = next(iter(grids))
        else:
            have = ", ".join(grids) or "none"
            raise DataError(f"{path}: choose a dataset with {path.name}:/name (3-D datasets: {have})")
        ds = h5[key]
        try:
            data = ds[...]
        except OSError as e:
            raise DataError(f"{path}: dataset {key} cannot be read (truncated or corrupt: {e})") from None
        attrs = dict(ds.attrs)
        if spacing is None:
            spacing = attrs.get("spacing", attrs.get("element_size_um"))
        units = attrs.get("units", "")
        units = units.decode() if isinstance(units, bytes) else str(units)
    return GridField(
        data,
        spacing=_spacing(spacing, {}),
        name=key.rsplit("/", 1)[-1],
        units=units,
        source=f"{path}:{key}",
        meta={"format": "hdf5", "dataset": key},
    )


def describe_hdf5(path: Path) -> dict:
    with _open_hdf5(path) as h5:
        sets = _datasets(h5)
    return {
        "file": str(path),
        "kind": "hdf5",
        "datasets": {k: {"shape": list(s), "dtype": t} for k, (s, t) in sets.items()},
        "hint": f"render a 3-D dataset with {path.name}:/name",
    }

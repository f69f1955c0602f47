"""Regular-grid readers: Open SciVis ``.raw`` (+ JSON sidecar), ``.npy``, NRRD, NIfTI, HDF5 datasets.

Every reader returns a :class:`~fieldscope.fields.grid.GridField` indexed ``[x, y, z]`` with the file's
voxel spacing, and raises :class:`~fieldscope.errors.DataError` with one line for a missing, truncated or
corrupt file.
"""

from __future__ import annotations

import gzip
import json
import re
import tokenize
import zlib
from pathlib import Path

import numpy as np

from ..errors import DataError, FieldNotFoundError, InvalidParameterError, ResourceError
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


#: Sidecar keys whose values must be text (the readers check the numeric ones; others are left alone).
_SIDECAR_TEXT = ("type", "name", "units", "category", "field", "length_units")
#: Most bytes of voxels a reader allocates (the renderers refuse grids of 2^31 voxels or more anyway).
MAX_VOXEL_BYTES = 2**31 * 8
#: Largest |origin| or extent accepted: the renderers' single-precision ray arithmetic stays finite.
MAX_EXTENT = 1e18


def _sidecar(path: Path, stem: str | None = None) -> dict:
    """JSON metadata next to ``path`` (``<stem>.json`` or ``<file stem>.json``), checked, or {}.

    ``size``, ``spacing`` and ``origin`` are returned as tuples of numbers, text keys as strings; a key of
    the wrong type is refused with one line naming the sidecar and the key.
    """
    candidates = [path.with_suffix(".json")]
    if stem:
        candidates.insert(0, path.with_name(stem + ".json"))
    for c in candidates:
        if c.is_file():
            try:
                meta = json.loads(c.read_text())
            except json.JSONDecodeError as e:
                raise DataError(f"{c}: sidecar is not valid JSON ({e.msg}, line {e.lineno})") from None
            except (UnicodeDecodeError, RecursionError) as e:
                raise DataError(f"{c}: sidecar is not readable JSON text ({reason(e)})") from None
            return _checked_sidecar(c, meta)
    return {}


def _checked_sidecar(path: Path, meta) -> dict:
    if not isinstance(meta, dict):
        raise DataError(f"{path}: sidecar must be a JSON object, found {type(meta).__name__}")
    meta = dict(meta)
    for key in _SIDECAR_TEXT:
        if key in meta and meta[key] is not None and not isinstance(meta[key], str):
            raise DataError(f"{path}: sidecar '{key}' must be text, found {json.dumps(meta[key])[:60]}")
    if meta.get("size") is not None:
        size = meta["size"]
        if not (isinstance(size, list) and len(size) == 3 and all(_is_int(x) and x > 0 for x in size)):
            raise DataError(f"{path}: sidecar 'size' must be 3 positive integers [x, y, z], found {_shown(size)}")
        meta["size"] = tuple(size)
    for key in ("spacing", "origin"):
        if meta.get(key) is not None:
            meta[key] = _triple(path, f"sidecar '{key}'", meta[key])
    return meta


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _shown(value) -> str:
    return json.dumps(value)[:60]


def _triple(path, what: str, value) -> tuple[float, float, float]:
    """One number or three, finite and within :data:`MAX_EXTENT`, as three floats."""
    values = value if isinstance(value, list) else [value]
    numbers = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in values)
    if not numbers or len(values) not in (1, 3) or not all(abs(x) <= MAX_EXTENT for x in values):
        raise DataError(f"{path}: {what} must be 1 or 3 finite numbers, found {_shown(value)}")
    return tuple(float(x) for x in values * (3 // len(values)))


def _spacing(option, meta: dict, default=(1.0, 1.0, 1.0)):
    sp = option if option is not None else meta.get("spacing", default)
    try:
        sp = [float(x) for x in np.broadcast_to(np.asarray(sp, dtype=np.float64), (3,))]
    except (TypeError, ValueError):
        shown = " ".join(repr(sp).split())  # an array's repr spans lines
        raise InvalidParameterError(f"spacing must be 1 or 3 numbers (got {shown[:80]})") from None
    if not all(0 < x <= MAX_EXTENT for x in sp):
        raise InvalidParameterError(f"voxel spacing must be positive and at most {MAX_EXTENT:g} (got {sp})")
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
        elif meta.get("size") is not None:
            dims = meta["size"]
        else:
            raise DataError(f"{path}: cannot tell the dimensions (name it name_XxYxZ_uint8.raw or pass dims)")
    dtype_name = (dtype or (m.group("dtype") if m else meta.get("type") or "")).lower()
    if dtype_name not in _RAW_DTYPES:
        raise DataError(f"{path}: unknown voxel type '{dtype_name}' (known: {', '.join(_RAW_DTYPES)})")
    dt = np.dtype(_RAW_DTYPES[dtype_name])
    try:
        nx, ny, nz = (int(x) for x in dims)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{path}: dimensions must be 3 integers (got {dims!r})") from None
    if min(nx, ny, nz) <= 0:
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
        units=meta.get("units") or "",
        source=str(path),
        meta={"format": "raw", "title": name, "category": meta.get("category") or ""},
    )


def _npy_header_fits(path: Path) -> bool:
    """Check a ``.npy`` header before mapping the file: a 3-D array of real numbers that the file holds.

    The header is text NumPy parses as a Python literal, so a damaged one fails in many ways (syntax,
    tokenizer, overflow); each becomes one line naming the file.
    """
    try:
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            fmt = np.lib.format
            shape, _, dtype = (fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0)(f)
            offset = f.tell()
    except (ValueError, OSError, EOFError, SyntaxError, OverflowError, TypeError, tokenize.TokenError) as e:
        raise DataError(f"{path}: not a readable .npy file ({reason(e)})") from None
    if len(shape) != 3:
        raise DataError(f"{path}: expected a 3-D array, found shape {shape}")
    if dtype.kind not in "biuf":
        raise DataError(f"{path}: grid values must be real numbers (the header says {dtype})")
    needed = int(np.prod(shape, dtype=object)) * dtype.itemsize
    found = path.stat().st_size - offset
    if needed != found:
        raise DataError(
            f"{path}: not a readable .npy file (its header's {shape} {dtype} array needs {needed} bytes, "
            f"the file holds {found})"
        )
    return True


def read_npy(path: Path, dataset=None, field=None, spacing=None, **_):
    """A 3-D ``.npy`` array indexed ``[x, y, z]``; optional ``<stem>.json`` with ``spacing``, ``origin``,
    ``field``, ``units`` (as ``fieldscope resample`` writes)."""
    data = np.load(path, mmap_mode="r", allow_pickle=False) if _npy_header_fits(path) else None
    meta = _sidecar(path)
    name = meta.get("field") or "value"
    _checked_name(path, field, name)
    try:
        values = np.asarray(data)
    except (ValueError, OSError) as e:
        raise DataError(f"{path}: not a readable .npy file ({reason(e)})") from None
    return GridField(
        values,
        spacing=_spacing(spacing, meta),
        origin=meta.get("origin") or (0.0, 0.0, 0.0),
        name=name,
        units=meta.get("units") or "",
        length_units=meta.get("length_units") or "",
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


def _nrrd_pattern_files(path: Path, spec: str, slices: int) -> list[Path] | None:
    """Files of a ``data file: name.%d min max step [subdim]`` pattern, or None for a single file.

    The pattern must name between 1 and ``slices`` files (the volume's last axis), so that each holds
    whole slices.
    """
    parts = spec.split()
    if len(parts) < 4 or "%" not in parts[0]:
        return None
    try:
        lo, hi, step = (int(x) for x in parts[1:4])
        numbers = range(lo, hi + 1 if step > 0 else hi - 1, step)
        if not 1 <= len(numbers) <= slices or slices % len(numbers):
            raise DataError(f"{path}: data file pattern '{spec}' names {len(numbers)} files for {slices} slices")
        return [path.parent / (parts[0] % i) for i in numbers]
    except (ValueError, TypeError, OverflowError) as e:
        raise DataError(f"{path}: data file pattern '{spec}' is not 'name%d min max step' ({reason(e)})") from None


def read_nrrd(path: Path, dataset=None, field=None, spacing=None, **_):
    """NRRD with an attached or detached header, including ``data file`` slice patterns."""
    import nrrd

    try:
        with open(path, "rb") as fh:
            header = nrrd.read_header(fh)
    except (nrrd.NRRDError, UnicodeDecodeError, ValueError, TypeError, KeyError, IndexError) as e:
        raise DataError(f"{path}: not a valid NRRD header ({reason(e)})") from None
    except StopIteration:  # pynrrd meets the end of the file before the magic line
        raise DataError(f"{path}: not a valid NRRD header (the file is empty)") from None
    sizes = [int(x) for x in np.ravel(header.get("sizes", []))]
    if len(sizes) != 3 or min(sizes) <= 0:
        raise DataError(f"{path}: expected a 3-D NRRD, found sizes {sizes}")
    spec = header.get("data file") or header.get("datafile")
    files = _nrrd_pattern_files(path, str(spec), sizes[2]) if spec else None
    if files is None:
        try:
            data, header = nrrd.read(str(path), index_order="F")
        except (nrrd.NRRDError, ValueError, OSError, EOFError, zlib.error, KeyError, TypeError, OverflowError) as e:
            # pynrrd looks fields up as written (a type '' is a KeyError) and sizes them as numbers
            raise DataError(f"{path}: cannot read NRRD data ({reason(e)})") from None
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
            raise DataError(f"{f}: corrupt gzip slice ({reason(e)})") from None
        if len(raw) != per_file * dt.itemsize:
            raise DataError(f"{f}: slice is {len(raw)} bytes, expected {per_file * dt.itemsize} (truncated?)")
        chunks.append(np.frombuffer(raw, dtype=dt))
    flat = np.concatenate(chunks)
    return flat.reshape(sizes[::-1]).transpose(2, 1, 0).astype(dt.newbyteorder("="))


# --------------------------------------------------------------------------- NIfTI
#: The most a DEFLATE stream expands (1032:1, its best case: runs of one byte): a gzipped image announcing
#: more voxels than its file can hold is refused before they are allocated.
DEFLATE_MAX_RATIO = 1032


def _check_nifti_size(path: Path, img, shape: tuple) -> None:
    """An image must hold the voxels its header announces (checked before reading them): an uncompressed
    file its bytes, a gzipped one at most :data:`DEFLATE_MAX_RATIO` times its size."""
    if any(int(s) <= 0 for s in shape):
        raise DataError(f"{path}: the header's image dimensions {tuple(int(s) for s in shape)} are not all positive")
    needed = int(np.prod(shape, dtype=object)) * img.get_data_dtype().itemsize
    if needed > MAX_VOXEL_BYTES:
        raise ResourceError(f"{path}: the header's {shape} image needs {needed} bytes, over {MAX_VOXEL_BYTES}")
    if path.name.lower().endswith(".gz"):
        most = DEFLATE_MAX_RATIO * path.stat().st_size
        if needed > most:
            raise DataError(
                f"{path}: the header's {shape} image needs {needed} bytes, more than its "
                f"{path.stat().st_size}-byte gzip can hold ({most})"
            )
    else:
        offset = float(img.header["vox_offset"])
        found = path.stat().st_size - offset
        if not np.isfinite(offset) or offset < 0 or needed > found:
            raise DataError(
                f"{path}: the header's {shape} image needs {needed} bytes at offset {offset:g}, "
                f"the file holds {path.stat().st_size}"
            )


def read_nifti(path: Path, dataset=None, field=None, spacing=None, **_):
    """NIfTI-1/2 (``.nii``, ``.nii.gz``): voxel axes as stored, spacing from ``pixdim``."""
    import nibabel

    broken = (
        nibabel.filebasedimages.ImageFileError,
        nibabel.spatialimages.HeaderDataError,
        OSError,
        EOFError,
        ValueError,
        OverflowError,
        zlib.error,
    )
    try:
        img = nibabel.load(str(path))
        shape = img.shape[:3] if len(img.shape) == 4 and img.shape[3] == 1 else img.shape
        if len(shape) != 3:
            raise DataError(f"{path}: expected a 3-D image, found shape {img.shape}")
        _check_nifti_size(path, img, shape)
        data = np.asanyarray(img.dataobj).reshape(shape)
    except broken as e:
        raise DataError(f"{path}: cannot read NIfTI ({reason(e)})") from None
    except MemoryError:
        raise ResourceError(f"{path}: the header's {shape} image does not fit in memory") from None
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
        raise DataError(f"{path}: cannot open HDF5 file ({reason(e)})") from None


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
            raise DataError(f"{path}: dataset {key} cannot be read (truncated or corrupt: {reason(e)})") from None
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

"""The compressed-field file: one HDF5 file holding a grid compressed by a codec, with what reading,
rendering and judging it needs.

Layout (format ``fieldscope-compressed``, version 1)::

    /                  attributes
        fieldscope_format   "fieldscope-compressed"
        format_version      1
        codec               "sz3", "zfp" or "neural"
        codec_params        JSON: the codec's parameters (error bound, mode, rate, dtype, network sizes)
        dims                (nx, ny, nz) voxels
        dtype               the original grid's stored dtype (uint8, int16, float32, ...)
        spacing, origin     voxel size and the lower corner of the bounds, in length_units
        field, units, length_units, source
        value_range         (min, max) of the original values, in units
        original_bytes      the original grid's bytes as stored; payload_bytes: the payload's
        ratio_float32       4 · voxels / payload bytes; ratio_stored: original_bytes / payload bytes
        quality             JSON, measured when compressed: volume_psnr (dB, on value_range), max_error and
                            rmse (units), image_psnr and image_ssim (the DVR image at the default camera
                            and transfer function against the original grid's, image_size pixels a side)
    /macrocells/lo, /macrocells/hi
                       float32, ⌈dims / brick⌉: each brick's min and max of the values a sample inside it
                       can interpolate (the brick and a one-voxel apron), widened by max_error; attribute
                       brick (voxels a side)
    /payload           uint8: the codec's bytes; for ``neural``, the network's parameters in its weight form
                       (:mod:`.weights`: the tables, then the MLP's weights and biases, in
                       :class:`~.hashgrid.Layout` order), its sizes and the int8 tables' scales in codec_params

A ``neural`` field's macrocells hold the network's values (the hull of the grid's and the network's at the
voxel centres, widened by the largest error there); it is read as a
:class:`~fieldscope.fields.NeuralField`, evaluated where it is sampled.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import DataError

FORMAT = "fieldscope-compressed"
VERSION = 1


def is_compressed(h5) -> bool:
    """Whether an open HDF5 file is a compressed field."""
    return h5.attrs.get("fieldscope_format") in (FORMAT, FORMAT.encode())


def write(path: Path, grid, codec: str, payload: bytes, params: dict, quality: dict, original_bytes: int,
          macrocells=None) -> Path:  # fmt: skip
    """Write ``grid``'s compressed form (``payload`` of ``codec`` with its ``params``) to ``path``
    atomically; ``quality`` as measured; the ``macrocells`` (lo, hi) the decoded field keeps within (by
    default the grid's widened by the largest error); returns the path."""
    import h5py

    from ..render.film import atomic_write

    if macrocells is None:
        widen = float(quality.get("max_error", 0.0))
        glo, ghi = grid.macrocells()
        macrocells = (glo - widen, ghi + widen)
    lo, hi = macrocells
    voxels = int(np.prod(grid.dims))

    def write_to(tmp: Path) -> None:
        with h5py.File(tmp, "w") as h5:
            a = h5.attrs
            a["fieldscope_format"] = FORMAT
            a["format_version"] = VERSION
            a["codec"] = codec
            a["codec_params"] = json.dumps(params)
            a["dims"] = np.asarray(grid.dims, np.int64)
            a["dtype"] = str(grid.values.dtype)
            a["spacing"] = np.asarray(grid.spacing, np.float64)
            a["origin"] = np.asarray(grid.origin, np.float64)
            a["field"] = grid.name
            a["units"] = grid.units
            a["length_units"] = grid.length_units
            a["source"] = str(grid.source or "")
            a["value_range"] = np.array([float(grid.values.min()), float(grid.values.max())])
            a["original_bytes"] = int(original_bytes)
            a["payload_bytes"] = len(payload)
            a["ratio_float32"] = 4.0 * voxels / max(1, len(payload))
            a["ratio_stored"] = original_bytes / max(1, len(payload))
            a["quality"] = json.dumps(quality)
            m = h5.create_group("macrocells")
            m.attrs["brick"] = 8
            m.create_dataset("lo", data=np.asarray(lo, np.float32))
            m.create_dataset("hi", data=np.asarray(hi, np.float32))
            h5.create_dataset("payload", data=np.frombuffer(payload, dtype=np.uint8))

    return atomic_write(path, write_to)


#: The root attributes every reader of the file relies on (:func:`write` writes them all).
ATTRIBUTES = ("codec", "codec_params", "dims", "dtype", "spacing", "origin", "field", "units", "length_units",
              "source", "value_range", "original_bytes", "payload_bytes", "ratio_float32", "ratio_stored",
              "quality")  # fmt: skip


def header(path: Path) -> dict:
    """The root attributes of a compressed field, decoded (JSON parsed, arrays as lists).

    Raises
    ------
    fieldscope.errors.DataError
        An attribute of :data:`ATTRIBUTES` is missing or its JSON does not parse, or the format is newer.
    """
    import h5py

    with h5py.File(path, "r") as h5:
        out = {}
        for k, v in h5.attrs.items():
            v = v.decode() if isinstance(v, bytes) else v
            if k in ("codec_params", "quality"):
                try:
                    v = json.loads(v)
                except (TypeError, ValueError):
                    raise DataError(f"{path}: the compressed field's {k} is not JSON") from None
            elif isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, np.generic):
                v = v.item()
            out[k] = v
    if out.get("format_version", 0) > VERSION:
        raise DataError(f"{path}: compressed-field format {out['format_version']} is newer than this fieldscope reads")
    missing = [k for k in ATTRIBUTES if k not in out]
    if missing:
        raise DataError(f"{path}: a compressed field without its {', '.join(missing)} (damaged or not written whole)")
    return out


def read(path: Path, field: str | None = None, **options):
    """The field of a compressed file: sz3 and zfp decoded on load into a :class:`~fieldscope.fields.GridField`,
    a neural field as a :class:`~fieldscope.fields.NeuralField` (the network, evaluated where sampled); its
    ``meta`` names the codec, the ratio and the quality measured when it was compressed."""
    import h5py

    from ..errors import FieldNotFoundError, InvalidParameterError
    from ..fields import GridField
    from .codecs import codec

    if options:
        raise InvalidParameterError(f"{path}: a compressed field takes no reader options ({', '.join(options)})")
    h = header(path)
    if field not in (None, h["field"]):
        raise FieldNotFoundError(f"{path}: no field '{field}' (fields: {h['field']})")
    with h5py.File(path, "r") as h5:
        try:
            payload = h5["payload"][()].tobytes()
            cells = (h5["macrocells/lo"][()], h5["macrocells/hi"][()]) if h["codec"] == "neural" else None
        except KeyError as e:
            raise DataError(f"{path}: a compressed field without its {e.args[0]} dataset") from None
    meta = {k: h[k] for k in ("codec", "codec_params", "ratio_float32", "ratio_stored", "quality", "dtype")}
    meta["compressed"] = True
    if h["codec"] == "neural":
        return _neural(path, h, payload, cells, meta)
    try:
        values = codec(h["codec"]).decode(payload, h["codec_params"], h["dims"])
    except (ValueError, RuntimeError) as e:
        raise DataError(f"{path}: the {h['codec']} payload does not decode ({e})") from None
    return GridField(values, h["spacing"], h["origin"], h["field"], h["units"], h["length_units"], str(path), meta)


def _neural(path: Path, h: dict, payload: bytes, cells, meta: dict):
    """The :class:`~fieldscope.fields.NeuralField` of a ``neural`` file."""
    from ..fields import NeuralField
    from .network_codec import layout_of
    from .weights import dequantise

    p = h["codec_params"]
    try:
        layout = layout_of(p)
        params = dequantise(payload, layout, p["weights"], p)
    except (DataError, KeyError, ValueError) as e:
        raise DataError(f"{path}: the neural payload does not decode ({e})") from None
    expect = tuple(-(-int(d) // 8) for d in h["dims"])
    if cells[0].shape != expect or cells[1].shape != expect:
        raise DataError(f"{path}: macrocells of shape {cells[0].shape} for a grid of {h['dims']} (expected {expect})")
    return NeuralField(params, layout, h["dims"], h["spacing"], h["origin"], h["value_range"], cells, h["field"],
                       h["units"], h["length_units"], str(path), meta)  # fmt: skip


def describe(path: Path) -> dict:
    """What ``fieldscope info`` prints of a compressed field: the grid, the codec and its parameters, the
    ratios and the quality measured when it was compressed."""
    h = header(path)
    return {
        "file": str(path),
        "kind": "neural" if h["codec"] == "neural" else "grid",
        "compressed": True,
        "codec": h["codec"],
        "codec_params": h["codec_params"],
        "ratio": {"float32": h["ratio_float32"], h["dtype"]: h["ratio_stored"]},
        "quality": h["quality"],
        "dims": h["dims"],
        "dtype": h["dtype"],
        "spacing": h["spacing"],
        "origin": h["origin"],
        "fields": {h["field"]: {"units": h["units"], "range": h["value_range"]}},
        "length_units": h["length_units"],
        "payload_bytes": h["payload_bytes"],
        "original_bytes": h["original_bytes"],
        "source": h["source"],
    }

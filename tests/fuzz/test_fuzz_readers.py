"""Fuzzing every reader with malformed versions of the real sample files.

The property (issue 14, section 3): reading a malformed file with ``fieldscope.io.load`` and
``fieldscope.io.describe`` either gives a valid field (finite bounds) or raises a FieldscopeError whose
message is one line — never another exception, never a hang (:func:`._inputs.time_bound`). Every case
writes its files into a folder of its own, removed afterwards.
"""

from __future__ import annotations

import json
import struct

import h5py
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from . import _inputs as fx

#: Values that break particle and grid data: non-finite, beyond float32, zero, negative, denormal.
BAD_NUMBERS = [np.nan, np.inf, -np.inf, 3e38, -3e38, 1e30, 1e18, 0.0, -1.0, -1e-30, 1e-40, 2.0**31, -(2.0**63)]

ints = st.integers(-(2**31), 2**31 - 1)
small_ints = st.integers(-3, 300)
floats = st.one_of(st.sampled_from(BAD_NUMBERS), st.floats(allow_nan=True, allow_infinity=True, width=64))
short_text = st.text(st.characters(codec="ascii", exclude_characters="\n\r"), max_size=12)
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | floats | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8,
)


# ------------------------------------------------------------------------------------------- HDF5
ATTRIBUTE_VALUES = st.one_of(
    floats,
    ints,
    st.sampled_from([b"abc", "", "x" * 40, True, h5py.Empty("f8"), np.zeros(0), np.zeros(6), np.array([1.0, 2.0])]),
    st.lists(floats, min_size=1, max_size=7).map(np.array),
)


def _as_dtype(values: np.ndarray, kind: str) -> np.ndarray:
    if kind == "strings":
        return np.char.mod("%.3g", values).astype("S8") if values.dtype.kind in "iuf" else values.astype("S8")
    with np.errstate(all="ignore"):
        return values.astype({"ints": np.int64, "bools": bool, "uint8": np.uint8, "float16": np.float16}[kind])


def _reshaped(values: np.ndarray, how: str, k: int) -> np.ndarray:
    values = np.atleast_1d(values)
    if how == "fewer":
        return values[: k % max(len(values), 1)]
    if how == "more":
        return np.concatenate([values, values[: k % max(len(values), 1) + 1]])
    if how == "flat":
        return values.ravel()
    if how == "extra_dim":
        return values[..., None]
    if how == "empty":
        return values[:0]
    if how == "scalar":
        return values.ravel()[0] if values.size else np.float64(k)
    return values.T  # "transposed"


def mutate_hdf5(data, model: fx.H5Model) -> fx.H5Model:
    """One to three random breakages of a file's datasets, attributes or groups."""
    model = model.copy()
    for _ in range(data.draw(st.integers(1, 3), label="breakages")):
        op = data.draw(
            st.sampled_from(["drop", "drop_attr", "drop_group", "group_as_dataset", "dtype", "shape", "values", "attr"])
        )
        keys = sorted(model.datasets)
        if op == "drop" and keys:
            del model.datasets[data.draw(st.sampled_from(keys))]
        elif op == "drop_attr":
            groups = sorted(g for g, a in model.attrs.items() if a)
            if groups:
                g = data.draw(st.sampled_from(groups))
                del model.attrs[g][data.draw(st.sampled_from(sorted(model.attrs[g])))]
        elif op == "drop_group" and len(model.attrs) > 1:
            g = data.draw(st.sampled_from(sorted({k.split("/")[0] for k in [*keys, *model.attrs] if k != "/"})))
            model.attrs = {k: v for k, v in model.attrs.items() if k.split("/")[0] != g}
            model.datasets = {k: v for k, v in model.datasets.items() if k.split("/")[0] != g}
        elif op == "group_as_dataset" and len(model.attrs) > 1:
            g = data.draw(st.sampled_from(sorted(k for k in model.attrs if k != "/")))
            model.attrs = {k: v for k, v in model.attrs.items() if k != g and not k.startswith(g + "/")}
            model.datasets = {k: v for k, v in model.datasets.items() if not k.startswith(g + "/")}
            model.datasets[g] = np.zeros(3)
        elif op == "attr":
            g = data.draw(st.sampled_from(sorted(model.attrs)))
            names = sorted(model.attrs[g]) + ["BoxSize", "MassTable", "Redshift", "HubbleParam", "Time"]
            model.attrs[g][data.draw(st.sampled_from(names))] = data.draw(ATTRIBUTE_VALUES)
        elif keys:
            key = data.draw(st.sampled_from(keys))
            values = np.asarray(model.datasets[key])
            if op == "dtype" and values.dtype.kind in "iufb":
                kind = data.draw(st.sampled_from(["strings", "ints", "bools", "uint8", "float16"]))
                model.datasets[key] = _as_dtype(values, kind)
            elif op == "shape":
                how = data.draw(
                    st.sampled_from(["fewer", "more", "flat", "extra_dim", "empty", "scalar", "transposed"])
                )
                model.datasets[key] = _reshaped(values, how, data.draw(small_ints))
            elif op == "values" and values.dtype.kind in "iuf" and values.size:
                changed = values.astype(np.float64).copy()
                flat = changed.reshape(-1)
                bad = data.draw(st.sampled_from(BAD_NUMBERS))
                if data.draw(st.booleans(), label="all"):
                    flat[:] = bad
                else:
                    flat[data.draw(st.integers(0, flat.size - 1))] = bad
                model.datasets[key] = changed
    return model


def write_and_maybe_truncate(data, model: fx.H5Model, path):
    model.write(path)
    if data.draw(st.integers(0, 9), label="truncate?") == 0:
        raw = path.read_bytes()
        path.write_bytes(raw[: data.draw(st.integers(0, len(raw) - 1))])
    return path


GADGET_FAMILY = [
    "sph/swift_MW_galaxy.hdf5",
    "sph/swift_cosmo_zoom_small.hdf5",
    "voronoi/arepo_auriga_cosmo.hdf5",
    "darkmatter/arepo_dm_L50n32_snap_004.hdf5",
]


@pytest.mark.parametrize("sample", GADGET_FAMILY)
@given(data=st.data())
def test_fuzz_gadget_family_hdf5(sample, data, tmp_path_factory):
    """SWIFT, Gadget and Arepo HDF5: datasets and attributes dropped, mistyped, mis-shaped, NaN/inf/huge."""
    model = mutate_hdf5(data, fx.h5_sample(sample))
    part = data.draw(st.sampled_from([None, "gas", "dm", "stars"]))
    with fx.case_dir(tmp_path_factory) as tmp:
        path = write_and_maybe_truncate(data, model, tmp / "snap.hdf5")
        fx.assert_reads_or_refuses(path, **({"part": part} if part else {}))


@given(data=st.data())
def test_fuzz_pysph_hdf5(data, tmp_path_factory):
    """PySPH: properties of the fluid, boundary and obstacle arrays broken as above."""
    model = mutate_hdf5(data, fx.h5_sample("sph/pysph_dam_break_3d_00891.hdf5"))
    part = data.draw(st.sampled_from([None, "all", "boundary", "obstacle"]))
    with fx.case_dir(tmp_path_factory) as tmp:
        path = write_and_maybe_truncate(data, model, tmp / "dam.hdf5")
        fx.assert_reads_or_refuses(path, **({"part": part} if part else {}))


@given(data=st.data(), named=st.booleans())
def test_fuzz_hdf5_grid_dataset(data, named, tmp_path_factory):
    """A 3-D HDF5 dataset (``file.h5:/name``): its dtype, shape, values and spacing/units attributes broken."""
    block = fx.tooth_block().astype(np.float32)
    model = fx.H5Model({"/": {}, "grid": {}}, {"grid/tooth": block})
    model = mutate_hdf5(data, model)
    with fx.case_dir(tmp_path_factory) as tmp:
        path = write_and_maybe_truncate(data, model, tmp / "volume.h5")
        if data.draw(st.booleans(), label="attributes on the dataset"):
            try:
                with h5py.File(path, "r+") as h5:
                    for key in data.draw(
                        st.lists(st.sampled_from(["spacing", "element_size_um", "units"]), max_size=2)
                    ):
                        h5["grid/tooth"].attrs[key] = data.draw(ATTRIBUTE_VALUES)
            except (OSError, KeyError, TypeError):  # truncated, or the dataset was dropped or replaced
                pass
        fx.assert_reads_or_refuses(f"{path}:/grid/tooth" if named else path)


# ------------------------------------------------------------------------------------------- Gadget-2 binary
@given(data=st.data(), fmt=st.sampled_from([1, 2]))
def test_fuzz_gadget2_binary(data, fmt, tmp_path_factory):
    """Gadget-2 binary, formats 1 and 2: header counts and masses, block sizes, record markers, truncation."""
    header, blocks = fx.gadget_blocks()
    header, blocks = bytearray(header), list(blocks)
    for _ in range(data.draw(st.integers(1, 3), label="breakages")):
        op = data.draw(st.sampled_from(["npart", "massarr", "box", "block_size", "drop_block", "bytes"]))
        if op == "npart":
            i = data.draw(st.integers(0, 5))
            header[4 * i : 4 * i + 4] = struct.pack("<i", data.draw(st.one_of(small_ints, ints)))
        elif op == "massarr":
            i = data.draw(st.integers(0, 5))
            header[24 + 8 * i : 32 + 8 * i] = struct.pack("<d", data.draw(floats))
        elif op == "box":
            header[128:136] = struct.pack("<d", data.draw(floats))
        elif op == "block_size" and blocks:
            i = data.draw(st.integers(0, len(blocks) - 1))
            name, payload = blocks[i]
            cut = data.draw(st.integers(0, 2 * len(payload)))
            blocks[i] = (name, (payload * 2)[:cut])
        elif op == "drop_block" and blocks:
            del blocks[data.draw(st.integers(0, len(blocks) - 1))]
        elif op == "bytes" and blocks:
            i = data.draw(st.integers(0, len(blocks) - 1))
            name, payload = blocks[i]
            values = np.frombuffer(payload[: len(payload) // 4 * 4], np.float32).copy()
            if values.size:
                values[data.draw(st.integers(0, values.size - 1))] = data.draw(st.sampled_from(BAD_NUMBERS))
            blocks[i] = (name, values.tobytes())
    raw = bytearray(fx.gadget_bytes(bytes(header), blocks, fmt))
    if data.draw(st.integers(0, 3), label="corrupt a marker?") == 0:
        at = data.draw(st.integers(0, len(raw) - 4))
        raw[at : at + 4] = struct.pack("<i", data.draw(st.one_of(small_ints, ints)))
    if data.draw(st.integers(0, 3), label="truncate?") == 0:
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    part = data.draw(st.sampled_from([None, "gas", "dm", "stars"]))
    with fx.case_dir(tmp_path_factory) as tmp:
        path = tmp / "snap.dat"
        path.write_bytes(bytes(raw))
        fx.assert_reads_or_refuses(path, **({"part": part} if part else {}))


# ------------------------------------------------------------------------------------------- TIPSY
@pytest.mark.parametrize("sample", ["sph/changa_shocktube.tipsy", "darkmatter/genetic_32cube_z99.tipsy"])
@given(data=st.data())
def test_fuzz_tipsy(sample, data, tmp_path_factory):
    """TIPSY: header counts (consistent or not with the body), ndim, truncation, NaN/inf/huge values."""
    endian, (t,), gas, dark, star = fx.tipsy_sample(sample)
    counts = [len(gas) // fx.TIPSY_GAS, len(dark) // fx.TIPSY_DARK, len(star) // fx.TIPSY_STAR]
    body = bytearray(gas + dark + star)
    nbodies, ndim = None, 3
    for _ in range(data.draw(st.integers(1, 3), label="breakages")):
        op = data.draw(st.sampled_from(["count", "nbodies", "ndim", "time", "value", "truncate", "extend"]))
        if op == "count":
            counts[data.draw(st.integers(0, 2))] = data.draw(st.one_of(small_ints, ints))
        elif op == "nbodies":
            nbodies = data.draw(ints)
        elif op == "ndim":
            ndim = data.draw(st.integers(-1, 4))
        elif op == "time":
            t = data.draw(floats)
        elif op == "value" and len(body) >= 4:
            values = np.frombuffer(bytes(body[: len(body) // 4 * 4]), endian + "f4").copy()
            values[data.draw(st.integers(0, values.size - 1))] = data.draw(st.sampled_from(BAD_NUMBERS))
            body = bytearray(values.tobytes())
        elif op == "truncate":
            body = body[: data.draw(st.integers(0, len(body)))]
        elif op == "extend":
            body += bytes(data.draw(st.integers(1, 100)))
    with fx.case_dir(tmp_path_factory) as tmp:
        path = tmp / "run.tipsy"
        try:
            raw = fx.tipsy_bytes(endian, t, tuple(counts), ndim, bytes(body), nbodies)
        except struct.error:  # a count beyond int32 cannot be written; the sum may wrap
            raw = fx.tipsy_bytes(endian, t, tuple(counts), ndim, bytes(body), 0)
        path.write_bytes(raw)
        fx.assert_reads_or_refuses(path)


# ------------------------------------------------------------------------------------------- Phantom
@given(data=st.data())
def test_fuzz_phantom(data, tmp_path_factory):
    """Phantom dumps: counts, tags, header values and array values broken, records dropped or resized, length
    markers corrupted, the file truncated."""
    records = list(fx.phantom_records())
    for _ in range(data.draw(st.integers(1, 3), label="breakages")):
        i = data.draw(st.integers(0, len(records) - 1), label="record")
        op = data.draw(st.sampled_from(["count", "value", "tag", "drop", "resize"]))
        payload = bytearray(records[i])
        if op == "count" and len(payload) in (4, 8, 40):  # a count, or a block header's length and counts
            at = data.draw(st.integers(0, len(payload) // 4 - 1)) * 4
            payload[at : at + 4] = struct.pack("<i", data.draw(st.one_of(small_ints, ints)))
        elif op == "value" and len(payload) >= 8:
            width = data.draw(st.sampled_from([4, 8]))
            values = np.frombuffer(bytes(payload[: len(payload) // width * width]), f"<f{width}").copy()
            with np.errstate(over="ignore"):
                values[data.draw(st.integers(0, values.size - 1))] = data.draw(st.sampled_from(BAD_NUMBERS))
            payload[: values.nbytes] = values.tobytes()
        elif op == "tag" and len(payload) == 16:
            payload[:] = data.draw(short_text).encode().ljust(16)[:16]
        elif op == "drop":
            del records[i]
            continue
        elif op == "resize":
            payload = (payload * 2)[: data.draw(st.integers(0, 2 * len(payload)))]
        records[i] = bytes(payload)
    raw = bytearray(fx.phantom_bytes(records))
    if data.draw(st.integers(0, 3), label="corrupt a marker?") == 0:
        at = data.draw(st.integers(0, len(raw) - 4))
        raw[at : at + 4] = struct.pack("<i", data.draw(st.one_of(small_ints, ints)))
    if data.draw(st.integers(0, 3), label="truncate?") == 0:
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    part = data.draw(st.sampled_from([None, "gas", "dust", "sinks", "all"]))
    with fx.case_dir(tmp_path_factory) as tmp:
        path = tmp / "dump_00000"
        path.write_bytes(bytes(raw))
        fx.assert_reads_or_refuses(path, **({"part": part} if part else {}))


# ------------------------------------------------------------------------------------------- raw + sidecar
SIDECAR_KEYS = ["name", "type", "size", "spacing", "origin", "units", "category", "endianness", "field"]
plausible = {
    "type": st.sampled_from(["uint8", "int16", "float32", "float64", "uint64", "", "UINT8", "complex64"]),
    "size": st.lists(st.integers(-2, 2**33), min_size=0, max_size=4),
    "spacing": st.one_of(floats, st.lists(floats, max_size=4)),
    "origin": st.one_of(floats, st.lists(floats, max_size=4)),
}


@given(data=st.data(), named=st.booleans())
def test_fuzz_raw_with_sidecar(data, named, tmp_path_factory):
    """Open SciVis raw: every sidecar key given a random JSON value, the file's size changed, conforming
    names or not."""
    block = fx.tooth_block()
    sidecar = {"name": "Tooth", "type": "uint8", "size": list(block.shape), "spacing": [1.0, 1.0, 1.0]}
    for key in data.draw(st.lists(st.sampled_from(SIDECAR_KEYS), max_size=4, unique=True)):
        sidecar[key] = data.draw(st.one_of(plausible.get(key, json_values), json_values))
    if data.draw(st.integers(0, 9)) == 0:
        sidecar = data.draw(json_values)  # not an object at all
    raw = block.transpose(2, 1, 0).tobytes()
    raw = raw[: data.draw(st.integers(0, len(raw)))] if data.draw(st.booleans()) else raw
    with fx.case_dir(tmp_path_factory) as tmp:
        path = tmp / ("tooth_8x8x8_uint8.raw" if named else "tooth.raw")
        path.write_bytes(raw)
        (tmp / "tooth.json").write_text(json.dumps(sidecar))
        fx.assert_reads_or_refuses(path)


# ------------------------------------------------------------------------------------------- .npy
DESCRS = ["|u1", "<f4", ">f8", "<i2", "|b1", "<c8", "|S3", "|O", "<U2", "foo", "<f16", "V4", "<M8[s]", "<m8"]
shapes = st.lists(st.integers(-2, 2**40), max_size=4).map(tuple)


@given(data=st.data())
def test_fuzz_npy(data, tmp_path_factory):
    """.npy: random dtype, shape and order in the header, random header text, version, magic, truncation."""
    block = fx.tooth_block()
    payload = block.tobytes()
    choice = data.draw(st.sampled_from(["header", "text", "version", "magic", "truncate", "sidecar"]))
    descr = data.draw(st.one_of(st.sampled_from(DESCRS), st.just([("a", "<f4")]), short_text))
    shape = data.draw(st.one_of(st.just(block.shape), shapes))
    order = data.draw(st.one_of(st.booleans(), json_values))
    header = f"{{'descr': {descr!r}, 'fortran_order': {order!r}, 'shape': {shape!r}, }}"
    if choice == "text":
        header = data.draw(st.text(max_size=60))
    elif choice != "header":
        header = f"{{'descr': '|u1', 'fortran_order': False, 'shape': {block.shape!r}, }}"
    text = header.encode("latin-1", "replace")
    text += b" " * (-(len(text) + 11) % 64) + b"\n"
    version = bytes([data.draw(st.integers(0, 255)), 0]) if choice == "version" else b"\x01\x00"
    raw = b"\x93NUMPY" + version + struct.pack("<H", len(text) % 65536) + text + payload
    if choice == "magic":
        at = data.draw(st.integers(0, 9))
        raw = raw[:at] + bytes([data.draw(st.integers(0, 255))]) + raw[at + 1 :]
    if choice == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    with fx.case_dir(tmp_path_factory) as tmp:
        path = tmp / "tooth.npy"
        path.write_bytes(raw)
        if choice == "sidecar":
            sidecar = {
                k: data.draw(json_values) for k in data.draw(st.lists(st.sampled_from(SIDECAR_KEYS), max_size=4))
            }
            (tmp / "tooth.json").write_text(json.dumps(sidecar))
        fx.assert_reads_or_refuses(path)


# ------------------------------------------------------------------------------------------- NRRD
NRRD_TYPES = ["uchar", "short", "unsigned short", "int", "float", "double", "int64", "block", "char", "bogus"]
NRRD_ENCODINGS = ["raw", "gzip", "gz", "ascii", "text", "hex", "bzip2", "bogus"]
numbers_text = st.lists(st.one_of(small_ints.map(str), floats.map(repr), short_text), max_size=4).map(" ".join)


def nrrd_fields(data, sizes: str, type_name: str, encoding: str) -> dict:
    fields = {
        "type": type_name,
        "dimension": "3",
        "sizes": sizes,
        "encoding": encoding,
        "endian": "little",
        "spacings": "1 1 1",
    }
    # a third of the headers keep every field, so the data paths after a good header are fuzzed too
    changed = data.draw(st.sampled_from([0, 0, 1, 1, 2, 3]), label="fields changed")
    keys = [*fields, "space directions", "space origin", "space", "byte skip", "line skip", "kinds"]
    for key in data.draw(st.lists(st.sampled_from(keys), min_size=changed, max_size=changed, unique=True)):
        fields[key] = data.draw(
            st.one_of(
                numbers_text,
                short_text,
                st.sampled_from(NRRD_TYPES + NRRD_ENCODINGS + ["(1,0,0) (0,1,0) (0,0,1)", "none (1,0) (0,1)", "-1"]),
            )
        )
    return fields


def nrrd_header(fields: dict) -> bytes:
    return ("NRRD0004\n" + "".join(f"{k}: {v}\n" for k, v in fields.items())).encode("latin-1", "replace")


@given(data=st.data())
def test_fuzz_nrrd_attached(data, tmp_path_factory):
    """NRRD with the data after the header: random header fields, encodings, truncated data."""
    block = fx.tooth_block()
    encoding = data.draw(st.sampled_from(["raw", "gzip"]))
    payload = block.transpose(2, 1, 0).tobytes()
    payload = fx.gz(payload) if encoding == "gzip" else payload
    fields = nrrd_fields(data, "8 8 8", "uchar", encoding)
    if data.draw(st.integers(0, 3), label="truncate?") == 0:
        payload = payload[: data.draw(st.integers(0, len(payload)))]
    with fx.case_dir(tmp_path_factory) as tmp:
        path = tmp / "tooth.nrrd"
        path.write_bytes(nrrd_header(fields) + b"\n" + payload)
        fx.assert_reads_or_refuses(path)


PATTERNS = [
    "slice.%d",
    "slice.%03d",
    "slice.%s",
    "slice.%d%d",
    "slice.%",
    "slice.%c",
    "slice.%x",
    "slice.%%d",
    "slice.1",
]


@given(data=st.data())
def test_fuzz_nrrd_detached(data, tmp_path_factory):
    """Detached NRRD headers: slice-file patterns (``%d``, ``%03d``, lists of bounds), missing and 0-byte
    slices, a 0-byte header, random fields."""
    slices = fx.headsq_slices()
    fields = nrrd_fields(data, f"64 64 {len(slices)}", "short", "raw")
    pattern = data.draw(st.one_of(st.just("slice.%d"), st.sampled_from(PATTERNS), short_text))
    bounds = data.draw(
        st.one_of(
            st.just(f"1 {len(slices)} 1"),
            st.sampled_from([f"{len(slices)} 1 -1", "1 2 1", "0 3 1", "1 4 2"]),
            st.lists(st.one_of(st.integers(-5, 10**12).map(str), short_text), max_size=4).map(" ".join),
        )
    )
    fields["data file"] = f"{pattern} {bounds}".strip()
    with fx.case_dir(tmp_path_factory) as tmp:
        for i, raw in enumerate(slices, start=1):
            for name in (f"slice.{i}", f"slice.{i:03d}"):
                (tmp / name).write_bytes(raw)
        for _ in range(data.draw(st.sampled_from([0, 0, 0, 1, 2]), label="damaged slices")):
            victim = tmp / f"slice.{data.draw(st.integers(1, len(slices)))}"
            if data.draw(st.booleans()):
                victim.unlink(missing_ok=True)
            else:
                victim.write_bytes(b"")
        header = b"" if data.draw(st.integers(0, 9)) == 0 else nrrd_header(fields)
        path = tmp / "head.nhdr"
        path.write_bytes(header)
        fx.assert_reads_or_refuses(path)


# ------------------------------------------------------------------------------------------- NIfTI
#: (offset, struct format) of the NIfTI-1 header fields the fuzzer changes.
NIFTI_FIELDS = {
    "sizeof_hdr": (0, "<i"),
    "dim": (40, "<8h"),
    "datatype": (70, "<h"),
    "bitpix": (72, "<h"),
    "pixdim": (76, "<8f"),
    "vox_offset": (108, "<f"),
    "scl_slope": (112, "<f"),
    "scl_inter": (116, "<f"),
    "qform_code": (252, "<h"),
    "sform_code": (254, "<h"),
    "quatern": (256, "<6f"),
    "srow": (280, "<12f"),
}
f32 = st.one_of(st.sampled_from([np.nan, np.inf, -1.0, 0.0, 1e30, 3e38]), st.floats(width=32))
i16 = st.integers(-(2**15), 2**15 - 1)


@given(data=st.data(), compressed=st.booleans())
def test_fuzz_nifti(data, compressed, tmp_path_factory):
    """NIfTI-1: header fields (dims, datatype, pixdim, offsets, scaling, orientation, magic), truncation,
    gzip or not."""
    raw = bytearray(fx.nifti_bytes())
    for _ in range(data.draw(st.integers(1, 3), label="breakages")):
        name = data.draw(st.sampled_from([*NIFTI_FIELDS, "magic", "truncate"]))
        if name == "magic":
            raw[344:348] = data.draw(st.binary(min_size=4, max_size=4))
        elif name == "truncate":
            raw = raw[: data.draw(st.integers(0, len(raw)))]
        elif len(raw) >= 348:
            offset, fmt = NIFTI_FIELDS[name]
            count = struct.calcsize(fmt) // struct.calcsize(fmt[-1])
            kind = i16 if fmt[-1] == "h" else (ints if fmt[-1] == "i" else f32)
            values = data.draw(st.lists(kind, min_size=count, max_size=count))
            raw[offset : offset + struct.calcsize(fmt)] = struct.pack(fmt, *values)
    with fx.case_dir(tmp_path_factory) as tmp:
        path = tmp / ("brain.nii.gz" if compressed else "brain.nii")
        path.write_bytes(fx.gz(bytes(raw)) if compressed else bytes(raw))
        fx.assert_reads_or_refuses(path)


@pytest.fixture(scope="module")
def swift_cells(tmp_path_factory):
    """A small SWIFT-like snapshot with top-level cell metadata (``Cells/``), as a model to break."""
    from ..io._snapshots import write_snapshot

    path = tmp_path_factory.mktemp("cells") / "cells.hdf5"
    write_snapshot(path, 3000, swift=True, cells=True)
    return fx.H5Model.of(path, rows=3000)


REGIONS = st.one_of(
    st.just([0.3, 0.3, 0.3, 0.55, 0.55, 0.55]),
    st.just([-0.1, 0.3, 0.3, 0.15, 0.55, 0.55]),
    st.lists(floats, min_size=6, max_size=6),
    st.lists(st.floats(-2, 3), min_size=0, max_size=7),
)


@given(data=st.data())
def test_fuzz_region_reads(swift_cells, data, tmp_path_factory):
    """Region reads of a SWIFT file whose particles and cell metadata (counts, offsets, centres, bounds) are
    broken as above, with regions valid and not: a field or one line."""
    model = mutate_hdf5(data, swift_cells)
    with fx.case_dir(tmp_path_factory) as tmp:
        path = write_and_maybe_truncate(data, model, tmp / "cells.hdf5")
        fx.assert_reads_or_refuses(path, region=data.draw(REGIONS, label="region"))

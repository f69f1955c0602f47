"""Small inputs built from the real sample files of ../shared/data, and the property every reader must keep.

Each builder reads a real file once (cached) and keeps a few dozen of its particles or a small block of its
voxels, so one fuzz case writes kilobytes and reads in milliseconds; the fuzzers then break these inputs.
"""

from __future__ import annotations

import contextlib
import functools
import gzip
import shutil
import signal
import struct
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
from hypothesis import event, target

import fieldscope.io as fio
from fieldscope.errors import FieldscopeError

from ..conftest import data_file

#: Rows kept per dataset of an HDF5 sample (above the 2 × 48 neighbours below which supports stand as read).
ROWS = 120
#: Seconds a single case may take before it counts as a hang.
HANG_SECONDS = 20


@contextlib.contextmanager
def case_dir(factory):
    """A fresh folder for one case, removed afterwards (2,000 cases must not fill the disk)."""
    path = Path(tempfile.mkdtemp(dir=factory.getbasetemp()))
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


class Hang(Exception):
    """A case ran past :data:`HANG_SECONDS`."""


@contextlib.contextmanager
def time_bound(seconds: float = HANG_SECONDS):
    def expired(signum, frame):
        raise Hang(f"case ran past {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def assert_reads_or_refuses(path, **options) -> list:
    """``fieldscope.io.load`` and ``describe`` of ``path``: a valid field / summary, or a one-line
    FieldscopeError. Returns what loaded (for tests that check more)."""
    loaded = []
    start = time.perf_counter()
    with time_bound():
        for read in (fio.load, fio.describe):
            try:
                result = read(path, **options) if read is fio.load else read(path)
            except FieldscopeError as e:
                message = str(e)
                assert message and "\n" not in message and "\r" not in message, repr(message)
                event(f"{read.__name__}: {type(e).__name__}")
                continue
            event(f"{read.__name__}: read")
            if read is fio.load:
                assert np.all(np.isfinite(result.bounds)), result.bounds
                assert np.all(result.bounds[1] >= result.bounds[0]), result.bounds
            else:
                assert isinstance(result, dict)
            loaded.append(result)
    # the statistics report the slowest case, and the search leans towards slow inputs (hangs)
    target(time.perf_counter() - start, label="seconds per case")
    return loaded


# ------------------------------------------------------------------------------------------- HDF5 models
class H5Model:
    """An HDF5 file as data: attributes by group path, datasets by path (first :data:`ROWS` rows)."""

    def __init__(self, attrs: dict, datasets: dict):
        self.attrs = attrs
        self.datasets = datasets

    @classmethod
    def of(cls, path: Path, rows: int = ROWS) -> H5Model:
        attrs, datasets = {"/": {}}, {}
        with h5py.File(path, "r") as h5:
            attrs["/"] = dict(h5.attrs)

            def visit(name, obj):
                if isinstance(obj, h5py.Dataset):
                    datasets[name] = obj[:rows] if obj.ndim else obj[()]
                else:
                    attrs[name] = dict(obj.attrs)

            h5.visititems(visit)
        return cls(attrs, datasets)

    def copy(self) -> H5Model:
        return H5Model({g: dict(a) for g, a in self.attrs.items()}, dict(self.datasets))

    def write(self, path: Path) -> Path:
        with h5py.File(path, "w") as h5:
            for group, attrs in self.attrs.items():
                g = h5.require_group(group) if group != "/" else h5
                for k, v in attrs.items():
                    g.attrs[k] = v
            for name, values in self.datasets.items():
                h5.create_dataset(name, data=values)
        return path


@functools.cache
def h5_sample(relative: str) -> H5Model:
    return H5Model.of(data_file(relative))


# ------------------------------------------------------------------------------------------- Gadget-2 binary
#: Particles kept per type of the Gadget-2 sample (gas, dm, stars; the file has no types 2, 3, 5).
GADGET_KEEP = (64, 64, 0, 0, 16, 0)


def _fortran(payload: bytes) -> bytes:
    size = struct.pack("<i", len(payload))
    return size + payload + size


def _records(raw: bytes) -> list[bytes]:
    out, off = [], 0
    while off < len(raw):
        size = struct.unpack("<i", raw[off : off + 4])[0]
        out.append(raw[off + 4 : off + 4 + size])
        off += size + 8
    return out


@functools.cache
def gadget_blocks() -> tuple[bytes, list[tuple[str, bytes]]]:
    """The header and the (name, payload) blocks of a small Gadget-2 snapshot cut from the real one."""
    recs = _records(data_file("sph/gadget2_cosmo_z00.dat").read_bytes())
    header = bytearray(recs[0])
    npart = np.array(struct.unpack("<6i", header[:24]))
    keep = np.minimum(npart, GADGET_KEEP)
    header[:24] = struct.pack("<6i", *keep)
    header[96:120] = struct.pack("<6i", *keep)  # npartTotal

    def per_type(payload: bytes, counts, width: int) -> bytes:
        rows = np.frombuffer(payload, np.uint8).reshape(-1, width)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        return b"".join(rows[s : s + k].tobytes() for s, k in zip(starts, keep * (counts > 0), strict=True))

    gas_only = np.array([npart[0], 0, 0, 0, 0, 0])
    blocks = [
        ("POS ", per_type(recs[1], npart, 12)),
        ("VEL ", per_type(recs[2], npart, 12)),
        ("ID  ", per_type(recs[3], npart, 4)),
    ]
    blocks += [
        (name, per_type(rec, gas_only, 4))
        for name, rec in zip(("U   ", "RHO ", "HSML", "SFR "), recs[4:8], strict=True)
    ]
    return bytes(header), blocks


def gadget_bytes(header: bytes, blocks: list[tuple[str, bytes]], fmt: int) -> bytes:
    """A Gadget-2 file of format 1 (unnamed records) or 2 (a label record before each block)."""
    out = bytearray()
    for name, payload in [("HEAD", header), *blocks]:
        if fmt == 2:
            out += _fortran(name.encode("ascii")[:4].ljust(4) + struct.pack("<i", len(payload) + 8))
        out += _fortran(payload)
    return bytes(out)


# ------------------------------------------------------------------------------------------- TIPSY
TIPSY_GAS, TIPSY_DARK, TIPSY_STAR = 48, 36, 44


@functools.cache
def tipsy_sample(relative: str, keep: int = 80) -> tuple[str, tuple, bytes, bytes, bytes]:
    """(endian, header fields, gas, dark, star record bytes) of a small TIPSY file cut from a real one."""
    raw = data_file(relative).read_bytes()
    for endian in (">", "<"):
        t, nbodies, ndim, nsph, ndark, nstar = struct.unpack(endian + "diiiii", raw[:28])
        if ndim == 3 and nbodies == nsph + ndark + nstar:
            break
    body = raw[32:]
    gas = body[: min(nsph, keep) * TIPSY_GAS]
    dark = body[nsph * TIPSY_GAS :][: min(ndark, keep) * TIPSY_DARK]
    star = body[nsph * TIPSY_GAS + ndark * TIPSY_DARK :][: min(nstar, keep) * TIPSY_STAR]
    return endian, (t,), gas, dark, star


def tipsy_bytes(endian: str, t: float, counts: tuple[int, int, int], ndim: int, body: bytes, nbodies=None) -> bytes:
    nsph, ndark, nstar = counts
    total = nsph + ndark + nstar if nbodies is None else nbodies
    return struct.pack(endian + "diiiiii", t, total, ndim, nsph, ndark, nstar, 0) + body


# ------------------------------------------------------------------------------------------- Phantom
#: Arrays of the real Phantom dump's block 1 and their dtypes (x, y, z, v in the default real*8; h and the
#: rest in real*4; iorig int*8).
PHANTOM_ARRAYS = {**dict.fromkeys(("x", "y", "z", "vx", "vy", "vz"), "<f8"), "iorig": "<i8"}
PHANTOM_ARRAYS |= dict.fromkeys(("h", "alpha", "divv", "curlvx", "curlvy", "curlvz", "dt"), "<f4")


@functools.cache
def phantom_records(keep: int = ROWS) -> tuple[bytes, ...]:
    """The records of a small Phantom dump made of the real one's first ``keep`` particles, some of them
    turned to dust (an ``itype`` array), with two sinks: every part of the format the reader parses."""
    from ..io import _phantom as ph

    raw = data_file("sph/phantom_hydro32_00020").read_bytes()
    arrays = {tag: ph.array_after_tag(raw, tag, dtype)[:keep] for tag, dtype in PHANTOM_ARRAYS.items()}
    arrays["itype"] = np.where(np.arange(keep) % 4 == 0, 7, 1).astype(np.int8)
    sinks = {tag: np.array(v) for tag, v in (("x", [0.2, 0.8]), ("y", [0.5, 0.5]), ("z", [0.5, 0.5]),
                                             ("m", [0.1, 0.2]), ("h", [0.05, 0.02]))}  # fmt: skip
    dump = ph.dump_bytes(arrays, sinks, massoftype=(2**-15,) * 8, header={0: {"ndustlarge": [1]}})
    return tuple(ph.records(dump))


def phantom_bytes(records: list[bytes]) -> bytes:
    return b"".join(_fortran(r) for r in records)


# ------------------------------------------------------------------------------------------- grids
@functools.cache
def tooth_block(n: int = 8) -> np.ndarray:
    """An n³ block of the real tooth CT, indexed [x, y, z]."""
    path = data_file("grid/tooth_103x94x161_uint8.raw")
    volume = np.fromfile(path, dtype=np.uint8).reshape(161, 94, 103).transpose(2, 1, 0)
    return np.ascontiguousarray(volume[40 : 40 + n, 40 : 40 + n, 60 : 60 + n])


@functools.cache
def headsq_slices(count: int = 4) -> list[bytes]:
    """The first ``count`` slice files of the real detached-header CT head (64 × 64 int16 each)."""
    folder = data_file("grid/headsq/quarter.nhdr").parent
    return [(folder / f"quarter.{i}").read_bytes() for i in range(1, count + 1)]


@functools.cache
def nifti_bytes(n: int = 10) -> bytes:
    """An uncompressed NIfTI-1 file of an n³ block of the real Colin27 MRI."""
    import nibabel

    img = nibabel.load(str(data_file("grid/colin27_t1_ch2.nii.gz")))
    block = np.asanyarray(img.dataobj[80 : 80 + n, 100 : 100 + n, 80 : 80 + n])
    small = nibabel.Nifti1Image(block, img.affine, img.header)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "small.nii"
        nibabel.save(small, str(path))
        return path.read_bytes()


def gz(data: bytes) -> bytes:
    return gzip.compress(data, mtime=0)

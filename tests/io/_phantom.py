"""Phantom native dumps written by the tests: a small Fortran-record writer of the tagged format, and a reader of
a dump's records independent of fieldscope's.

The layout is the one ``docs/dumpfile.rst`` of Phantom describes and the real ``phantom_hydro32_00020``
shows: check values, file id, the header (a count, tags and values per data type), the number of array
blocks, then per MPI domain a header per array length and the arrays (a tag record and a data record each,
in the order of the data types).
"""

from __future__ import annotations

import struct

import numpy as np

#: Data types in the file's order; "int" and "real" are the default kinds.
TYPES = ("int", "int*1", "int*2", "int*4", "int*8", "real", "real*4", "real*8")


def fortran(payload: bytes, endian: str = "<") -> bytes:
    """One Fortran unformatted record: the payload between two length markers."""
    marker = struct.pack(endian + "i", len(payload))
    return marker + payload + marker


def type_of(values: np.ndarray, real: str, int_size: int) -> int:
    """Where an array of this dtype goes among :data:`TYPES` (as Phantom writes: x, y, z in the default real,
    h in real*4; itype in int*1)."""
    kind, size = values.dtype.kind, values.dtype.itemsize
    if kind == "f":
        return 5 if size == np.dtype(real).itemsize else (6 if size == 4 else 7)
    if size == int_size:
        return 0
    return {1: 1, 2: 2, 4: 3, 8: 4}[size]


def _tags(tags) -> bytes:
    return b"".join(t.encode().ljust(16) for t in tags)


def dump_bytes(
    gas: dict,
    sinks: dict | None = None,
    *,
    mhd: dict | None = None,
    domains: list | None = None,
    header: dict | None = None,
    massoftype=(1e-3,),
    hfact: float = 1.2,
    time: float = 0.1,
    units=(1.496e13, 1.989e33, 5.0226e6, 1.0),
    endian: str = "<",
    real: str = "f8",
    int_size: int = 4,
    fileid: str = "FT:Phantom:2024.0.0:test (hydro): 01/01/2024 00:00:00.0",
) -> bytes:
    """A Phantom dump of the SPH particle arrays ``gas`` (tag -> array) and ``sinks`` (tag -> array, block 2).

    ``mhd`` adds block 4 (4 array lengths per domain, as Phantom's MHD dumps); ``domains`` lists more MPI
    domains' ``gas`` arrays after the first. ``header`` adds or replaces entries, as ``{type index: {tag:
    values}}``. ``real`` and ``int_size`` are the default kinds (``"f4"``: a single-precision build).
    """
    e = endian
    ints, reals = f"{e}i{int_size}", f"{e}{real}"
    check = (
        np.array([60769], ints).tobytes()
        + np.array([60878.0], reals).tobytes()
        + np.array([60878, 1, 690706], ints).tobytes()
    )
    parts = [gas, *(domains or [])]
    npart = sum(len(next(iter(p.values()))) for p in parts)
    nsink = 0 if not sinks else len(next(iter(sinks.values())))
    ntypes = max(8, len(massoftype))
    table = list(massoftype) + [0.0] * (ntypes - len(massoftype))
    entries = {
        0: {
            "nparttot": [npart],
            "ntypes": [ntypes],
            "npartoftype": [0] * ntypes,
            "nblocks": [len(parts)],
            "nptmass": [nsink],
            "ndustlarge": [0],
            "ndustsmall": [0],
            "idust": [7],
        },
        4: {"nparttot": [npart], "ntypes": [ntypes]},
        5: {
            "time": [time],
            "hfact": [hfact],
            "massoftype": table,
            "xmin": [0.0],
            "xmax": [1.0],
            "ymin": [0.0],
            "ymax": [1.0],
            "zmin": [0.0],
            "zmax": [1.0],
        },
        7: dict(zip(("udist", "umass", "utime", "umagfd"), ([u] for u in units), strict=True)),
    }
    for k, extra in (header or {}).items():
        entries.setdefault(k, {}).update(extra)
    out = [fortran(check, e), fortran(fileid.encode().ljust(100), e)]
    for k in range(len(TYPES)):
        tags, values = [], []
        for tag, vals in entries.get(k, {}).items():
            tags += [tag] * len(vals)
            values += list(vals)
        out.append(fortran(np.array([len(tags)], f"{e}i4").tobytes(), e))
        if tags:
            dtype = {0: ints, 5: reals}.get(k, f"{e}{'i' if k < 5 else 'f'}{[0, 1, 2, 4, 8, 0, 4, 8][k]}")
            out += [fortran(_tags(tags), e), fortran(np.array(values, dtype).tobytes(), e)]
    lengths = 4 if mhd is not None else 2
    out.append(fortran(np.array([lengths * len(parts)], ints).tobytes(), e))
    for d, arrays in enumerate(parts):
        blocks = [arrays, (sinks or {}) if d == 0 else {}, {}, (mhd or {}) if d == 0 else {}][:lengths]
        ordered = []
        for block in blocks:
            by_type = [[] for _ in TYPES]
            for tag, values in block.items():
                by_type[type_of(np.asarray(values), real, int_size)].append((tag, np.asarray(values)))
            n = len(next(iter(block.values()))) if block else 0
            nums = np.array([len(t) for t in by_type], ints)
            out.append(fortran(np.array([n], f"{e}i8").tobytes() + nums.tobytes(), e))
            ordered.append(by_type)
        for by_type in ordered:
            for arrays_of_type in by_type:
                for tag, values in arrays_of_type:
                    out += [fortran(_tags([tag]), e), fortran(values.astype(values.dtype.newbyteorder(e)).tobytes(), e)]
    return b"".join(out)


def lattice(n: int = 12, seed: int = 0, jitter: float = 0.2) -> np.ndarray:
    """``n³`` positions on a jittered lattice in the unit box (float64)."""
    rng = np.random.default_rng(seed)
    g = (np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5) / n
    return np.mod(g + jitter / n * (rng.random(g.shape) - 0.5), 1.0)


def gas_arrays(positions: np.ndarray, h: float, **extra) -> dict:
    """Block-1 arrays of particles at ``positions`` with one smoothing length (h as real*4, as Phantom)."""
    n = len(positions)
    rng = np.random.default_rng(1)
    arrays = {"x": positions[:, 0], "y": positions[:, 1], "z": positions[:, 2]}
    arrays.update(vx=rng.standard_normal(n), vy=rng.standard_normal(n), vz=rng.standard_normal(n))
    arrays["h"] = np.full(n, h, np.float32)
    arrays.update(extra)
    return arrays


def records(raw: bytes, endian: str = "<") -> list[bytes]:
    """Every record's payload, in order."""
    out, at = [], 0
    while at < len(raw):
        (n,) = struct.unpack(endian + "i", raw[at : at + 4])
        out.append(raw[at + 4 : at + 4 + n])
        at += n + 8
    return out


def array_after_tag(raw: bytes, tag: str, dtype: str) -> np.ndarray:
    """The first array whose tag record is ``tag``, read by walking the records (not by fieldscope)."""
    recs = records(raw)
    want = tag.encode().ljust(16)
    i = next(k for k, r in enumerate(recs) if r == want)
    return np.frombuffer(recs[i + 1], dtype)

"""Phantom native binary dumps (Price et al. 2018, PASA 35, e031): the tagged format Phantom shares with sphNG.

A dump is a Fortran unformatted sequential file: every record is framed by its length in bytes, a 4-byte
integer before and after it, in the byte order of the machine that wrote it. The records, in order:

1. the check values i1, r1, i2, iversion, i3 = 60769, 60878.0, 60878, 1, 690706 in the default integer and
   real kinds: the record's length gives the kinds (4 or 8 bytes each), the values the byte order;
2. the 100-character file id, ``FT:Phantom:<version>: (<physics>): <date>`` (``ST`` for small dumps), by
   which the file is recognised;
3. the global header: for each of the eight data types (default int, int*1, int*2, int*4, int*8, default
   real, real*4, real*8) a count, then, when it is not zero, a record of 16-character tags and one of values
   (a tag repeats for the per-type entries, ``npartoftype`` and ``massoftype`` once per particle type);
4. the number of array blocks, nblocks (MPI domains, the header's ``nblocks``) × array lengths; per domain
   one record per array length (the length, an int*8, and the number of arrays of each type), followed by
   the arrays of each length, a 16-character tag record and a data record per array, types in the order above.

Array length 1 holds the SPH particles, 2 the sink particles (``xyzmh_ptmass``: x, y, z, m, h = accretion
radius, hsoft, ...; ``vxyz_ptmass``: vx, vy, vz), 4 the SPH particles' MHD arrays.

Phantom's conventions, which the reader applies:

* particle types (``itype``, written when a dump holds more than gas; without it every particle is gas):
  1 gas, 2 empty, 3 boundary, 4 star, 5 dark matter, 6 bulge, and ``idust`` (a header entry, 7) to
  ``idust + ndustlarge − 1`` the large dust grains of two-fluid dust; each type's mass is ``massoftype``;
* the density is not stored: h is set from it, ρ = m (hfact / h)³ (Price & Monaghan 2007), so the reader
  derives it exactly so;
* the kernel's support is radkern × h, 2h for the default M4 cubic spline
  (:data:`fieldscope.sph.kernels.PHANTOM_RADKERN`);
* h ≤ 0 marks a particle accreted onto a sink (h < 0) or dead (h = 0): such particles are left out, as
  Phantom and Splash skip them;
* values are in code units: lengths in udist cm, masses in umass g, times in utime s (the header's real*8).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError, InvalidParameterError
from ..fields.aliases import canonical
from ..fields.sph import SphField
from ..sph.kernels import check_kernel, phantom_support

#: The eight data types in the file's order: name, numpy kind, size in bytes (0: the default kind's size,
#: which the check record gives).
TYPES = (
    ("int", "i", 0),
    ("int*1", "i", 1),
    ("int*2", "i", 2),
    ("int*4", "i", 4),
    ("int*8", "i", 8),
    ("real", "f", 0),
    ("real*4", "f", 4),
    ("real*8", "f", 8),
)
#: i1, i2 and i3 of the check record (r1 = i2 in the default real kind).
CHECKS = (60769, 60878, 690706)
#: Length of the check record (four default integers and one default real) -> (integer, real) sizes.
CHECK_LENGTHS = {4 * i + r: (i, r) for i in (4, 8) for r in (4, 8)}
TAG = 16
#: Most header entries of one type, arrays of one type in a block, and array lengths per domain a dump
#: may declare: far above what Phantom writes (about 40 header reals, 20 arrays, 4 lengths), so a
#: corrupt count is refused before anything is read for it.
MAX_ENTRIES = 4096
MAX_LENGTHS = 16
#: Most MPI domains (the header's ``nblocks``) accepted.
MAX_DOMAINS = 1 << 20
#: Phantom's particle types by the names of ``part`` (dust is ``idust`` .. ``idust + ndustlarge − 1``).
PART_TYPES = {"gas": (1,), "boundary": (3,), "stars": (4,), "dm": (5,), "bulge": (6,)}
#: Parts ``part`` may name besides :data:`PART_TYPES`: dust, the sink particles, and every SPH particle with
#: its type as phase id.
OTHER_PARTS = ("dust", "sinks", "all")
#: Tags that are the particles' positions, smoothing lengths, types and masses (not attributes).
_CORE = {"x", "y", "z", "h", "itype", "m"}
#: Sinks listed by :meth:`~fieldscope.fields.SphField.describe` (``fieldscope info``); a dump may have thousands.
MAX_LISTED_SINKS = 16


def is_phantom(path: Path) -> bool:
    """Whether ``path`` is a Phantom dump: a first record of check-value size, in either byte order, then
    a file id ``FT:Phantom`` (``ST:Phantom`` for small dumps)."""
    with open(path, "rb") as f:
        raw = f.read(256)
    for endian in "<>":
        if len(raw) >= 4:
            (n,) = struct.unpack(endian + "i", raw[:4])
            if n in CHECK_LENGTHS:
                fileid = raw[n + 12 : n + 22]
                return fileid[:1] in (b"F", b"S") and fileid[1:] == b"T:Phantom"
    return False


class _Records:
    """The Fortran records of an open dump, one after another; a record that runs past the end of the file or
    whose two length markers disagree is refused, naming what was being read."""

    def __init__(self, path: Path, f, endian: str):
        self.path, self.f, self.endian = path, f, endian
        self.size = path.stat().st_size
        self.offset = 0

    def next(self, what: str) -> tuple[int, int]:
        """(offset, length in bytes) of the next record's data; the walk moves past it without reading it."""
        at = self.offset
        if at + 4 > self.size:
            raise DataError(f"{self.path}: file ends at byte {self.size} before {what} (truncated)")
        self.f.seek(at)
        (n,) = struct.unpack(self.endian + "i", self.f.read(4))
        end = at + 4 + n
        if n < 0 or end + 4 > self.size:
            raise DataError(
                f"{self.path}: {what} at byte {at} is cut off: the record needs {n + 8} bytes, "
                f"{self.size - at} are left (truncated)"
            )
        self.f.seek(end)
        if struct.unpack(self.endian + "i", self.f.read(4))[0] != n:
            raise DataError(f"{self.path}: {what} at byte {at}: the record's length markers disagree (corrupt)")
        self.offset = end + 4
        return at + 4, n

    def read(self, what: str, length: int | None = None) -> bytes:
        """The next record's bytes, which must number ``length`` when given."""
        start, n = self.next(what)
        if length is not None and n != length:
            raise DataError(f"{self.path}: {what} at byte {start - 4} is {n} bytes, expected {length} (corrupt)")
        self.f.seek(start)
        return self.f.read(n)

    def count(self, what: str, limit: int) -> int:
        """The next record as one integer of 4 or 8 bytes, in 0 .. ``limit``."""
        raw = self.read(what)
        if len(raw) not in (4, 8):
            raise DataError(f"{self.path}: {what} is a record of {len(raw)} bytes, not one integer (corrupt)")
        value = int(np.frombuffer(raw, f"{self.endian}i{len(raw)}")[0])
        if not 0 <= value <= limit:
            raise DataError(f"{self.path}: {what} is {value}, not a count of 0 to {limit} (corrupt)")
        return value


@dataclass
class Dump:
    """Where everything lies in a Phantom dump: its header, read, and its arrays, located but not read.

    Attributes
    ----------
    path : pathlib.Path
        The file.
    endian : str
        ``"<"`` or ``">"``.
    real_size : int
        Bytes of the default real (8 for full dumps of a double-precision build).
    fileid : str
        The file id, e.g. ``FT:Phantom:2022.0.1: (hydro): 12/05/2022 06:22:02.5``.
    header : dict of str to list
        Header entries by tag, each a list of values in the file's order (``massoftype`` has one per particle
        type); a tag in several types (``nparttot`` as int and int*8) keeps its last, widest, values.
    arrays : list of dict of str to list of (int, numpy.dtype, int)
        Per array length (index 0 = block 1, the SPH particles): each array's pieces, one per MPI domain, as
        (byte offset, dtype, count).
    lengths : list of int
        Elements of each array length, summed over domains.
    """

    path: Path
    endian: str
    real_size: int
    fileid: str
    header: dict
    arrays: list
    lengths: list

    def value(self, tag: str, default=None, index: int = 0):
        """One header entry (the ``index``-th value of a repeated tag), or ``default`` when absent."""
        values = self.header.get(tag)
        return default if values is None or index >= len(values) else values[index]

    def array(self, block: int, tag: str, rows=slice(None)) -> np.ndarray:
        """The array ``tag`` of array length ``block`` (0-based), all its domains' pieces, in native byte
        order; only ``rows`` of it (a slice or indices) are kept."""
        pieces = self.arrays[block][tag]
        parts = [np.fromfile(self.path, dtype=dtype, count=n, offset=offset) for offset, dtype, n in pieces]
        values = parts[0] if len(parts) == 1 else np.concatenate(parts)
        if len(values) != self.lengths[block]:
            raise DataError(
                f"{self.path}: array '{tag}' of block {block + 1} has {len(values)} values, the block "
                f"{self.lengths[block]} (missing from an MPI domain: corrupt)"
            )
        values = values[rows]
        return values.astype(values.dtype.newbyteorder("="), copy=False)


def read_layout(path: Path) -> Dump:
    """Parse a Phantom dump's records (:class:`Dump`): the header is read, the arrays only located.

    Raises
    ------
    fieldscope.errors.DataError
        Not a Phantom dump, an untagged one, or one truncated or corrupt anywhere before its last array
        ends, with the record that is (the header, a block header, an array).
    """
    if not is_phantom(path):
        raise DataError(f"{path}: not a Phantom dump (no FT:Phantom file id in its second record)")
    with open(path, "rb") as f:
        (n,) = struct.unpack("<i", f.read(4))
        endian = "<" if n in CHECK_LENGTHS else ">"
        records = _Records(path, f, endian)
        int_size, real_size = _check_values(path, records, endian)
        fileid = records.read("the file id").decode("ascii", "replace").strip()
        dtypes = [np.dtype(f"{endian}{kind}{size or (int_size if kind == 'i' else real_size)}") for _, kind, size
                  in TYPES]  # fmt: skip
        header = _header(records, dtypes)
        domains = header.get("nblocks", [1])[0]
        if not 1 <= domains <= MAX_DOMAINS:
            raise DataError(f"{path}: header nblocks is {domains}, not a number of MPI domains (corrupt)")
        arrays, lengths = _blocks(path, records, dtypes, int(domains))
    return Dump(path, endian, real_size, fileid, header, arrays, lengths)


def _check_values(path: Path, records: _Records, endian: str) -> tuple[int, int]:
    """The default integer and real sizes, from the check record, whose values must be Phantom's."""
    raw = records.read("the check record")
    int_size, real_size = CHECK_LENGTHS.get(len(raw), (0, 0))
    if not int_size:
        raise DataError(f"{path}: the check record is {len(raw)} bytes, not 20, 24, 36 or 40 (corrupt)")
    i = f"{endian}i{int_size}"
    i1 = int(np.frombuffer(raw, i, 1)[0])
    r1 = float(np.frombuffer(raw, f"{endian}f{real_size}", 1, int_size)[0])
    i2, _, i3 = (int(v) for v in np.frombuffer(raw, i, 3, int_size + real_size))
    if (i1, i2, i3) != CHECKS or r1 != float(CHECKS[1]):
        raise DataError(
            f"{path}: check values {i1}, {r1:g}, {i2}, {i3} are not Phantom's 60769, 60878, 60878, 690706 (corrupt)"
        )
    return int_size, real_size


def _tags(raw: bytes) -> list[str]:
    return [raw[k : k + TAG].decode("ascii", "replace").strip() for k in range(0, len(raw), TAG)]


def _header(records: _Records, dtypes: list) -> dict:
    """The global header's entries by tag: for each data type a count, its tags and its values."""
    header = {}
    for (name, _, _), dtype in zip(TYPES, dtypes, strict=True):
        count = records.count(f"the header's {name} count", MAX_ENTRIES)
        if count == 0:
            continue  # Phantom writes neither tags nor values for an empty type
        tags = _tags(records.read(f"the header's {name} tags", TAG * count))
        values = np.frombuffer(records.read(f"the header's {name} values", dtype.itemsize * count), dtype)
        entries = {}
        for tag, value in zip(tags, values.tolist(), strict=True):
            entries.setdefault(tag, []).append(value)
        header.update(entries)  # int*8 after int: the wide copy of a count wins
    return header


def _blocks(path: Path, records: _Records, dtypes: list, domains: int) -> tuple[list, list]:
    """Locate every array: per MPI domain, the block headers of its array lengths, then their arrays."""
    total = records.count("the number of array blocks", MAX_LENGTHS * domains)
    if total == 0 or total % domains:
        raise DataError(f"{path}: {total} array blocks for {domains} MPI domains (corrupt)")
    per_domain = total // domains
    arrays = [{} for _ in range(per_domain)]
    lengths = [0] * per_domain
    for domain in range(domains):
        heads = [_block_header(path, records, j, domain) for j in range(per_domain)]
        for j, (n, nums) in enumerate(heads):
            seen = set()
            for (name, _, _), dtype, count in zip(TYPES, dtypes, nums, strict=True):
                for _ in range(count):
                    tag = _tags(records.read(f"an array tag of block {j + 1}", TAG))[0]
                    start, nbytes = records.next(f"array '{tag}' of block {j + 1}")
                    if nbytes != n * dtype.itemsize:
                        raise DataError(
                            f"{path}: array '{tag}' of block {j + 1} has {nbytes} bytes for {n} values of {name} "
                            "(corrupt)"
                        )
                    key, k = tag, 1
                    while key in seen:  # a tag written twice in one block keeps both, the second as tag_2
                        k += 1
                        key = f"{tag}_{k}"
                    seen.add(key)
                    arrays[j].setdefault(key, []).append((start, dtype, n))
            lengths[j] += n
    return arrays, lengths


def _block_header(path: Path, records: _Records, j: int, domain: int) -> tuple[int, list[int]]:
    """(length, arrays per data type) of array length ``j`` of one domain."""
    raw = records.read(f"the header of block {j + 1}" + (f" of MPI domain {domain + 1}" if domain else ""))
    if len(raw) not in (8 + 8 * 4, 8 + 8 * 8):
        raise DataError(f"{path}: the header of block {j + 1} is {len(raw)} bytes, not 40 or 72 (corrupt)")
    n = int(np.frombuffer(raw, records.endian + "i8", 1)[0])
    nums = np.frombuffer(raw, f"{records.endian}i{(len(raw) - 8) // 8}", 8, 8).tolist()
    if n < 0 or min(nums) < 0 or max(nums) > MAX_ENTRIES:
        raise DataError(f"{path}: the header of block {j + 1} declares {n} values and arrays {nums} (corrupt)")
    return n, nums


# --------------------------------------------------------------------------------------- the field
def _units(dump: Dump) -> tuple[dict, dict]:
    """Unit labels by field name, and the header's cgs unit factors (``udist``, ``umass``, ``utime``,
    ``umagfd``; 1 where the header has none, which its labels then say)."""
    cgs = {k: float(dump.value(k, 1.0)) for k in ("udist", "umass", "utime", "umagfd")}
    if not all(np.isfinite(v) and v > 0 for v in cgs.values()):
        raise DataError(f"{dump.path}: header units {cgs} must be positive numbers (corrupt)")
    d, m, t = cgs["udist"], cgs["umass"], cgs["utime"]
    length = f"code units (udist = {d:.6g} cm)"
    velocity = f"code units (udist/utime = {d / t:.6g} cm/s)"
    rate = f"code units (1/utime = {1 / t:.6g} 1/s)"
    field = f"code units (umagfd = {cgs['umagfd']:.6g} G)"
    units = {
        "length": length,
        "smoothing_length": length,
        "accretion_radius": length,
        "hsoft": length,
        "masses": f"code units (umass = {m:.6g} g)",
        "maccreted": f"code units (umass = {m:.6g} g)",
        "density": f"code units (umass/udist³ = {m / d**3:.6g} g/cm³)",
        "internal_energy": f"code units ((udist/utime)² = {(d / t) ** 2:.6g} erg/g)",
        "pressure": f"code units (umass/(udist utime²) = {m / (d * t * t):.6g} dyn/cm²)",
        "dt": f"code units (utime = {t:.6g} s)",
        "tlast": f"code units (utime = {t:.6g} s)",
        "divv": rate,
        "temperature": "K",
        **dict.fromkeys(("vx", "vy", "vz", "velocities"), velocity),
        **dict.fromkeys(("curlvx", "curlvy", "curlvz"), rate),
        **dict.fromkeys(("bx", "by", "bz"), field),
    }
    if "udist" not in dump.header:
        units = {k: v if v == "K" else "code units (the header has none)" for k, v in units.items()}
    return units, cgs


def _type_names(dump: Dump) -> dict[int, str]:
    """Part name of each Phantom particle type the names reach (dust from the header's ``idust``)."""
    names = {t: name for name, types in PART_TYPES.items() for t in types}
    idust = int(dump.value("idust", 7))
    names.update(dict.fromkeys(range(idust, idust + int(dump.value("ndustlarge", 0))), "dust"))
    return names


def _counts(itype: np.ndarray, names: dict[int, str], nsinks: int) -> dict[str, int]:
    """Particles by part name (types no name reaches as ``type N``), the sinks last."""
    found = np.bincount(itype.astype(np.int64), minlength=1) if len(itype) else np.zeros(1, np.int64)
    counts = dict.fromkeys(["gas", "dust", "stars", "dm", "boundary", "bulge"], 0)
    for t in np.flatnonzero(found):
        key = names.get(int(t), f"type {int(t)}")
        counts[key] = counts.get(key, 0) + int(found[t])
    return {**counts, "sinks": nsinks}


def _chosen(path: Path, part: str | None, counts: dict) -> str:
    """``part``, or without one gas, else the first part with particles (a dump of stars, or only sinks)."""
    known = (*PART_TYPES, *OTHER_PARTS)
    if part is None:
        return next((k for k in counts if counts[k] > 0), "gas")
    part = part.lower()
    if part not in known:
        raise InvalidParameterError(f"{path}: unknown particle type '{part}' (a Phantom dump has {', '.join(known)})")
    return part


def read_phantom(
    path: Path, part: str | None = None, field: str | None = None, kernel: str | None = None, **_
) -> SphField:
    """A Phantom native binary dump: its SPH particles of one part, or its sinks.

    Parameters
    ----------
    path : pathlib.Path
        The dump.
    part : str, optional
        ``gas`` (the default; without gas, the first part the dump has), ``dust`` (large grains, each
        species a phase when there are several), ``stars``, ``dm``, ``boundary``, ``bulge``, ``all`` (every
        SPH particle, its Phantom type as phase id) or ``sinks`` (the sink particles, point masses drawn
        over their accretion radius).
    field : str, optional
        The field to draw: ``density`` (the default: ρ = m (hfact/h)³), ``masses``, ``smoothing_length``
        or any array of the dump by its tag (``vx``, ``alpha``, ``divv``, ``dt``, ``u`` ...).
    kernel : str, optional
        The kernel the run used (:data:`fieldscope.sph.kernels.KERNELS`; default ``cubic``, Phantom's M4):
        it sets the support H = radkern h.

    Returns
    -------
    fieldscope.fields.SphField
        Positions and supports in code units (udist cm, recorded in ``length_units``), masses in umass g;
        ``meta`` holds the file id, time, hfact, the cgs unit factors, the counts of each part and the
        sinks.

    Raises
    ------
    fieldscope.errors.DataError
        The dump is truncated or corrupt, lacks x, y, z or h, massoftype or hfact, has no particles of
        ``part``, or has NaN/inf values.
    fieldscope.errors.InvalidParameterError
        ``part`` or ``kernel`` is unknown.
    """
    from ..render.memory import check_memory

    dump = read_layout(path)
    kernel = check_kernel(kernel or "cubic")
    units, cgs = _units(dump)
    n = dump.lengths[0]
    nparttot = dump.value("nparttot")
    if nparttot is not None and nparttot != n:
        raise DataError(f"{path}: header nparttot is {nparttot}, block 1 holds {n} particles (corrupt)")
    nsinks = dump.lengths[1] if len(dump.lengths) > 1 else 0
    nptmass = int(dump.value("nptmass", nsinks))
    if nptmass != nsinks:
        raise DataError(f"{path}: header nptmass is {nptmass}, block 2 holds {nsinks} sinks (corrupt)")
    # h first: the arrays of block 1 bear out its length (the file holds their bytes), a bare count does not
    h_all = _required(dump, "h") if n else np.zeros(0, np.float32)
    stored = sum(count * dtype.itemsize for pieces in dump.arrays[0].values() for _, dtype, count in pieces)
    check_memory(stored + 64 * n, "cpu", f"reading {path.name}")  # the arrays, and what is derived from them
    itype = np.abs(dump.array(0, "itype").astype(np.int64)) if "itype" in dump.arrays[0] else np.ones(n, np.int64)
    names = _type_names(dump)
    counts = _counts(itype, names, nsinks)
    part = _chosen(path, part, counts)
    meta = {
        "format": f"phantom ({'little' if dump.endian == '<' else 'big'}-endian, real*{dump.real_size})",
        "fileid": dump.fileid,
        "time": dump.value("time"),
        "hfact": dump.value("hfact"),
        "units_cgs": cgs,
        "parts": counts,
        **({"sinks": _sink_list(dump)} if nsinks else {}),
    }
    if part == "sinks":
        return _sinks(dump, field, kernel, units, meta)
    wanted = {t for t, name in names.items() if name == part} if part != "all" else None
    selected = np.ones(n, bool) if wanted is None else np.isin(itype, list(wanted))
    dead = h_all <= 0  # NaN is neither dead nor alive: the checks of the supports refuse it
    if not np.any(selected):
        have = ", ".join(f"{k} {v}" for k, v in counts.items() if v)
        raise DataError(f"{path}: no {part} particles ({have})")
    keep = selected & ~dead
    if not np.any(keep):
        raise DataError(
            f"{path}: every {part} particle has h <= 0 (accreted onto a sink or dead, in Phantom's convention); "
            "nothing to draw"
        )
    rows = slice(None) if np.all(keep) else np.flatnonzero(keep)
    if np.any(selected & dead):
        meta["accreted"] = f"{int(np.count_nonzero(selected & dead))} particles with h <= 0 (accreted or dead) left out"
    return _particles(dump, part, rows, itype[rows], h_all[rows], field, kernel, units, meta)


def _required(dump: Dump, tag: str, rows=slice(None), block: int = 0) -> np.ndarray:
    """The array ``tag`` of block 1 (``block`` 0) or the sinks' (1); a DataError listing the arrays there when
    the dump has none by that tag."""
    if tag not in dump.arrays[block]:
        what = "block 1 (SPH particles)" if block == 0 else "block 2 (sinks)"
        have = ", ".join(dump.arrays[block]) or "none"
        raise DataError(f"{dump.path}: {what} has no '{tag}' array (arrays: {have})")
    return dump.array(block, tag, rows)


def _particles(dump: Dump, part: str, rows, itype, h, field, kernel, units, meta) -> SphField:
    """The SPH particles ``rows`` (all of ``part``, accreted ones left out) as a field."""
    path = dump.path
    positions = np.stack([_required(dump, axis, rows) for axis in "xyz"], 1)
    hfact = dump.value("hfact")
    if hfact is None or not np.isfinite(hfact) or hfact <= 0:
        raise DataError(f"{path}: header hfact is {hfact}; ρ = m (hfact/h)³ needs a positive one")
    if "m" in dump.arrays[0]:
        masses, mass_label = dump.array(0, "m", rows), "array m"
    else:
        table = dump.header.get("massoftype")
        if table is None:
            raise DataError(f"{path}: no massoftype in the header and no per-particle masses (array m)")
        if itype.max() > len(table) or itype.min() < 1:
            bad = sorted({int(t) for t in np.unique(itype) if not 1 <= t <= len(table)})
            raise DataError(f"{path}: particle types {bad} have no massoftype entry (1 to {len(table)})")
        masses, mass_label = np.asarray(table, np.float64)[itype - 1], "header massoftype"
    h64 = h.astype(np.float64)
    factor = phantom_support(kernel)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        densities = masses * (hfact / h64) ** 3
    attributes = _attributes(dump, rows)
    types = sorted(int(t) for t in np.unique(itype))
    phased = part == "all" or (part == "dust" and len(types) > 1)
    labels = _type_labels(dump)
    if phased:
        meta["phase_names"] = {t: labels.get(t, f"type {t}") for t in types}
    meta["support_convention"] = f"Phantom: H = {factor:g} h ({kernel})"
    return SphField(
        positions,
        factor * h64,
        masses,
        attributes=attributes,
        densities=densities,
        phase=itype.astype(np.int32) if phased else None,
        kernel=kernel,
        field=field,
        units=units,
        length_units=units["length"],
        box=_box(dump),
        part=part,
        source=str(path),
        meta=meta,
        datasets={
            "positions": "arrays x, y, z",
            "support": f"array h (× {factor:g})",
            "masses": mass_label,
            "densities": "m (hfact/h)³",
        },
        derived={"density": f"ρ = m (hfact/h)³ (Phantom), hfact = {hfact:g}", "velocities": "(vx, vy, vz)"},
    )


def _type_labels(dump: Dump) -> dict[int, str]:
    """The name of each Phantom particle type as a phase (the dust species numbered)."""
    labels = {1: "gas", 3: "boundary", 4: "star", 5: "dark matter", 6: "bulge"}
    idust = int(dump.value("idust", 7))
    for k in range(int(dump.value("ndustlarge", 0))):
        labels[idust + k] = f"dust {k + 1}"
    return labels


def _attributes(dump: Dump, rows) -> dict:
    """Every other per-particle array (block 1, and the MHD block), by tag, with ``velocities`` from vx, vy, vz."""
    n = dump.lengths[0]
    attributes = {}
    for block, arrays in enumerate(dump.arrays):
        if block == 1 or dump.lengths[block] != n:  # the sinks, and blocks of other lengths
            continue
        for tag in arrays:
            if tag not in _CORE and canonical(tag) not in ("density", "masses", "smoothing_length"):
                attributes.setdefault(tag, dump.array(block, tag, rows))
    if {"vx", "vy", "vz"} <= attributes.keys():
        attributes["velocities"] = np.stack([attributes["vx"], attributes["vy"], attributes["vz"]], 1)
    return attributes


def _box(dump: Dump) -> np.ndarray | None:
    """The periodic box from the header's xmin .. zmax when it starts at the origin (the only box
    :class:`~fieldscope.fields.SphField` wraps); ``None`` otherwise."""
    bounds = [dump.value(k) for k in ("xmin", "ymin", "zmin", "xmax", "ymax", "zmax")]
    if any(b is None for b in bounds):
        return None
    lo, hi = np.array(bounds[:3], np.float64), np.array(bounds[3:], np.float64)
    if not (np.all(np.isfinite(hi)) and np.all(lo == 0) and np.all(hi > 0)):
        return None
    return hi


def _sink_list(dump: Dump) -> dict:
    """The sinks for ``describe``: their count and the first :data:`MAX_LISTED_SINKS` (position, mass,
    accretion radius, in code units)."""
    rows = slice(0, MAX_LISTED_SINKS)
    columns = {tag: _required(dump, tag, rows, 1) for tag in ("x", "y", "z", "m")}
    h = dump.array(1, "h", rows) if "h" in dump.arrays[1] else None
    listed = []
    for i in range(len(columns["m"])):
        sink = {"position": [float(columns[a][i]) for a in "xyz"], "mass": float(columns["m"][i])}
        if h is not None:
            sink["accretion_radius"] = float(h[i])
        listed.append(sink)
    return {"count": dump.lengths[1], "listed": listed}


def _sinks(dump: Dump, field, kernel, units, meta) -> SphField:
    """The sink particles: point masses, each drawn as a kernel of support its accretion radius h (its
    softening length where it has none; the nearest neighbours' spacing where neither is positive)."""
    path = dump.path
    if len(dump.lengths) < 2 or dump.lengths[1] == 0:
        raise DataError(f"{path}: no sink particles (nptmass 0)")
    positions = np.stack([_required(dump, axis, block=1) for axis in "xyz"], 1)
    masses = _required(dump, "m", block=1)
    columns = {tag: dump.array(1, tag) for tag in dump.arrays[1] if tag not in ("x", "y", "z", "m")}
    radius = np.asarray(columns.get("h", np.zeros(len(masses))), np.float64)
    if "hsoft" in columns:
        radius = np.where(radius > 0, radius, np.asarray(columns["hsoft"], np.float64))
    support = radius if np.all(radius > 0) else None
    if "h" in columns:
        columns["accretion_radius"] = columns.pop("h")
    if {"vx", "vy", "vz"} <= columns.keys():
        columns["velocities"] = np.stack([columns["vx"], columns["vy"], columns["vz"]], 1)
    meta["support_convention"] = (
        "sinks: point masses drawn over their accretion radius (H = h_acc, else hsoft)"
        if support is not None
        else "sinks: point masses drawn over their nearest neighbours' spacing (no accretion radius)"
    )
    return SphField(
        positions,
        support,
        masses,
        attributes=columns,
        kernel=kernel,
        field=field,
        units=units,
        length_units=units["length"],
        part="sinks",
        source=str(path),
        meta=meta,
        datasets={"positions": "sink arrays x, y, z", "support": "sink array h", "masses": "sink array m"},
    )

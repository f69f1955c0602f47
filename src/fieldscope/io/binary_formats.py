"""SPH particle readers of binary files: TIPSY and Gadget-2 (formats 1 and 2).

Each returns a :class:`~fieldscope.fields.sph.SphField` for one particle type (``part``: ``gas``, ``dm``,
``stars``; without one, gas, or the first type a file has, e.g. dark matter in initial conditions), with
smoothing lengths converted to kernel support radii by the code's convention (:mod:`fieldscope.sph.kernels`).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..errors import DataError, FieldNotFoundError
from ..fields.sph import SphField
from ..sph.kernels import SUPPORT, check_kernel
from .sph_formats import GADGET_UNITS, PART_TYPES, part_index, temperature

# --------------------------------------------------------------------------------------- TIPSY
_TIPSY_GAS = ["mass", "x", "y", "z", "vx", "vy", "vz", "rho", "temp", "hsmooth", "metals", "phi"]
_TIPSY_DARK = ["mass", "x", "y", "z", "vx", "vy", "vz", "eps", "phi"]
_TIPSY_STAR = ["mass", "x", "y", "z", "vx", "vy", "vz", "metals", "tform", "eps", "phi"]


def tipsy_header(path: Path):
    """(endian, header size, nsph, ndark, nstar) of a TIPSY file, or None if it is not one."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        raw = f.read(32)
    if len(raw) < 28:
        return None
    for endian in (">", "<"):
        _, nbodies, ndim, nsph, ndark, nstar = struct.unpack(endian + "diiiii", raw[:28])
        if ndim == 3 and nbodies == nsph + ndark + nstar and min(nsph, ndark, nstar) >= 0:
            body = nsph * 48 + ndark * 36 + nstar * 44
            for header in (32, 28):
                if size == header + body:
                    return endian, header, nsph, ndark, nstar
            raise DataError(f"{path}: TIPSY file is {size} bytes, its header says {32 + body} (truncated?)")
    return None


def _default_part(part: str | None, counts: dict) -> str:
    """``part``, or without one gas, else the first type with particles (dark-matter-only runs)."""
    if part is not None or counts.get("gas", 0) > 0:
        return part or "gas"
    return next((name for name, count in counts.items() if count > 0), "gas")


def read_tipsy(
    path: Path, part: str | None = None, field: str | None = None, kernel: str | None = None, **_
) -> SphField:
    """TIPSY standard binary, either endianness (gas: mass, pos, vel, rho, temp, hsmooth, metals, phi).

    Without ``part`` the gas is read, or the dark matter of a file without gas (initial conditions).
    """
    info = tipsy_header(path)
    if info is None:
        raise DataError(f"{path}: not a TIPSY file")
    endian, header, nsph, ndark, nstar = info
    counts = {"gas": nsph, "dm": ndark, "stars": nstar}
    part, _ = part_index(_default_part(part, counts))
    layout = {
        "gas": (_TIPSY_GAS, 0, nsph),
        "dm": (_TIPSY_DARK, nsph * 48, ndark),
        "stars": (_TIPSY_STAR, nsph * 48 + ndark * 36, nstar),
    }[part]
    names, offset, n = layout
    if n == 0:
        raise DataError(f"{path}: no {part} particles (gas {nsph}, dm {ndark}, stars {nstar})")
    dt = np.dtype([(k, endian + "f4") for k in names])
    rec = np.fromfile(path, dtype=dt, count=n, offset=header + offset)
    positions = np.stack([rec["x"], rec["y"], rec["z"]], 1)
    kernel = check_kernel(kernel or "cubic")
    attributes = {"velocities": np.stack([rec["vx"], rec["vy"], rec["vz"]], 1), "potential": rec["phi"]}
    attributes.update({k: rec[k] for k in ("temp", "metals", "tform", "eps") if k in names})
    if "temp" in attributes:
        attributes["temperature"] = attributes.pop("temp")
    gas = part == "gas"
    meta = {
        "format": f"tipsy ({'big' if endian == '>' else 'little'}-endian)",
        "parts": counts,
        "support_convention": "ChaNGa/Gasoline: H = 2 hsmooth" if gas else "nearest neighbours",
        # The header has no box size: cosmological TIPSY runs live in a periodic unit box centred on the
        # origin, the box these particles wrap into as a phase-space sheet (:mod:`fieldscope.fields.convert`).
        "sheet_box": {"lo": -0.5, "size": 1.0},
    }
    return SphField(
        positions,
        SUPPORT["changa"] * rec["hsmooth"].astype(np.float64) if gas else None,
        rec["mass"],
        attributes=attributes,
        densities=rec["rho"] if gas else None,
        kernel=kernel,
        field=field,
        part=part,
        units={"temperature": "K"},
        source=str(path),
        meta=meta,
        datasets={
            "positions": f"{part} x, y, z",
            "masses": f"{part} mass",
            "support": f"{part} hsmooth (× {SUPPORT['changa']:g})",
            "densities": f"{part} rho",
        },
    )


# --------------------------------------------------------------------------------------- Gadget-2 binary
def gadget_binary_format(path: Path) -> int | None:
    """1 or 2 for a Gadget-2 binary snapshot, None otherwise."""
    with open(path, "rb") as f:
        raw = f.read(16)
    if len(raw) >= 4:
        first = struct.unpack("<i", raw[:4])[0]
        if first == 256:
            return 1
        if first == 8 and raw[4:8] == b"HEAD":
            return 2
    return None


def _records(path: Path):
    """Fortran records of a little-endian Gadget file: list of (offset, size)."""
    data = path.read_bytes()
    out, off = [], 0
    while off < len(data):
        if off + 4 > len(data):
            raise DataError(f"{path}: file ends inside a record marker (truncated)")
        size = struct.unpack("<i", data[off : off + 4])[0]
        end = off + 4 + size
        if size < 0 or end + 4 > len(data) or struct.unpack("<i", data[end : end + 4])[0] != size:
            raise DataError(f"{path}: Fortran record at byte {off} is truncated or corrupt")
        out.append((off + 4, size))
        off = end + 4
    return data, out


#: Gadget-2's blocks in format 1 (unnamed, in this order; MASS only when a type has no MassTable entry).
_FORMAT1_ORDER = ("POS", "VEL", "ID", "MASS", "U", "RHO", "HSML")
#: Bytes per particle a block may have (float32 or float64; IDs int32 or int64), by block.
_WIDTHS = {"POS": (12, 24), "VEL": (12, 24), "MASS": (4, 8)}


def _gadget_blocks(path: Path, fmt: int, data: bytes, recs: list) -> tuple[tuple[int, int], dict]:
    """The header record and the blocks by name of a Gadget-2 binary file."""
    if fmt == 2:  # (label record, block record) pairs
        blocks = {}
        for i in range(0, len(recs) - 1, 2):
            (label, size), block = recs[i], recs[i + 1]
            if size != 8:
                raise DataError(f"{path}: format-2 block label at byte {label - 4} is {size} bytes, not 8")
            blocks[data[label : label + 4].decode("ascii", "replace").strip()] = block
        if "HEAD" not in blocks:
            raise DataError(f"{path}: format-2 file without a HEAD block")
        head = blocks.pop("HEAD")
    else:
        head, blocks = recs[0], {}
        if head[1] != 256:
            raise DataError(f"{path}: Gadget-2 header is {head[1]} bytes, expected 256")
        massarr = np.frombuffer(data, "<f8", 6, head[0] + 24)
        npart = np.frombuffer(data, "<i4", 6, head[0])
        names = [k for k in _FORMAT1_ORDER if k != "MASS" or np.any((massarr == 0) & (npart > 0))]
        for i, rec in enumerate(recs[1:]):
            blocks[names[i] if i < len(names) else f"BLOCK{i + 1}"] = rec
    if head[1] != 256:
        raise DataError(f"{path}: Gadget-2 header is {head[1]} bytes, expected 256")
    return head, blocks


def read_gadget_binary(
    path: Path, part: str | None = None, field: str | None = None, kernel: str | None = None, **_
) -> SphField:
    """Gadget-2 binary snapshot, format 1 (unnamed blocks in Springel's order) or 2 (named blocks).

    Without ``part`` the gas is read, or the first particle type a file without gas has.
    """
    fmt = gadget_binary_format(path)
    if fmt is None:
        raise DataError(f"{path}: not a Gadget-2 binary file")
    data, recs = _records(path)
    head, blocks = _gadget_blocks(path, fmt, data, recs)
    order = list(blocks)
    npart, massarr, redshift, box = _gadget_header(path, data, head[0])
    counts = {k: int(npart[i]) for k, i in PART_TYPES.items()}
    part, index = part_index(_default_part(part, counts))
    n = int(npart[index])
    if n == 0:
        have = ", ".join(f"{k} {npart[i]}" for k, i in PART_TYPES.items())
        raise DataError(f"{path}: no {part} particles ({have})")

    def block(name, per_particle_of, columns=1):
        """The particles' rows of block ``name``, which holds ``per_particle_of`` particles per type."""
        if name not in blocks:
            raise FieldNotFoundError(f"{path}: no {name} block (blocks: {', '.join(order)})")
        off, size = blocks[name]
        count = int(per_particle_of.sum())
        widths = [columns * 4, columns * 8]
        if size not in [count * w for w in widths]:
            raise DataError(f"{path}: block {name} has {size} bytes for {count} particles × {columns} values")
        dtype = "<f4" if size == count * widths[0] else "<f8"
        values = np.frombuffer(data, dtype=dtype, count=columns * count, offset=off).reshape(count, columns)
        start = int(per_particle_of[:index].sum())
        return values[start : start + n, 0] if columns == 1 else values[start : start + n]

    pos = block("POS", npart, 3)
    if massarr[index] > 0:
        masses = np.full(n, massarr[index])
    else:
        masses = block("MASS", np.where(massarr == 0, npart, 0))
    attributes = {"velocities": block("VEL", npart, 3)}
    meta = {"format": f"gadget-2 binary (format {fmt})", "redshift": redshift, "blocks": order, "parts": counts}
    common = dict(
        field=field,
        kernel=check_kernel(kernel or "cubic"),
        length_units="kpc/h",
        box=box if np.isfinite(box) and box > 0 else None,
        part=part,
        source=str(path),
    )
    datasets = {"positions": "block POS", "masses": "block MASS" if massarr[index] == 0 else f"header mass[{index}]"}
    if index != 0:  # only gas has smoothing lengths and thermodynamics in Gadget-2 files
        return SphField(
            pos,
            None,
            masses,
            attributes=attributes,
            units=dict(GADGET_UNITS),
            meta={**meta, "support_convention": "nearest neighbours"},
            datasets=datasets,
            **common,
        )
    extra = _gas_blocks(path, data, blocks, n)
    if "U" in extra:
        attributes["internal_energy"] = extra.pop("U")
        attributes["temperature"] = temperature(attributes["internal_energy"])
    densities = extra.pop("RHO")
    support = SUPPORT["gadget"] * extra.pop("HSML").astype(np.float64)
    attributes.update({k.lower(): v for k, v in extra.items()})
    return SphField(
        pos,
        support,
        masses,
        attributes=attributes,
        densities=densities,
        units={**GADGET_UNITS, "temperature": "K"},
        meta={**meta, "support_convention": "Gadget: H = h"},
        datasets={**datasets, "support": "block HSML", "densities": "block RHO"},
        **common,
    )


def _gadget_header(path: Path, data, o: int):
    """Particle counts and mass table per type, redshift and box size from the header block at ``o``."""
    npart = np.array(struct.unpack("<6i", data[o : o + 24]), dtype=np.int64)
    massarr = np.array(struct.unpack("<6d", data[o + 24 : o + 72]))
    redshift = struct.unpack("<d", data[o + 80 : o + 88])[0]
    box = struct.unpack("<d", data[o + 128 : o + 136])[0]
    if np.any(npart < 0) or not np.all(np.isfinite(massarr)) or np.any(massarr < 0):
        raise DataError(f"{path}: corrupt Gadget-2 header (counts {npart.tolist()}, masses {massarr.tolist()})")
    return npart, massarr, redshift, box


def _gas_blocks(path: Path, data, blocks: dict, n: int) -> dict:
    """The gas's scalar blocks (one value per gas particle) by name; RHO and HSML must be among them."""
    extra = {}
    for name, (off, size) in blocks.items():
        if name not in ("POS", "VEL", "ID", "MASS") and size in (4 * n, 8 * n):
            extra[name] = np.frombuffer(data, dtype="<f4" if size == 4 * n else "<f8", count=n, offset=off)
    for required in ("RHO", "HSML"):
        if required not in extra:
            raise FieldNotFoundError(f"{path}: gas has no {required} block (blocks: {', '.join(blocks)})")
    return extra

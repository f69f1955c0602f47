"""SPH particle readers of HDF5 files: SWIFT and Gadget/Arepo, PySPH (the binary formats, Gadget-2 and TIPSY,
are in :mod:`.binary_formats`).

Each returns a :class:`~fieldscope.fields.sph.SphField` for one particle type (``part``: ``gas``, ``dm``,
``stars``; for PySPH the particle array's name, or ``all`` for every array with its index as phase id),
with smoothing lengths converted to kernel support radii by the code's convention
(:mod:`fieldscope.sph.kernels`) and units recorded as the file defines them. Moving-mesh gas (Arepo: Masses
and Density, no smoothing length) is the generators of Voronoi cells and is read as a
:class:`~fieldscope.fields.voronoi.VoronoiField`, whose mesh is built on first use, never at load.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import progress
from ..errors import DataError, InvalidParameterError
from ..fields import particle_checks as checks
from ..fields.aliases import canonical
from ..fields.sph import SphField
from ..fields.voronoi import VoronoiField
from ..sph.kernels import SUPPORT, check_kernel, swift_support
from .grid_formats import reason
from .region import CELL_MARGIN, RadiusOf, Region, read_rows

PART_TYPES = {"gas": 0, "dm": 1, "stars": 4}
#: Most files a multi-file snapshot may name (Gadget/Arepo runs use up to a few thousand).
MAX_PIECES = 65536
_SKIP = {"particleids", "coordinates", "masses", "smoothinglength", "smoothinglengths", "densities", "density"}

#: Gadget-2's default internal units (Springel 2005): kpc/h, 1e10 Msun/h, km/s.
GADGET_UNITS = {
    "length": "kpc/h",
    "masses": "1e10 Msun/h",
    "density": "1e10 Msun/h / (kpc/h)^3",
    "velocities": "km/s",
    "internal_energy": "(km/s)^2",
    "smoothing_length": "kpc/h",
}


#: Hydrogen mass fraction of primordial gas, and the physical constants of the temperature (cgs).
X_H = 0.76
PROTON_MASS = 1.67262192e-24
BOLTZMANN = 1.380649e-16


def temperature(internal_energy, electron_abundance=None, gamma: float = 5.0 / 3.0) -> np.ndarray:
    """Gas temperature in K from the specific internal energy u in (km/s)².

    T = (γ − 1) u 10¹⁰ μ m_p / k_B with μ = 4 / (1 + 3 X_H + 4 X_H x_e) (x_e electrons per hydrogen atom;
    fully ionised primordial gas, x_e = 1 + (1 − X_H) / (2 X_H), when the file has no ElectronAbundance) —
    the convention of Gadget, Arepo and IllustrisTNG.
    """
    x_e = (1.0 + (1.0 - X_H) / (2.0 * X_H)) if electron_abundance is None else np.asarray(electron_abundance)
    mu = 4.0 / (1.0 + 3.0 * X_H + 4.0 * X_H * x_e)
    return (gamma - 1.0) * np.asarray(internal_energy, dtype=np.float64) * 1e10 * mu * PROTON_MASS / BOLTZMANN


def part_index(part: str | None) -> tuple[str, int]:
    part = (part or "gas").lower()
    if part not in PART_TYPES:
        raise InvalidParameterError(f"unknown particle type '{part}' (use gas, dm or stars)")
    return part, PART_TYPES[part]


# --------------------------------------------------------------------------------------- HDF5 (Gadget family)
def is_gadget_hdf5(h5) -> bool:
    return "Header" in h5 and any(k.startswith("PartType") for k in h5)


def _numbers(path: Path, value, label: str) -> np.ndarray:
    """An HDF5 attribute as a flat float64 array of finite numbers; DataError naming it otherwise."""
    import h5py

    if isinstance(value, h5py.Empty):
        raise DataError(f"{path}: attribute {label} is empty")
    arr = np.ravel(np.asarray(value))
    if arr.dtype.kind not in "iuf":
        raise DataError(f"{path}: attribute {label} holds {checks.kind_name(arr.dtype)}, not numbers")
    if arr.size == 0:
        raise DataError(f"{path}: attribute {label} is empty")
    if not np.all(np.isfinite(arr)):
        raise DataError(f"{path}: attribute {label} is not finite ({arr[:6].tolist()})")
    return arr.astype(np.float64)


def _number(path: Path, attrs, *names, default=None, where="Header", positive=False):
    """The first of ``names`` that ``attrs`` has, as one finite float (``default`` when none is there)."""
    for name in names:
        if name in attrs:
            value = float(_numbers(path, attrs[name], f"{where}/{name}")[0])
            if positive and value <= 0:
                raise DataError(f"{path}: attribute {where}/{name} is {value:g}, it must be positive")
            return value
    return default


def _cgs_units(path: Path, h5) -> dict:
    """Units of a SWIFT snapshot from its ``Units`` group (cgs factors), as readable strings."""
    attrs = h5["Units"].attrs
    length = _number(path, attrs, "Unit length in cgs (U_L)", default=1.0, where="Units", positive=True)
    mass = _number(path, attrs, "Unit mass in cgs (U_M)", default=1.0, where="Units", positive=True)
    time = _number(path, attrs, "Unit time in cgs (U_t)", default=1.0, where="Units", positive=True)
    names = {3.0857e21: "kpc", 3.0857e24: "Mpc", 3.0857e18: "pc", 1.0: "cm"}
    lname = next((n for v, n in names.items() if abs(length / v - 1) < 2e-3), f"{length:.6g} cm")
    mnames = {1.989e43: "1e10 Msun", 1.989e33: "Msun", 1.0: "g"}
    mname = next((n for v, n in mnames.items() if abs(mass / v - 1) < 2e-3), f"{mass:.6g} g")
    vel = length / time
    vname = "km/s" if abs(vel / 1e5 - 1) < 2e-3 else f"{vel:.6g} cm/s"
    return {
        "length": lname,
        "masses": mname,
        "density": f"{mname} / {lname}^3",
        "velocities": vname,
        "internal_energy": f"({vname})^2",
        "smoothing_length": lname,
    }


def _swift_kernel(h5) -> str:
    text = ""
    for group in ("HydroScheme", "Parameters"):
        if group in h5:
            text = str(h5[group].attrs.get("Kernel function", b"")).lower()
            if text:
                break
    for key, name in (
        ("wendland c2", "wendland_c2"),
        ("wendland c4", "wendland_c4"),
        ("wendland c6", "wendland_c6"),
        ("quartic", "quartic"),
        ("quintic", "quintic"),
    ):
        if key in text:
            return name
    return "cubic"


#: Length units a Gadget-family header can name (cm), largest first.
_LENGTHS = (("Mpc", 3.085678e24), ("kpc", 3.085678e21), ("pc", 3.085678e18))


def _header_units(path: Path, header) -> tuple[dict, float, float, bool]:
    """Units of a Gadget/Arepo HDF5 header: labels, the scale factor a, h, and whether lengths are comoving.

    Lengths follow the header's unit length (``UnitLength_in_cm``, or Arepo's ``Unit length in cgs (U_L)``;
    kpc when it has none), marked comoving ("c") and per h for cosmological runs, as Gadget, Arepo and
    IllustrisTNG store them: length ckpc/h, mass 10¹⁰ M☉/h.
    """
    length_cm = _number(
        path, header, "UnitLength_in_cm", "Unit length in cgs (U_L)", default=3.085678e21, positive=True
    )
    a = _number(path, header, "Time", default=1.0)
    h = _number(path, header, "HubbleParam", default=1.0)
    redshift = _number(path, header, "Redshift", default=0.0)
    cosmological = redshift > 0 and h != 1.0
    name = next((n for n, cm in _LENGTHS if abs(length_cm / cm - 1) < 1e-3), None)
    if name is None:  # code units (test problems such as Noh)
        code = {k: "code" for k in ("length", "masses", "density", "smoothing_length", "internal_energy")}
        return {**GADGET_UNITS, **code}, a, h, False
    length = f"c{name}/h" if cosmological else name
    mass = "1e10 Msun/h" if cosmological else "1e10 Msun"
    units = {**GADGET_UNITS, "length": length, "smoothing_length": length, "masses": mass}
    units["density"] = f"{mass} / ({length})^3"
    return units, a, h, cosmological


def _to_physical(path: Path, data: dict, units: dict, a: float, h: float) -> dict:
    """Comoving, per-h quantities in physical units: lengths × a / h, masses / h, densities × h² / a³."""
    if a <= 0 or h <= 0:
        raise DataError(f"{path}: Header Time {a:g} and HubbleParam {h:g} must be positive for physical units")
    factors = {
        **dict.fromkeys(("coordinates", "smoothinglength", "smoothinglengths", "centerofmass"), a / h),
        "masses": 1.0 / h,
        **dict.fromkeys(("density", "densities"), h * h / a**3),
    }
    for key, factor in factors.items():
        if key in data and factor != 1.0:
            data[key] = _scaled(data[key], factor)
    length = units["length"].removeprefix("c").removesuffix("/h")
    mass = units["masses"].removesuffix("/h")
    return {**units, "length": length, "smoothing_length": length, "masses": mass, "density": f"{mass} / ({length})^3"}


def _scaled(values, factor: float) -> np.ndarray:
    """``values`` × ``factor`` in the file's precision (float32 positions stay 12 bytes a particle, where a
    float64 copy would double them for one rounding's worth of accuracy); integers become float64."""
    values = np.asarray(values)
    dtype = values.dtype if values.dtype.kind == "f" else np.float64
    return np.multiply(values, factor, dtype=dtype)


def _recentred(coordinates: np.ndarray, centre, box: float) -> np.ndarray:
    """Positions of a periodic box shifted so ``centre`` sits at the box centre, wrapped into [0, box)."""
    c = np.asarray(centre, dtype=np.float64).reshape(3)
    return np.mod(np.asarray(coordinates, dtype=np.float64) - c + 0.5 * box, box)


def _dataset(path: Path, group, name: str, rows: tuple[int, int, int] | None = None) -> np.ndarray:
    """One dataset of ``group`` as an array (an empty one for HDF5's null dataspace); with ``rows`` (a, b, n)
    only rows a to b, by a hyperslab read, of a dataset of n rows (one a particle)."""
    import h5py

    try:
        d = group[name]
        per_row = rows is not None and d.shape is not None and len(d.shape) >= 1 and d.shape[0] == rows[2]
        value = d[rows[0] : rows[1]] if per_row else d[()]
    except (OSError, KeyError) as e:
        raise DataError(f"{path}: {group.name}/{name} cannot be read (truncated or corrupt: {reason(e)})") from None
    return np.empty(0) if isinstance(value, h5py.Empty) else np.asarray(value)


def _read_group(path: Path, h5, group: str, rows: tuple[int, int, int] | None = None) -> tuple[dict, dict]:
    """Every dataset of ``group`` by lower-case name, and the names as the file spells them; with ``rows``
    (a, b, n): rows a to b of the datasets with n rows (one a particle)."""
    import h5py

    g = h5[group]
    if not isinstance(g, h5py.Group):
        raise DataError(f"{path}: {group} is not a group of datasets")
    names = {}
    for name in g:
        try:
            if isinstance(g[name], h5py.Dataset):
                names[name.lower()] = name
        except (OSError, KeyError) as e:
            raise DataError(f"{path}: {group}/{name} cannot be read (truncated or corrupt: {reason(e)})") from None
    _check_read(path, g, names.values(), rows)
    counted = progress.current()  # the read's bar counts datasets
    counted.extend(len(names))
    data = {}
    for key, name in names.items():
        data[key] = _dataset(path, g, name, rows)
        counted.update()
    return data, names


def _check_read(path: Path, group, names, rows: tuple[int, int, int] | None) -> None:
    """Refuse, before reading, datasets whose stored bytes would not fit in memory (or the memory budget,
    :data:`fieldscope.render.memory.BUDGET_VARIABLE`)."""
    from ..render.memory import check_memory

    need = 0
    for name in names:
        try:
            d = group[name]
            shape, itemsize = d.shape or (), d.dtype.itemsize
        except (OSError, KeyError, TypeError):
            continue  # unreadable: the read names it
        count = int(np.prod(shape, dtype=np.int64)) * itemsize
        if rows is not None and len(shape) >= 1 and shape[0] == rows[2] and rows[2] > 0:
            count = count * (rows[1] - rows[0]) // rows[2]
        need += count
    what = f"reading {path.name} {group.name}" + ("" if rows is None else f" rows {rows[0]:,} to {rows[1]:,}")
    check_memory(need, "cpu", what)


def _box_size(path: Path, header) -> np.ndarray | None:
    """The periodic box, (1,) or (3,); ``None`` when the header has none or 0 (Gadget's isolated runs)."""
    if "BoxSize" not in header:
        return None
    box = _numbers(path, header["BoxSize"], "Header/BoxSize")
    if box.size not in (1, 3):
        raise DataError(f"{path}: attribute Header/BoxSize has {box.size} values, expected 1 or 3")
    if np.all(box == 0):
        return None
    if np.any(box <= 0):
        raise DataError(f"{path}: attribute Header/BoxSize is {box.tolist()}, it must be positive")
    return box


def _checked_columns(path: Path, group: str, data: dict, names: dict) -> int:
    """Check the particle datasets read arithmetic uses (numbers, one row per particle); the count."""
    label = f"{group}/{names['coordinates']}"
    data["coordinates"] = checks.numeric_array(data["coordinates"], str(path), label, width=3)
    n = len(data["coordinates"])
    for key in ("masses", "smoothinglength", "smoothinglengths", "density", "densities"):
        if key in data:
            data[key] = checks.numeric_array(data[key], str(path), f"{group}/{names[key]}", n)
    return n


def read_gadget_hdf5(
    path: Path,
    part: str | None = None,
    field: str | None = None,
    kernel: str | None = None,
    physical: bool = False,
    centre=None,
    region=None,
    rows=None,
    **_,
) -> SphField | VoronoiField:
    """SWIFT, Gadget and Arepo HDF5 snapshots (``PartType<N>`` groups), single or multi-file: particles, or
    for moving-mesh gas (Masses and Density, no smoothing length) its Voronoi cells.

    ``centre`` (in the file's length units) re-centres a periodic box on a point (a halo centre), wrapping
    positions into the box; ``physical`` converts a cosmological run's comoving, per-h lengths, masses and
    densities to physical units (× a/h, / h, × h²/a³). ``region`` (a :class:`~fieldscope.io.region.Region`
    or six numbers x0, y0, z0, x1, y1, z1 in the file's length units, as stored) reads only the particles
    whose support meets that box (:mod:`fieldscope.io.region`). ``rows`` (a, b) reads only the particles a to
    b in the snapshot's order, by hyperslabs: a rank's share of a distributed read.
    """
    import h5py

    asked, asked_kernel = part, kernel
    part, index = part_index(part)
    if region is not None:
        region = Region.parse(region)
        if centre is not None:
            raise InvalidParameterError(
                f"{path}: re-centring (centre) and a region do not combine; give the region in the file's coordinates"
            )
    try:
        h5 = h5py.File(path, "r")
    except OSError as e:
        raise DataError(f"{path}: cannot open HDF5 file ({reason(e)})") from None
    with h5:
        part, index, group = _particle_group(path, h5, asked, part, index)
        present = [k for k in h5 if k.startswith("PartType")]
        swift = "Units" in h5
        header = h5["Header"].attrs
        units, a, h_param, comoving = (_cgs_units(path, h5), 1.0, 1.0, False) if swift else _header_units(path, header)
        box = _box_size(path, header)
        kernel, factor, convention = _kernel_convention(h5, kernel, swift)
        if region is None:
            data, names = _group_columns(path, h5, header, group, rows)
            read_facts = {"bytes_read": int(sum(v.nbytes for v in data.values()))}  # every dataset, whole
        else:
            box3 = None if box is None else np.broadcast_to(box, (3,)).astype(np.float64)
            radius_of = _selection_radius(path, h5, header, group, index, factor, box3)
            pieces = _snapshot_pieces(path, header) or [path]
            read = read_rows(path, pieces, group, region, radius_of, box3)
            data, names = read.data, read.names
            read_facts = {"bytes_read": read.facts.pop("bytes_read"), "region": read.facts}
            box = None  # a region is not periodic: its particles sit at their images beside the box
        n = _checked_columns(path, group, data, names)
        if centre is not None:
            if box is None:
                raise InvalidParameterError(f"{path}: re-centring needs a periodic box (the header has no BoxSize)")
            data["coordinates"] = _recentred(data["coordinates"], centre, float(box[0]))
        framing = None if region is None else region.box
        if physical:
            if not comoving:
                raise InvalidParameterError(f"{path}: physical units apply to cosmological runs; this one is not")
            units = _to_physical(path, data, units, a, h_param)
            box = None if box is None else box * a / h_param
            framing = None if framing is None else framing * (a / h_param)
        datasets = {"positions": f"{group}/{names['coordinates']}"}
        if "particleids" in names:
            datasets["ids"] = f"{group}/{names['particleids']}"
        masses = _masses(path, header, data, names, group, index, n, datasets)
        density_key = next((k for k in ("densities", "density") if k in data), None)
        densities = None if density_key is None else data[density_key]
        if density_key is not None:
            datasets["densities"] = f"{group}/{names[density_key]}"
        h_key = next((k for k in ("smoothinglength", "smoothinglengths") if k in data), None)
        meta = {"format": "swift" if swift else "gadget-hdf5", "parts_in_file": present, **read_facts}
        cells = h_key is None and densities is not None  # moving-mesh cells (Arepo): generators, m and ρ
        if h_key is not None:
            support = data[h_key] if factor == 1.0 else factor * np.asarray(data[h_key], dtype=np.float64)
            datasets["support"] = f"{group}/{names[h_key]} (× {factor:g})"
        elif cells:
            support, volumes = None, _cell_volumes(path, masses, densities, datasets)
        else:
            support, convention = None, "from the nearest neighbours"
        attributes = {k: v for k, v in data.items() if k not in _SKIP and _per_particle(v, n)}
        _derive_temperature(attributes, units, meta)
        redshift = _number(path, header, "Redshift", default=0.0)
        if cells:  # how the run bounded its mesh: walls, or the box (periodic) or the cells' own extent
            config = h5["Config"].attrs if "Config" in h5 else {}
            boundary = "reflective" if any(k.startswith("REFLECTIVE_") for k in config) else None
            meta.update(redshift=redshift, part=part)
            if asked_kernel:  # the kernel the cells take when drawn as SPH particles (fields.convert)
                meta["sph_kernel"] = kernel
            return _framed(_voronoi_cells(path, data["coordinates"], volumes, masses, densities, attributes, field,
                                          units, box, boundary, meta, datasets), framing)  # fmt: skip
        meta.update(support_convention=convention, redshift=redshift)
    particles = SphField(
        data["coordinates"],
        support,
        masses,
        attributes=attributes,
        densities=densities,
        kernel=kernel,
        field=field,
        units=units,
        length_units=units["length"],
        box=box,
        part=part,
        source=str(path),
        meta=meta,
        ids=data.get("particleids"),
        datasets=datasets,
        check_support=rows is None,
    )
    return _framed(particles, framing)


def snapshot_rows(path: Path, part: str | None = None) -> int:
    """Particles of ``part`` (default gas, as the reader chooses) in a SWIFT/Gadget/Arepo HDF5 snapshot, over
    all its pieces: what a distributed read splits into shares."""
    import h5py

    asked = part
    part, index = part_index(part)
    with h5py.File(path, "r") as h5:
        _, _, group = _particle_group(path, h5, asked, part, index)
        pieces = _snapshot_pieces(path, h5["Header"].attrs)
        return sum(_piece_count(p, group) for p in pieces) if pieces else particle_rows(path, h5, group)


def _framed(field, framing):
    """``field`` with the box an automatic camera frames set to the region read (``None``: its own)."""
    field.framing = framing
    return field


def _selection_radius(path: Path, h5, header, group: str, index: int, factor: float, box) -> RadiusOf:
    """How far from a region a particle of ``group`` may lie and still be read (:mod:`.region`): its kernel
    support (× ``factor``, the code's convention); for moving-mesh cells :data:`~.region.CELL_MARGIN` cell
    radii from V = m / ρ; for particles without smoothing lengths, whose supports come from their
    neighbours, twice the radius holding :data:`~fieldscope.sph.smoothing.N_NGB` particles at the mean
    density of the periodic box."""
    import h5py

    from ..sph.smoothing import N_NGB

    g = h5[group]
    if not isinstance(g, h5py.Group):
        raise DataError(f"{path}: {group} is not a group of datasets")
    keys = {name.lower() for name in g}
    h_key = next((k for k in ("smoothinglength", "smoothinglengths") if k in keys), None)
    density_key = next((k for k in ("densities", "density") if k in keys), None)
    if h_key is not None:
        return lambda read, a, b: factor * np.asarray(read(h_key, a, b), dtype=np.float64).ravel()
    if density_key is not None:
        table = _numbers(path, header["MassTable"], "Header/MassTable") if "MassTable" in header else np.zeros(6)
        fixed = float(table[index]) if index < len(table) else 0.0

        def cell_radius(read, a, b):
            m = np.asarray(read("masses", a, b), dtype=np.float64).ravel() if "masses" in keys else fixed
            rho = np.asarray(read(density_key, a, b), dtype=np.float64).ravel()
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.cbrt(3.0 * m / (4.0 * np.pi * rho))
            return CELL_MARGIN * np.where(np.isfinite(r), r, 0.0)  # bad cells are refused once read

        return cell_radius
    if box is None:
        raise InvalidParameterError(
            f"{path}: a region read of {group}, which has no smoothing lengths, needs a periodic box (BoxSize) "
            "to size its margin"
        )
    total = _total_count(path, header, index, g)
    spacing = float(np.cbrt(np.prod(box) / max(total, 1)))
    margin = 2.0 * spacing * float(np.cbrt(3.0 * N_NGB / (4.0 * np.pi)))
    return lambda read, a, b: np.full(b - a, margin)


def _total_count(path: Path, header, index: int, g) -> int:
    """Particles of type ``index`` in the whole snapshot (``NumPart_Total``, with its high word), or in the
    file when the header has none."""
    if "NumPart_Total" not in header:
        return int(g["Coordinates"].shape[0])
    low = _numbers(path, header["NumPart_Total"], "Header/NumPart_Total")
    high = _numbers(path, header["NumPart_Total_HighWord"], "Header/NumPart_Total_HighWord") if (
        "NumPart_Total_HighWord" in header) else np.zeros_like(low)  # fmt: skip
    return int(low[index] + (high[index] if index < len(high) else 0) * 2**32) if index < len(low) else 0


def _group_columns(path: Path, h5, header, group: str, rows: tuple[int, int] | None = None) -> tuple[dict, dict]:
    """The group's datasets (``data`` and their names in the file, by lower-case key), gathered from every
    piece of a multi-file snapshot in the snapshot's order; with ``rows`` (a, b) only the particles a to b of
    that order (a rank's share, :mod:`fieldscope.distributed`)."""
    pieces = _snapshot_pieces(path, header)
    if pieces:
        data, names = {}, {}
        start = 0
        for piece in pieces:
            count = _piece_count(piece, group)
            if rows is None:
                _append_piece(data, names, piece, group)
            elif rows[0] < start + count and start < rows[1]:
                a, b = max(rows[0], start) - start, min(rows[1], start + count) - start
                _append_piece(data, names, piece, group, (a, b, count))
            start += count
    else:
        n = particle_rows(path, h5, group)
        data, names = _read_group(path, h5, group, None if rows is None else (*_clamped(rows, n), n))
    if "coordinates" not in data:
        raise DataError(f"{path}: {group} has no Coordinates")
    return data, names


def _particle_group(path: Path, h5, asked: str | None, part: str, index: int) -> tuple[str, int, str]:
    """``(part, index, group)`` of the particles to read: the one asked for, or in a file without gas (a
    dark-matter-only run) the first particle type it has; a one-line error listing those present."""
    if asked is None and "PartType0" not in h5:
        part, index = next(((n, i) for n, i in PART_TYPES.items() if f"PartType{i}" in h5), (part, index))
    group = f"PartType{index}"
    if group not in h5:
        have = ", ".join(n for n, i in PART_TYPES.items() if f"PartType{i}" in h5) or "none"
        raise DataError(f"{path}: no {part} particles ({group}); particle types present: {have}")
    return part, index, group


def _masses(path: Path, header, data: dict, names: dict, group: str, index: int, n: int, datasets: dict):
    """Per-particle masses: the group's Masses, or the header's MassTable entry for the type."""
    if "masses" in data:
        datasets["masses"] = f"{group}/{names['masses']}"
        return data["masses"]
    table = _numbers(path, header["MassTable"], "Header/MassTable") if "MassTable" in header else np.zeros(6)
    if index >= len(table) or table[index] == 0:
        raise DataError(f"{path}: {group} has no Masses and MassTable gives none")
    datasets["masses"] = f"Header/MassTable[{index}]"
    return np.full(n, float(table[index]))


def _kernel_convention(h5, kernel: str | None, swift: bool) -> tuple[str, float, str]:
    """The kernel, the factor from the file's smoothing length h to the support H, and its description."""
    if swift:
        kernel = check_kernel(kernel or _swift_kernel(h5))
        factor = swift_support(kernel)
        return kernel, factor, f"SWIFT: H = {factor} h ({kernel})"
    return check_kernel(kernel or "cubic"), SUPPORT["gadget"], "Gadget/Arepo: H = h"


def _derive_temperature(attributes: dict, units: dict, meta: dict) -> None:
    """Temperature from a Gadget-unit internal energy (and electron abundance), when the file has none."""
    u = attributes.get("internalenergy", attributes.get("internalenergies"))
    if u is not None and units["internal_energy"] == "(km/s)^2" and "temperature" not in attributes:
        x_e = attributes.get("electronabundance")
        attributes["temperature"] = temperature(u, x_e if x_e is not None and x_e.ndim == 1 else None)
        units["temperature"] = "K"
        meta["derived"] = ["temperature"]


def _per_particle(values: np.ndarray, n: int) -> bool:
    """Whether a dataset is a drawable per-particle field: numbers, (n,) or (n, k) with k ≥ 1."""
    return values.dtype.kind in "biuf" and values.ndim in (1, 2) and len(values) == n and values.size > 0


def _cell_volumes(path: Path, masses, densities, datasets: dict) -> np.ndarray:
    """Arepo gas cells' volumes V = m / ρ (float64), every density positive."""
    densities = np.asarray(densities, dtype=np.float64)
    bad = int(np.count_nonzero(~(densities > 0)))
    if bad:
        raise DataError(
            f"{path}: {datasets['densities']}: {bad} cells have a density that is not positive "
            "(the cell volume m / ρ needs one)"
        )
    return np.asarray(masses, dtype=np.float64) / densities


def _voronoi_cells(path: Path, positions, volumes, masses, densities, attributes, field, units, box, boundary,
                   meta, datasets) -> VoronoiField:  # fmt: skip
    """Moving-mesh gas as its Voronoi cells, checked like particles (:mod:`fieldscope.fields.particle_checks`):
    the fields are the file's per-cell datasets by canonical name, with ``density`` and ``masses``; the
    Delaunay mesh is built on first use (about 12 s per 10⁶ cells with TetGen, 80 s with Qhull) and kept on disk
    (:mod:`fieldscope.fields.delaunay`)."""
    where = str(path)
    positions, _, masses, densities, _, _ = checks.checked_particles(
        positions, None, masses, densities, None, None, where, "gas", datasets
    )
    fields = {"density": densities, "masses": masses, **checks.checked_attributes(attributes, len(positions), where)}
    return VoronoiField(
        positions,
        volumes,
        fields,
        field=field,
        units={canonical(k): v for k, v in units.items()},
        box=box,
        boundary=boundary,
        source=where,
        meta=meta,
    )


def _snapshot_pieces(path: Path, header) -> list[Path]:
    """Every file of a multi-file snapshot ``name.M.hdf5`` (``NumFilesPerSnapshot`` > 1) in order, or ``[]``."""
    import re

    match = re.fullmatch(r"(.*)\.(\d+)\.(hdf5|h5)", path.name)
    if match is None:
        return []
    count = _number(path, header, "NumFilesPerSnapshot", default=1.0)
    if count != int(count) or not 1 <= count <= MAX_PIECES:
        raise DataError(f"{path}: attribute Header/NumFilesPerSnapshot is {count:g}, not a count of files")
    count = int(count)
    if count <= 1:
        return []
    pieces = [path.with_name(f"{match[1]}.{k}.{match[3]}") for k in range(count)]
    missing = [p.name for p in pieces if not p.exists()]
    if missing:
        shown = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        raise DataError(f"{path}: snapshot of {count} files, but {shown} missing")
    return pieces


def particle_rows(path: Path, h5, group: str) -> int:
    """Particles of ``group`` in one open file (its Coordinates' rows)."""
    if group not in h5 or "Coordinates" not in h5[group]:
        return 0
    shape = h5[group]["Coordinates"].shape
    if shape is None or len(shape) != 2:
        raise DataError(f"{path}: {group}/Coordinates has shape {shape}, expected (N, 3)")
    return int(shape[0])


def _piece_count(path: Path, group: str) -> int:
    import h5py

    try:
        with h5py.File(path, "r") as h5:
            return particle_rows(path, h5, group)
    except OSError as e:
        raise DataError(f"{path}: snapshot piece cannot be read ({reason(e)})") from None


def _clamped(rows: tuple[int, int], n: int) -> tuple[int, int]:
    return max(0, min(rows[0], n)), max(0, min(rows[1], n))


def _append_piece(data: dict, names: dict, path: Path, group: str, rows=None) -> None:
    import h5py

    try:
        with h5py.File(path, "r") as h5:
            if group not in h5:
                return  # a piece may hold no particles of this type
            piece, spelled = _read_group(path, h5, group, rows)
    except OSError as e:
        raise DataError(f"{path}: snapshot piece cannot be read ({reason(e)})") from None
    for key, values in piece.items():
        if key in data:
            if values.shape[1:] != data[key].shape[1:]:
                raise DataError(
                    f"{path}: {group}/{spelled[key]} has shape {values.shape}, other pieces {data[key].shape}"
                )
            values = np.concatenate([data[key], values])
        data[key] = values
    names.update(spelled)


def describe_gadget_hdf5(path: Path) -> dict:
    import h5py

    with h5py.File(path, "r") as h5:
        parts = {}
        for name, i in PART_TYPES.items():
            coordinates = h5.get(f"PartType{i}/Coordinates")
            if isinstance(coordinates, h5py.Dataset) and coordinates.ndim >= 1:
                parts[name] = int(coordinates.shape[0])
    return {"parts": parts}


# --------------------------------------------------------------------------------------- PySPH
def is_pysph(h5) -> bool:
    import h5py

    particles = h5.get("particles")
    return isinstance(particles, h5py.Group) and all(
        isinstance(particles[k], h5py.Group) and isinstance(particles[k].get("arrays"), h5py.Group) for k in particles
    )


def _pysph_array(path: Path, name: str, h5) -> dict:
    """The properties of one PySPH particle array: numbers with one row per particle (x, y, z, h, m at least)."""
    where = f"particles/{name}/arrays"
    props, _ = _read_group(path, h5, where)
    for req in ("x", "y", "z", "h", "m"):
        if req not in props:
            raise DataError(f"{path}: particle array '{name}' has no property '{req}'")
    n = len(checks.numeric_array(props["x"], str(path), f"{where}/x"))
    for req in ("y", "z", "h", "m"):
        checks.numeric_array(props[req], str(path), f"{where}/{req}", n)
    return {k: v for k, v in props.items() if k in ("x", "y", "z", "h", "m") or _per_particle(v, n)}


def read_pysph(
    path: Path, part: str | None = None, field: str | None = None, kernel: str | None = None, **_
) -> SphField:
    """PySPH HDF5 output: ``particles/<array>/arrays/<prop>``; ``part`` = an array name or ``all``.

    The default part is ``fluid`` when present (``gas`` is taken to mean it too). With ``all`` every array
    with particles is read and its position in the file becomes the phase id.
    """
    import h5py

    try:
        h5 = h5py.File(path, "r")
    except OSError as e:
        raise DataError(f"{path}: cannot open HDF5 file ({reason(e)})") from None
    with h5:
        if not is_pysph(h5):
            raise DataError(f"{path}: not a PySPH file (particles/<array>/arrays/<property>)")
        arrays = {k: _pysph_array(path, k, h5) for k in h5["particles"]}
    nonempty = [k for k, a in arrays.items() if len(a["x"]) > 0]
    wanted = (part or "fluid").lower()
    if wanted == "gas":
        wanted = "fluid"
    names = nonempty if wanted == "all" else [k for k in nonempty if k.lower() == wanted]
    if not names:
        raise DataError(f"{path}: no particle array '{part or 'fluid'}' (arrays: {', '.join(nonempty)}, all)")
    chunks = [arrays[name] for name in names]
    # the properties every array has, with the same columns (a phase-less property cannot be drawn for all)
    common = set.intersection(*(set(c) for c in chunks)) - {"x", "y", "z", "gid", "pid", "tag"}
    common = {k for k in common if len({c[k].shape[1:] for c in chunks}) == 1}
    cat = {k: np.concatenate([c[k] for c in chunks]) for k in common}
    positions = np.concatenate([np.stack([c["x"], c["y"], c["z"]], 1) for c in chunks])
    phase = np.concatenate(
        [np.full(len(c["x"]), nonempty.index(name), dtype=np.int32) for name, c in zip(names, chunks, strict=True)]
    )
    kernel = check_kernel(kernel or "cubic")
    densities = cat.pop("rho", None)
    support = SUPPORT["pysph"] * cat.pop("h").astype(np.float64)
    masses = cat.pop("m")
    attributes = {k: v for k, v in cat.items() if v.ndim == 1}
    if {"u", "v", "w"} <= attributes.keys():
        attributes["velocities"] = np.stack([attributes.pop("u"), attributes.pop("v"), attributes.pop("w")], 1)
    if "p" in attributes:
        attributes["pressure"] = attributes.pop("p")
    meta = {
        "format": "pysph",
        "arrays": nonempty,
        "support_convention": "PySPH: H = 2 h",
        "phase_names": {int(nonempty.index(n)): n for n in names},
    }
    where = "particles/" + (names[0] if len(names) == 1 else "*") + "/arrays"
    return SphField(
        positions,
        support,
        masses,
        attributes=attributes,
        densities=densities,
        phase=phase if len(names) > 1 else None,
        kernel=kernel,
        field=field,
        part=wanted,
        source=str(path),
        meta=meta,
        datasets={
            "positions": f"{where}/x, y, z",
            "support": f"{where}/h (× {SUPPORT['pysph']:g})",
            "masses": f"{where}/m",
            "densities": f"{where}/rho",
        },
    )

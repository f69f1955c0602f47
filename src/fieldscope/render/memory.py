"""What a render needs in memory beyond its field, from the data structures it builds: checked against
the device's free memory before anything is prepared, so a render that would not fit is refused in one line
naming the bytes (:func:`check_memory`) instead of failing half-way. On the host, a memory budget
(:data:`BUDGET_VARIABLE`) caps the process's resident memory: under MPI each rank's.

Bytes per particle (float32 device arrays; measured peaks in ``benchmarks/bench_e2e.py``):

* SPH projection (:mod:`.integrators.sph_projection_inputs`): image-plane positions relative to the field's
  centre (12) and supports (4) kept per field, the weights (4), and per render the projected positions (12)
  and weights (4): :data:`PROJECTION_BYTES` = 36, for each particle and each periodic image (about a quarter
  more particles in a box whose supports reach its faces), plus the pyramid's lattices, one copy per scatter
  group on the CPU.
* Cell-table walk (stochastic and exact DVR, :mod:`fieldscope.sph.cellgrid`), from the tables' plan (their
  cells, known before they are built): per particle its 32-byte record and place in the table
  (:data:`CELL_PARTICLE_BYTES`), per cell its start, near-cell bit and rank, and at most an importance and a
  typical value (:data:`CELL_BYTES`); while a level is placed, its particles' indices, table coordinates,
  cell ids, shuffle keys and permutation (:data:`CELL_BUILD_BYTES`) and every particle's level.
* Resampling (:mod:`fieldscope.resample.sph_grid`): the voxel pyramid (float32, its conserving margins
  included), one copy per scatter group on the CPU as for projections, and the grid cut out of it (4 per
  voxel); per particle its grid coordinates, support, weight and place on the space-filling curve
  (:data:`~fieldscope.resample.sph_grid.PARTICLE_BYTES`).
"""

from __future__ import annotations

import os

import numpy as np
import warp as wp

from ..errors import InvalidParameterError, ResourceError

#: Bytes per particle (and per periodic image) of an SPH projection.
PROJECTION_BYTES = 36
#: Share of extra periodic images assumed for a periodic box before they are counted.
IMAGE_SHARE = 0.25
#: Bytes per particle of the cell tables the stochastic and exact DVR walk: record (32) and order (4).
CELL_PARTICLE_BYTES = 36
#: Bytes per cell: start (4), near-cell bit and rank (1/4), importance and typical value (12, at most).
CELL_BYTES = 16.25
#: Bytes per particle of the level being placed: indices (8), table coordinates (12), cell ids (8), shuffle
#: keys (8), their sort (16) and the permutation (8); per cell of it, its counts and their sums (16) and the
#: near-cell masks and list (2 + 12 at most).
CELL_BUILD_BYTES = 60
CELL_BUILD_CELL_BYTES = 30


def lattice_bytes(width: int, height: int, device: str) -> int:
    """The projection pyramid's lattices (4/3 of the margined image, float32), per
    :func:`fieldscope.device.scatter_copies`, and the two scratch images its refinement alternates between."""
    from ..device import scatter_copies
    from ..sph.pyramid import MARGIN

    image = (width + 2 * MARGIN) * (height + 2 * MARGIN)
    return 4 * (image * 4 // 3) * scatter_copies(device) + 2 * 4 * image


def projection_bytes(field, width: int, height: int, device: str) -> int:
    """Bytes an SPH projection of ``field`` allocates beyond the field's arrays."""
    n = len(field.positions)
    images = IMAGE_SHARE * n if field.periodic else 0.0
    return int(PROJECTION_BYTES * (n + images)) + lattice_bytes(width, height, device)


def cell_table_bytes(field, axis: int = 0) -> int:
    """Bytes the cell tables (rows along world axis ``axis``) of the stochastic (and exact) DVR of ``field``
    allocate at their peak: while the largest level is placed, or once the records are written."""
    from ..sph.cellgrid import cell_table_plan

    n = len(field.positions)
    plan = cell_table_plan(field, axis)
    level_cells = [int(np.prod(shape[1])) + 1 for _, _, shape in plan]
    cells = sum(level_cells)
    counts = [count for _, count, _ in plan]
    placing = max(CELL_BUILD_BYTES * m + CELL_BUILD_CELL_BYTES * c for m, c in zip(counts, level_cells, strict=True))
    build = 4 * n + 4 * cells + 2 * n + placing
    return int(max(build, CELL_PARTICLE_BYTES * n + CELL_BYTES * cells))


#: The environment setting that caps a process's host memory (``--memory-budget`` sets it): bytes, or a
#: number with a K, M, G or T suffix (binary: 2.5G is 2.5 × 2³⁰ bytes). Under MPI it is each rank's budget:
#: data one rank cannot hold then renders over enough ranks (:mod:`fieldscope.distributed`).
BUDGET_VARIABLE = "FIELDSCOPE_MEMORY_BUDGET"

_UNITS = {"": 1, "B": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}


def parse_size(text: str) -> int:
    """Bytes from ``2.5G``, ``800M``, ``4096`` or ``3 GiB`` (binary units); a one-line error otherwise."""
    import re

    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([KMGT]?)(?:I?B)?\s*", str(text).upper())
    if m is None or float(m.group(1)) <= 0:
        raise InvalidParameterError(f"memory size {str(text)!r} is not a positive size such as 2.5G, 800M or 4096")
    return int(float(m.group(1)) * _UNITS[m.group(2)])


def memory_budget() -> int | None:
    """The host memory budget in bytes (:data:`BUDGET_VARIABLE`), or ``None`` where none is set."""
    text = os.environ.get(BUDGET_VARIABLE, "").strip()
    if not text:
        return None
    try:
        return parse_size(text)
    except InvalidParameterError as e:
        raise InvalidParameterError(f"{BUDGET_VARIABLE}: {e}") from None


def check_memory(need: int, device: str, what: str) -> None:
    """Refuse an allocation of ``need`` bytes that would not fit on ``device`` (on the host: in the memory
    available and in what the memory budget leaves beside what this process already holds)."""
    limit = available_bytes(device)
    if need > limit:
        budget = memory_budget() if device == "cpu" else None
        if budget is not None and limit < _free_host_bytes():
            where = f"left of the memory budget {BUDGET_VARIABLE}={os.environ[BUDGET_VARIABLE]}"
            hint = " (more MPI ranks split the data: mpirun -n N fieldscope ...)"
        else:
            where, hint = "free", ""
        raise ResourceError(
            f"{what} needs {need:,} bytes = {_size(need)} on {device}, only {_size(limit)} {where}{hint}"
        )


def _size(n: int) -> str:
    """Bytes as a person reads them: GiB from 1 GiB, MiB below."""
    return f"{n / 2**30:.1f} GiB" if n >= 1 << 30 else f"{n / 2**20:.1f} MiB"


def _free_host_bytes() -> int:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:  # pragma: no cover - non-Linux
        pass
    return 8 << 30


def _resident_bytes() -> int:
    """This process's resident memory now (bytes)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):  # pragma: no cover - non-Linux
        return 0


def available_bytes(device: str) -> int:
    if device == "cpu":
        free = _free_host_bytes()
        budget = memory_budget()
        return free if budget is None else max(0, min(free, budget - _resident_bytes()))
    return int(wp.get_device(device).free_memory)


#: Arrays at least this large (bytes) get pages of their own from the kernel (glibc's ``M_MMAP_THRESHOLD``).
OWN_PAGES_FROM = 1 << 20


def return_freed_memory() -> None:
    """Make large arrays go back to the kernel when they are freed, so this process's resident memory (what
    the budget counts, what a rank holds) is what it still uses.

    glibc otherwise raises its mmap threshold each time a large block is freed (up to 32 MiB), after which
    arrays of that size come from the heap and stay resident once freed: a snapshot's temporaries (a read's
    buffers, an exchange's messages) would inflate the peak of every later stage. Fixing the threshold turns
    that off (glibc's ``mallopt``); elsewhere (not glibc) nothing changes. A process-wide setting: the command
    line and the MPI ranks of ``fs.render(comm=...)`` set it, a plain import does not."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        mallopt = libc.mallopt if libc is not None else None
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        return
    if mallopt is not None:
        mallopt(-3, OWN_PAGES_FROM)  # M_MMAP_THRESHOLD

"""A snapshot read over the ranks: each reads about 1/N of the particles, they go to their domain's owner
with ghosts (:mod:`.exchange`), and each rank's field gets the statistics of the whole (:mod:`.statistics`)
so every rank resolves the scene a one-rank render would.

Read this way: SWIFT, Gadget and Arepo HDF5 gas particles with smoothing lengths and densities, without
phases or a region, whose smoothing lengths are real (the check one process makes, made over the ranks:
placeholder supports are computed from the nearest neighbours of the whole, so such a file is read whole).
In a periodic box a ghost is a particle whose support or one of its periodic images reaches the rank's box;
it keeps its place in the box, and the rank's field (periodic too) makes the images. Anything else is read
whole by every rank (:func:`load` returns ``None``), for now: summed densities need their own exchange.
"""

from __future__ import annotations

import time

import numpy as np

from .decompose import Node, decompose
from .exchange import destinations, exchange, owners, share
from .statistics import median, percentile

#: Positions each rank contributes, at most, to the sample the tree's medians come from (over all ranks).
SAMPLE = 1_000_000


def load(comm, source, ghosts: bool = True, step=None) -> tuple[object, Node] | None:
    """The rank's field (its domain's particles and their ghosts) and the tree, or ``None`` where ``source``
    is not read in shares (every rank then reads it whole).

    ``step`` (a function of the whole's median support, giving the ray step in field units; default: the
    largest a preset resolves, :func:`ray_step`) sets how far past their supports ghosts are taken
    (:func:`~fieldscope.distributed.exchange.destinations`). ``ghosts=False`` keeps only the particles a rank
    owns: the negative control of the tests, whose images then show the domains' seams. The field's
    ``meta`` holds ``bytes_read`` (all ranks), ``rank_bytes_read`` (this rank's share of the datasets) and
    ``rank_stages``, this rank's seconds reading its share (``read``), finding which ranks its particles go
    to (``ghosts``) and the rest of the redistribution (the tree, the exchange)."""
    from mpi4py import MPI

    from ..io import _particle_reader, sph_formats, split_dataset_path

    if source.path is None or source.region is not None or set(source.options) - {"kernel", "physical"}:
        return None
    path, _ = split_dataset_path(source.path)
    if not path.is_file() or _particle_reader(path) is not sph_formats.read_gadget_hdf5:  # the whole read says why
        return None
    t_read = time.perf_counter()
    n = sph_formats.snapshot_rows(path, source.part)
    options = dict(source.options)
    mine = sph_formats.read_gadget_hdf5(
        path, part=source.part, field=source.field, rows=share(n, comm.rank, comm.size), **options
    )
    t_exchange = time.perf_counter()
    suitable = mine.kind == "sph" and mine.densities is not None and mine.phase is None
    if not comm.allreduce(bool(suitable), op=MPI.LAND):
        return None
    # Periodic when every rank's share lies in the box (a cut-out stored with a BoxSize is not).
    box = mine.box if comm.allreduce(bool(mine.periodic), op=MPI.LAND) else None
    lo, hi = np.empty(3), np.empty(3)
    comm.Allreduce(np.ascontiguousarray(mine.bounds[0], np.float64), lo, op=MPI.MIN)
    comm.Allreduce(np.ascontiguousarray(mine.bounds[1], np.float64), hi, op=MPI.MAX)
    stride = max(1, n // SAMPLE)
    tree = decompose(
        np.concatenate(comm.allgather(np.asarray(mine.positions[::stride], np.float64))), [lo, hi], comm.size
    )
    questions = _support_questions(comm, n, share(n, comm.rank, comm.size), mine.positions, mine.support)
    t_ghosts = time.perf_counter()
    if ghosts:
        whole_median = median(comm, np.asarray(mine.support, np.float64))
        reach = (step or ray_step)(whole_median)
        index, rank = destinations(tree, mine.positions, mine.support, box, reach=reach)
    else:
        index, rank = np.arange(len(mine.positions)), owners(tree, mine.positions)
    arrays = {"positions": mine.positions, "support": mine.support, "masses": mine.masses, "densities": mine.densities}
    arrays.update({f"attribute {k}": v for k, v in mine.attributes.items()})
    if mine.ids is not None:
        arrays["ids"] = mine.ids
    t_send = time.perf_counter()
    kind = type(mine)
    described = dict(
        kernel=mine.kernel, field=mine.name, units=mine.field_units, length_units=mine.length_units,
        part=mine.part, source=mine.source,
    )  # fmt: skip
    read = mine.meta.get("bytes_read", 0)
    meta = {**mine.meta, "bytes_read": comm.allreduce(read), "rank_bytes_read": read}
    del mine  # the share's arrays now live in ``arrays`` alone: each is freed once the exchange sends it
    got = exchange(comm, arrays, index, rank)
    if not _supports_stand(comm, questions, got["positions"][owners(tree, got["positions"]) == comm.rank]):
        return None  # placeholders: the neighbours' supports are computed from the whole, by every rank
    meta["rank_stages"] = {
        "read": t_exchange - t_read,
        "ghosts": t_send - t_ghosts,
        "redistribute": (t_ghosts - t_exchange) + (time.perf_counter() - t_send),
    }
    field = kind(
        got.pop("positions"),
        got.pop("support"),
        got.pop("masses"),
        attributes={k.removeprefix("attribute "): v for k, v in got.items() if k.startswith("attribute ")},
        densities=got["densities"],
        box=box,
        meta=meta,
        ids=got.get("ids"),
        check_support=False,
        **described,
    )
    _take_global_statistics(comm, field, tree, np.stack([lo, hi]))
    return field, tree


def _support_questions(comm, n: int, rows, positions, support):
    """The particles the smoothing-length check asks about (:func:`fieldscope.sph.smoothing.sample_rows`, as
    one process would), gathered from the shares holding them: ``(queries, radii, corner)``, or ``None``
    where the check does not apply (too few particles to judge)."""
    from mpi4py import MPI

    from ..arrays import column_range
    from ..sph.smoothing import N_NGB, sample_rows

    if n <= 2 * N_NGB:
        return None
    idx = sample_rows(n)
    mine = idx[(idx >= rows[0]) & (idx < rows[1])] - rows[0]
    parts = comm.allgather((np.asarray(positions[mine]), np.asarray(support[mine], np.float64)))
    corner = np.empty(3)
    comm.Allreduce(np.ascontiguousarray(column_range(positions)[0], np.float64), corner, op=MPI.MIN)
    return np.concatenate([q for q, _ in parts]), np.concatenate([h for _, h in parts]), corner


def _supports_stand(comm, questions, owned: np.ndarray) -> bool:
    """Whether the file's supports pass :func:`~fieldscope.sph.smoothing.usable_support`'s test as one
    process makes it: every rank counts its own particles within each sampled support, and the counts add
    up to the whole's (each particle is owned once)."""
    from mpi4py import MPI

    from ..sph.smoothing import MIN_MEDIAN_NEIGHBOURS, neighbour_counts

    if questions is None:
        return True
    queries, radii, corner = questions
    counts = neighbour_counts(owned, queries, radii, MIN_MEDIAN_NEIGHBOURS, corner).astype(np.int64)
    total = np.empty_like(counts)
    comm.Allreduce(counts, total, op=MPI.SUM)
    return float(np.median(np.minimum(total, MIN_MEDIAN_NEIGHBOURS))) >= MIN_MEDIAN_NEIGHBOURS


def ray_step(median_support: float, settings=None) -> float:
    """The ray step (field units) a render with ``settings`` (:class:`~fieldscope.scene.RenderSettings`)
    resolves for an SPH field of this median support: its own, or the field's default at the preset with
    the longest step (the largest a preset can give: the renderer need not be resolved yet)."""
    from ..fields.sph import STEP_PER_SUPPORT
    from ..scene import PRESET_STEP

    if settings is not None and settings.step is not None:
        return float(settings.step)
    return STEP_PER_SUPPORT * max(PRESET_STEP.values()) * median_support


def _take_global_statistics(comm, field, tree: Node, bounds: np.ndarray) -> None:
    """Give the rank's field the bounds, view bounds, median support and value percentiles of the whole
    snapshot (from the particles each rank owns), so the scene resolves as a one-rank render's does."""
    owned = owners(tree, field.positions) == comm.rank
    field.bounds = bounds
    support = median(comm, field.support[owned])
    edges = np.array([percentile(comm, field.positions[owned, k], (1.0, 99.0)) for k in range(3)]).T
    view = np.stack([edges[0] - support, edges[1] + support]).astype(np.float64)
    field.prepared("field statistics", ("median support",), lambda: support)
    field.prepared("field statistics", ("view bounds",), lambda: view)
    values = np.asarray(field.sample_values(), dtype=np.float64)[owned]
    cache = field.__dict__.setdefault("_percentiles", {})
    for positive in (False, True):
        v = values[values > 0] if positive else values
        total = comm.allreduce(len(v))
        cache[(field.name, (1.0, 99.0), positive)] = (1.0, 1.0) if total == 0 else percentile(comm, v, (1.0, 99.0))

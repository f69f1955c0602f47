"""A snapshot read over the ranks: each reads about 1/N of the particles, they go to their domain's owner
with ghosts (:mod:`.exchange`), and each rank's field gets the statistics of the whole (:mod:`.statistics`)
so every rank resolves the scene a one-rank render would.

Read this way: SWIFT, Gadget and Arepo HDF5 gas particles with smoothing lengths, without phases or a
region, whose smoothing lengths are real (the check one process makes, made over the ranks: placeholder
supports are computed from the nearest neighbours of the whole, so such a file is read whole). Densities
the file lacks are, as for one process, the summation Σ m W itself where the density is drawn (each rank
sums over what it holds, every particle whose support reaches its box), and summed at each held particle
for the weights of an attribute (:func:`_summed_densities`).
In a periodic box a ghost is a particle whose support or one of its periodic images reaches the rank's box;
it keeps its place in the box, and the rank's field (periodic too) makes the images. Arepo's Voronoi cells
in a periodic or reflective box are read this way too (:func:`_cells`), and dark matter drawn as a
phase-space sheet by its Lagrangian blocks (:mod:`.sheets`). Anything else is read whole by
every rank (:func:`load` returns ``None``), for now: a cutout's edge cells reach its walls.
"""

from __future__ import annotations

import functools
import time

import numpy as np

from .decompose import SAMPLE, Node, decompose
from .exchange import destinations, exchange, owners, share
from .sheets import SHEET_RENDERERS, sheet_shares
from .statistics import median, percentile

#: The renderers a rank's domain and ghosts suffice for, by field kind: they draw the particles or cells
#: themselves. A resampled grid's deposit reaches further, stochastic draws depend on which particles a
#: rank holds, and the SPH proxy of cells needs their neighbours' supports: those read the whole.
SHARED_RENDERERS = {"sph": {"exact"}, "voronoi": {"voronoi-walk", "voronoi-nearest", "voronoi-linear"}}

#: Modes whose colour range the composite image sets (:func:`fieldscope.distributed.run.render`).
IMAGE_RANGED = ("projection", "mip")

#: How far a ghost cell reaches, in its reaches of the mesh's own image band (IMAGE_MARGIN cell radii,
#: :data:`fieldscope.fields.voronoi.IMAGE_MARGIN`): two, so every cell that meets a box is there with its
#: neighbours, whose gradients the linear reconstruction takes.
CELL_REACH = 2.0


def load(
    comm, source, ghosts: bool = True, step=None, renderer: str | None = None, mode: str = "dvr"
) -> tuple[object, Node] | None:
    """The rank's field (its domain's particles and their ghosts) and the tree, or ``None`` where ``source``
    is not read in shares (every rank then reads it whole).

    ``step`` (a function of the whole's default ray step, giving the ray step in field units; default: the
    largest a preset resolves, :func:`ray_step`) sets how far past their supports ghosts are taken
    (:func:`~fieldscope.distributed.exchange.destinations`). ``ghosts=False`` keeps only the particles a rank
    owns: the negative control of the tests, whose images then show the domains' seams. The field's
    ``meta`` holds ``bytes_read`` (all ranks), ``rank_bytes_read`` (this rank's share of the datasets) and
    ``rank_stages``, this rank's seconds reading its share (``read``), finding which ranks its particles go
    to (``ghosts``) and the rest of the redistribution (the tree, the exchange). ``renderer`` (default: the
    kind's for ``mode``) must be one of :data:`SHARED_RENDERERS`."""
    from mpi4py import MPI

    from ..io import _particle_reader, sph_formats, split_dataset_path

    if source.path is None or source.region is not None or set(source.options) - {"kernel", "physical", "lagrangian"}:
        return None
    path, _ = split_dataset_path(source.path)
    if not path.is_file() or _particle_reader(path) is not sph_formats.read_gadget_hdf5:  # the whole read says why
        return None
    sheet = renderer in SHEET_RENDERERS
    if sheet and source.field not in (None, "density"):
        return None  # the stream count's sample is a column pass over the whole sheet
    part = source.part or ("dm" if sheet else None)  # a sheet renderer's part (Renderer.part)
    t_read = time.perf_counter()
    n = sph_formats.snapshot_rows(path, part)
    rows = share(n, comm.rank, comm.size)
    field = None if sheet else source.field
    mine = sph_formats.read_gadget_hdf5(path, part=part, field=field, rows=rows, **source.options)
    t_exchange = time.perf_counter()
    if sheet:
        return sheet_shares(comm, mine, n, _share_meta(comm, mine), functools.partial(_stages, t_read, t_exchange))
    suitable = _draws_shares(mine, renderer, mode) and (mine.kind == "voronoi" or mine.phase is None)
    if not comm.allreduce(bool(suitable), op=MPI.LAND):
        return None
    if mine.kind == "voronoi":
        return _cells(comm, mine, n, rows, step, ghosts, t_read, t_exchange)
    if mine.support is None or not _supports_stand(comm, n, rows, mine.positions, mine.support):
        return None  # placeholders: the neighbours' supports are computed from the whole, by every rank
    # Periodic when every rank's share lies in the box (a cut-out stored with a BoxSize is not).
    box = mine.box if comm.allreduce(bool(mine.periodic), op=MPI.LAND) else None
    lo, hi = np.empty(3), np.empty(3)
    comm.Allreduce(np.ascontiguousarray(mine.bounds[0], np.float64), lo, op=MPI.MIN)
    comm.Allreduce(np.ascontiguousarray(mine.bounds[1], np.float64), hi, op=MPI.MAX)
    stride = max(1, n // SAMPLE)
    tree = decompose(
        np.concatenate(comm.allgather(np.asarray(mine.positions[::stride], np.float64))), [lo, hi], comm.size
    )
    t_ghosts = time.perf_counter()
    whole_median = median(comm, np.asarray(mine.support, np.float64))  # of the shares: the whole's
    if ghosts:
        from ..fields.sph import STEP_PER_SUPPORT

        reach = (step or ray_step)(STEP_PER_SUPPORT * whole_median)  # SphField.default_step of the whole
        index, rank = destinations(tree, mine.positions, mine.support, box, reach=reach)
    else:
        index, rank = np.arange(len(mine.positions)), owners(tree, mine.positions)
    arrays = _packed(mine, {"positions": mine.positions, "support": mine.support, "masses": mine.masses})
    summed = mine.densities is None  # the file has none: each rank sums its own (:func:`_summed_densities`)
    if summed:
        arrays["row"] = rows[0] + np.arange(len(mine.positions), dtype=np.int64)
    else:
        arrays["densities"] = mine.densities
    if mine.ids is not None:
        arrays["ids"] = mine.ids
    t_send = time.perf_counter()
    kind = type(mine)
    described = dict(
        kernel=mine.kernel, field=mine.name, units=mine.field_units, length_units=mine.length_units,
        part=mine.part, source=mine.source,
    )  # fmt: skip
    meta = _share_meta(comm, mine)
    del mine  # the share's arrays now live in ``arrays`` alone: each is freed once the exchange sends it
    got = exchange(comm, arrays, index, rank)
    if summed and described["field"] != "density":  # an attribute's weights m / ρ need every held particle's ρ
        got["densities"] = _summed_densities(comm, tree, got, box, described["kernel"], reach if ghosts else None)
    meta["rank_stages"] = _stages(t_read, t_exchange, t_ghosts, t_send)
    row = got.pop("row", None)
    field = kind(
        got.pop("positions"),
        got.pop("support"),
        got.pop("masses"),
        attributes=_unpacked(got),
        densities=got.get("densities"),
        box=box,
        meta=meta,
        ids=got.get("ids"),
        check_support=False,
        **described,
    )
    values = None
    if summed and field.name == "density":
        # The summation at the owned particles of the whole's sample, where the colour range comes from it
        # (a projection's and a MIP's come from the composite image: as one process, none is summed).
        values = np.zeros(0) if mode in IMAGE_RANGED else _sampled_sums(comm, field, tree, n, row)
    _take_global_statistics(comm, field, tree, np.stack([lo, hi]), whole_median, values)
    return field, tree


def _sampled_sums(comm, field, tree: Node, n: int, row: np.ndarray) -> np.ndarray:
    """The summation densities at the particles this rank owns of the sample one process takes its colour
    range from (:func:`_density_sample`; file ``row`` of each held particle)."""
    from .. import device as devices

    chosen = (owners(tree, field.positions) == comm.rank) & _density_sample(n, row)
    return field.summed_densities_at(field.positions[chosen], devices.render_device())


def _summed_densities(comm, tree: Node, got: dict, box, kernel: str, reach: float | None) -> np.ndarray:
    """SPH summation densities ρ_i = Σ_j m_j W(|x_i − x_j|, H_j) of a rank's particles (``got``, with their
    file ``row``), as one process sums them over the whole file: at the particles the rank owns, its own sum
    (every particle whose support reaches an owned one is held: a ghost is any particle whose support meets
    the box); at its ghosts, their owners' sums, sent back along the routes the particles took (a second
    exchange, matched by file row). ``reach`` is the ghosts' (:func:`destinations`), ``None`` where the rank
    holds none (the negative control): its own sums then stand everywhere."""
    from .. import device as devices
    from ..fields.sph import SphField

    held = SphField(got["positions"], got["support"], got["masses"], box=box, kernel=kernel, check_support=False)
    rho = np.asarray(held.summed_densities(devices.render_device()), dtype=np.float32)
    del held
    if reach is None:
        return rho
    mine = np.flatnonzero(owners(tree, got["positions"]) == comm.rank)
    index, rank = destinations(tree, got["positions"][mine], got["support"][mine], box, reach=reach)
    away = rank != comm.rank
    back = exchange(comm, {"row": got["row"][mine], "rho": rho[mine]}, index[away], rank[away])
    order = np.argsort(got["row"])
    at = order[np.searchsorted(got["row"], back["row"], sorter=order)]
    rho[at] = back["rho"]
    if len(at) != len(got["row"]) - len(mine):  # every ghost's density comes from its owner, once
        raise AssertionError(f"rank {comm.rank}: {len(at)} ghost densities for {len(got['row']) - len(mine)} ghosts")
    return rho


def _density_sample(n: int, row: np.ndarray) -> np.ndarray:
    """Which of a rank's particles (file ``row``) are in the sample a one-process field of ``n`` summed
    densities takes its colour range from (:meth:`~fieldscope.fields.sph.SphField.sample_index`)."""
    from ..fields.sph import DENSITY_SAMPLE, density_sample_rows

    if n <= DENSITY_SAMPLE:
        return np.ones(len(row), bool)
    return np.isin(row, density_sample_rows(n))


def _packed(field, arrays: dict) -> dict:
    """``arrays`` and the field's attributes, under names the exchange keeps apart (:func:`_unpacked`)."""
    return {**arrays, **{f"attribute {k}": v for k, v in field.attributes.items()}}


def _unpacked(got: dict) -> dict:
    """The attributes :func:`_packed` sent, by their own names."""
    return {k.removeprefix("attribute "): v for k, v in got.items() if k.startswith("attribute ")}


def _share_meta(comm, field) -> dict:
    """A share's ``meta`` with the bytes all ranks read and this rank's own."""
    read = field.meta.get("bytes_read", 0)
    return {**field.meta, "bytes_read": comm.allreduce(read), "rank_bytes_read": read}


def _stages(t_read: float, t_exchange: float, t_ghosts: float, t_send: float) -> dict:
    """A rank's seconds reading its share, finding its particles' ranks, and the rest of the redistribution."""
    return {
        "read": t_exchange - t_read,
        "ghosts": t_send - t_ghosts,
        "redistribute": (t_ghosts - t_exchange) + (time.perf_counter() - t_send),
    }


def _draws_shares(field, renderer: str | None, mode: str) -> bool:
    """Whether ``renderer`` (or the default for the field's kind and ``mode``) is one of
    :data:`SHARED_RENDERERS` for this field's kind."""
    from ..errors import InvalidParameterError
    from ..render import renderers

    if renderer is None:
        try:
            renderer = renderers.default_for(field.kind, mode).name
        except InvalidParameterError:
            return False  # the whole read says why
    return renderer in SHARED_RENDERERS.get(field.kind, ())


def _cells(comm, mine, n: int, rows, step, ghosts: bool, t_read: float, t_exchange: float):
    """:func:`load` for Voronoi cells in a periodic or reflective box: each rank's domain and the cells its
    mesh needs there, in the whole's box, with the whole's statistics; each rank builds the mesh of its cells.
    ``None`` for a cutout (read whole).

    Which cells: as the one-process mesh takes a cell to reach :data:`~fieldscope.fields.voronoi.IMAGE_MARGIN`
    radii (r = (3V / 4π)^⅓) from its generator, first every cell within :data:`CELL_REACH` such reaches of the
    box (the cells inside it, with their neighbours' neighbours); then, for each owned cell whose own reach
    leaves the box, every generator within twice its reach (its neighbours' generators lie on the spheres
    through its cell's corners): a small cell beside a large one outside is sent by the second."""
    from ..fields.voronoi import IMAGE_MARGIN, VoronoiField

    radius = (3.0 * mine.volumes / (4.0 * np.pi)) ** (1.0 / 3.0)
    boundary = mine.boundary
    if boundary != "reflective":  # periodic when the cells of all the shares fill the box
        filled = comm.allreduce(float(mine.volumes.sum()))
        fills = mine.box is not None and abs(filled / np.prod(mine.box) - 1.0) < 1e-3
        boundary = "periodic" if fills else "cutout"
    if boundary == "cutout":
        # A cutout's edge cells reach to its walls, far past what their volumes say: which generators a
        # box needs is not known before the mesh, so every rank reads the cells whole.
        return None
    domain = np.stack([np.zeros(3), np.asarray(mine.box, np.float64) * np.ones(3)])
    stride = max(1, n // SAMPLE)
    tree = decompose(np.concatenate(comm.allgather(mine.positions[::stride])), domain, comm.size)
    t_ghosts = time.perf_counter()
    box = domain[1] if boundary == "periodic" else None
    whole_spacing = median(comm, mine.volumes) ** (1.0 / 3.0)  # of the shares: the whole's
    if ghosts:
        reach = (step or ray_step)(0.25 * whole_spacing)  # VoronoiField.default_step of the whole
        index, rank = destinations(tree, mine.positions, CELL_REACH * IMAGE_MARGIN * radius, box, reach=reach)
    else:
        index, rank = np.arange(len(mine.positions)), owners(tree, mine.positions)
    t_send = time.perf_counter()
    row = rows[0] + np.arange(len(mine.positions))
    arrays = _packed(mine, {"positions": mine.positions, "volumes": mine.volumes, "row": row})
    described = dict(field=mine.name, units=mine.field_units, box=mine.box, source=mine.source)
    meta = _share_meta(comm, mine)
    del mine, radius
    got = exchange(comm, arrays, index, rank)
    if ghosts:
        got = _with_neighbours(comm, tree, got, box, IMAGE_MARGIN)
    meta["rank_stages"] = _stages(t_read, t_exchange, t_ghosts, t_send)
    field = VoronoiField(
        got["positions"], got["volumes"], _unpacked(got), boundary=boundary, meta=meta, domain=domain, **described
    )
    _take_cell_statistics(comm, field, tree, whole_spacing)
    return field, tree


def _with_neighbours(comm, tree: Node, got: dict, box, margin: float) -> dict:
    """``got`` (a rank's cells, with their file ``row``) and the generators of the other ranks within twice
    the reach (``margin`` radii) of each of its owned cells whose reach leaves its box, each cell once."""
    from scipy.spatial import cKDTree

    x = got["positions"]
    reach = 2.0 * margin * (3.0 * got["volumes"] / (4.0 * np.pi)) ** (1.0 / 3.0)
    owned = owners(tree, x) == comm.rank
    leaf = tree.leaf(comm.rank)
    inside = np.all((x - reach[:, None] >= leaf.lo) & (x + reach[:, None] <= leaf.hi), axis=1)
    asking = owned & ~inside
    spheres = comm.allgather((x[asking], reach[asking]))
    mine = np.flatnonzero(owned)
    # Each rank answers from the cells it owns (each cell is owned once): a sphere query, periodic in a box.
    points = x[mine] if box is None else np.mod(x[mine], box)
    search = cKDTree(points, boxsize=None if box is None else box)
    index, rank = [], []
    for q, (centres, radii) in enumerate(spheres):
        if q == comm.rank or not len(centres):
            continue
        hits = search.query_ball_point(centres if box is None else np.mod(centres, box), radii, return_sorted=False)
        found = np.unique(np.concatenate([np.asarray(h, np.int64) for h in hits])) if len(hits) else []
        index.append(mine[np.asarray(found, np.int64)])
        rank.append(np.full(len(found), q, np.int32))
    index = np.concatenate(index) if index else np.zeros(0, np.int64)
    rank = np.concatenate(rank) if rank else np.zeros(0, np.int32)
    more = exchange(comm, {k: v for k, v in got.items()}, index, rank)
    both = {k: np.concatenate([got[k], more[k]]) for k in got}
    _, first = np.unique(both["row"], return_index=True)
    keep = np.sort(first)  # each cell once, in the order received
    return {k: v[keep] for k, v in both.items()}


def _take_cell_statistics(comm, field, tree: Node, spacing: float) -> None:
    """Give the rank's cells the whole's median ``spacing`` and value percentiles (from the cells each rank
    owns), so every rank resolves the scene as one process does (the bounds, which an automatic camera
    frames, are the box)."""
    owned = owners(tree, field.positions) == comm.rank
    field.prepared("field statistics", ("median spacing",), lambda: spacing)
    _take_percentiles(comm, field, np.asarray(field.sample_values(), dtype=np.float64)[owned])


def _take_percentiles(comm, field, values: np.ndarray) -> None:
    """The 1st and 99th percentiles of the whole's values (all, and the positive ones), as
    :meth:`fieldscope.fields.base.Field.percentiles` keeps them, from each rank's own ``values``."""
    cache = field.__dict__.setdefault("_percentiles", {})
    for positive in (False, True):
        v = values[values > 0] if positive else values
        total = comm.allreduce(len(v))
        cache[(field.name, (1.0, 99.0), positive)] = (1.0, 1.0) if total == 0 else percentile(comm, v, (1.0, 99.0))


def _supports_stand(comm, n: int, rows, positions, support) -> bool:
    """Whether the file's supports pass :func:`~fieldscope.sph.smoothing.usable_support`'s test as one
    process makes it: the same sampled particles (:func:`fieldscope.sph.smoothing.sample_rows`), gathered
    from the shares holding them (``rows``: this rank's), each rank counting its share's particles within
    each sampled support; the shares partition the file, so the counts add up to the whole's."""
    from mpi4py import MPI

    from ..arrays import column_range
    from ..sph.smoothing import MIN_MEDIAN_NEIGHBOURS, N_NGB, neighbour_counts, sample_rows

    if n <= 2 * N_NGB:  # too few particles to judge: the given supports stand
        return True
    idx = sample_rows(n)
    mine = idx[(idx >= rows[0]) & (idx < rows[1])] - rows[0]
    parts = comm.allgather((np.asarray(positions[mine]), np.asarray(support[mine], np.float64)))
    queries, radii = np.concatenate([q for q, _ in parts]), np.concatenate([h for _, h in parts])
    corner = np.empty(3)
    comm.Allreduce(np.ascontiguousarray(column_range(positions)[0], np.float64), corner, op=MPI.MIN)
    counts = neighbour_counts(positions, queries, radii, MIN_MEDIAN_NEIGHBOURS, corner).astype(np.int64)
    total = np.empty_like(counts)
    comm.Allreduce(counts, total, op=MPI.SUM)
    return float(np.median(np.minimum(total, MIN_MEDIAN_NEIGHBOURS))) >= MIN_MEDIAN_NEIGHBOURS


def ray_step(default: float, settings=None) -> float:
    """The ray step (field units) a render with ``settings`` (:class:`~fieldscope.scene.RenderSettings`)
    resolves for a field whose quality-preset default step is ``default``: its own, or the default at the
    preset with the longest step (the largest a preset can give: the renderer need not be resolved yet)."""
    from ..scene import PRESET_STEP

    if settings is not None and settings.step is not None:
        return float(settings.step)
    return max(PRESET_STEP.values()) * default


def _take_global_statistics(comm, field, tree: Node, bounds: np.ndarray, support: float, values=None) -> None:
    """Give the rank's field the bounds, view bounds, median ``support`` and value percentiles of the whole
    snapshot (from the particles each rank owns, or its ``values`` of a sample of them where one process
    takes its values from a sample), so the scene resolves as a one-rank render's does."""
    owned = owners(tree, field.positions) == comm.rank
    field.bounds = bounds
    edges = np.array([percentile(comm, field.positions[owned, k], (1.0, 99.0)) for k in range(3)]).T
    view = np.stack([edges[0] - support, edges[1] + support]).astype(np.float64)
    field.prepared("field statistics", ("median support",), lambda: support)
    field.prepared("field statistics", ("view bounds",), lambda: view)
    if values is None:
        values = np.asarray(field.sample_values(), dtype=np.float64)[owned]
    _take_percentiles(comm, field, values)

"""A render over the ranks of an MPI communicator: decompose, draw each box, composite on rank 0.

Every rank resolves the same scene against the same field, builds the same k-d tree
(:func:`~fieldscope.distributed.decompose.decompose`, from a fixed sample of the field's elements), and draws
its leaf's box as the clip range on the whole data's sample lattice, with early ray termination off (a box
cannot know that the boxes in front of it made a ray opaque). The partial images are composited up the
tree in visibility order, rank 0 ending with the whole (:func:`.composite.tree_reduce`); the colour range
of a projection or MIP is then taken from the composite, as a one-rank render takes it from its image.
Progressive frames are composited one at a time and then averaged (the average of composites, not the
composite of averages).

A renderer whose samples depend on what lies in front of them (the stochastic estimator: p_t = 1 − (1 − T)²
of the transmittance from the eye) :attr:`~fieldscope.render.renderers.base.Renderer.carries` the rays'
state instead: the ranks draw their boxes in turn, front to back, each starting from the state the box in
front left every ray in (:class:`~fieldscope.render.clip.Carry`), so the image is the one-rank image at the
same seed, at the price of the ranks drawing one after another (each still draws only its box).

A snapshot that :func:`fieldscope.distributed.load.load` can read in shares (SPH particles and Voronoi
cells, drawn by one of its ``SHARED_RENDERERS``) is: each rank then holds only its domain's elements and
their ghosts, and a sheet of dark matter by its Lagrangian blocks (:mod:`.sheets`). A grid is cut to each
rank's sub-block (:mod:`.blocks`), a sheet held whole (given, or read whole) to the Lagrangian blocks its
box meets. Other data (placeholder supports, Voronoi cutouts, the demos, a field given) is held whole by
every rank, for now.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import numpy as np

from ..render.clip import Carry, Clip
from . import mpi_max
from .composite import tree_reduce
from .decompose import SAMPLE, Node, decompose
from .exchange import owners

#: The tag of the messages that hand the rays' state from one rank's box to the next.
CARRY_TAG = 17


def field_points(field) -> np.ndarray | None:
    """A fixed sample of the field's element positions, or ``None`` for a grid (split by its box alone)."""
    positions = getattr(field, "positions", None)
    if positions is None:
        return None
    stride = max(1, len(positions) // SAMPLE)
    return np.asarray(positions[::stride], dtype=np.float64)


def tree_of(field, ranks: int) -> Node:
    """The k-d tree of ``ranks`` boxes over the field's bounds."""
    points = field_points(field)
    bounds = np.asarray(field.bounds, dtype=np.float64)
    return decompose(np.zeros((0, 3)) if points is None else points, bounds, ranks)


def split(field, ranks: int) -> list[dict]:
    """How ``field`` would be split over ``ranks`` (``fieldscope info --ranks N``): per rank its box, the
    elements whose centre it owns and, for particles, its ghosts (those outside whose support, or a periodic
    image of it, reaches in: :func:`~fieldscope.distributed.exchange.destinations`)."""
    from .exchange import destinations

    tree = tree_of(field, ranks)
    positions = getattr(field, "positions", None)
    support = getattr(field, "support", None)
    counts = ghosts = None
    if positions is not None:
        if support is not None:
            box = field.box if getattr(field, "periodic", False) else None
            _, rank = destinations(tree, positions, support, box)
            held = np.bincount(rank, minlength=ranks)
        counts = np.bincount(owners(tree, positions), minlength=ranks)
        ghosts = None if support is None else held - counts
    out = []
    for leaf in tree.leaves():
        entry = {"rank": leaf.rank, "lo": list(leaf.lo), "hi": list(leaf.hi)}
        if counts is not None:
            entry["elements"] = int(counts[leaf.rank])
            if ghosts is not None:
                entry["ghosts"] = int(ghosts[leaf.rank])
        else:
            shape = np.asarray(field.values.shape[:3])
            lo_f, hi_f = np.asarray(field.bounds[0]), np.asarray(field.bounds[1])
            lo, hi = np.asarray(leaf.lo), np.asarray(leaf.hi)
            frac = np.clip((np.minimum(hi, hi_f) - np.maximum(lo, lo_f)) / np.maximum(hi_f - lo_f, 1e-300), 0, 1)
            entry["elements"] = int(round(float(np.prod(frac * shape))))
        out.append(entry)
    return out


def leaf_clip(tree: Node, rank: int, lattice: bool = False) -> Clip:
    """The clip range of ``rank``'s leaf: its box, with the faces on the tree's outer boundary moved far out
    (what a renderer draws may reach past the elements' bounds: the grid an SPH field is resampled to, a
    slice's plane). The sample lattice is the drawn field's own, the whole's bounds on every rank; with
    ``lattice`` it is anchored at the tree's box (a rank holding a grid's sub-block: its bounds are the
    block's)."""
    leaf = tree.leaf(rank)
    root_lo, root_hi = np.asarray(tree.lo), np.asarray(tree.hi)
    far = 1e3 * float(np.max(root_hi - root_lo)) + 1e3 * float(np.max(np.abs([root_lo, root_hi])))
    lo = np.where(np.asarray(leaf.lo) <= root_lo, root_lo - far, leaf.lo)
    hi = np.where(np.asarray(leaf.hi) >= root_hi, root_hi + far, leaf.hi)
    if lattice:
        return Clip(tuple(lo), tuple(hi), tuple(root_lo), tuple(root_hi))
    return Clip(tuple(lo), tuple(hi))


def render(scene, comm, field, device: str, render_one, load_field, image_range, first_frame: int = 0):
    """Render ``scene`` over the ranks of ``comm`` (an ``mpi4py`` communicator); every rank must call it.

    Returns the :class:`~fieldscope.render.renderer.RenderResult` of the whole image on rank 0 and ``None``
    elsewhere. Its ``extra`` adds ``ranks`` and the seconds of each stage (``render``: the slowest rank's
    frames, ``composite``: from every rank's frame being done to rank 0 holding the whole). ``render_one``,
    ``load_field`` and ``image_range`` are the one-rank pipeline's (:mod:`fieldscope.render.renderer` calls this);
    ``first_frame`` the index of the first frame (a progressive viewer's). A ``render_one`` that is
    cancelled on any rank stops every rank with :class:`~fieldscope.device.Cancelled`.
    """
    from ..render.memory import return_freed_memory

    return_freed_memory()  # a rank's peak is what it holds, not its read's and exchange's freed buffers
    r = scene.render
    one = scene.model_copy(update=dict(render=r.model_copy(update=dict(frames=1, min_transmittance=0.0))))
    shared = field is None
    t_read = time.perf_counter()
    shares = collective(comm, lambda: _read_shares(comm, scene)) if shared else None
    if shares is not None:  # this rank's domain and ghosts, with the whole's statistics
        field, tree = shares
    else:
        field = collective(comm, lambda: load_field(scene.data)) if field is None else field
        tree = tree_of(field, comm.size)
    read_seconds = time.perf_counter() - t_read
    blocked = field.kind == "grid"
    if blocked:  # the scene as the whole resolves it, then the voxels this rank's samples interpolate
        from .blocks import block

        one = one.resolved(field, image_range=True)
        whole, step = field, one.render.step
        field = _kept(("block", id(whole), step, comm.rank, comm.size), lambda: block(whole, tree, comm.rank, step))
    if field.kind == "sheet" and field.blocks is None:  # held whole: the rank keeps the blocks its box meets
        from .sheets import blocks_meeting

        sheet = field
        key = ("sheet blocks", id(sheet), comm.rank, comm.size)
        field = _kept(key, lambda: sheet.keeping(blocks_meeting(sheet, tree, comm.rank)))
    clip = leaf_clip(tree, comm.rank, lattice=blocked)
    total, parts, seconds, merge = None, None, 0.0, 0.0
    in_turn = _carries(one, field)
    order = tree.visibility_order(one.resolved(field).camera) if in_turn else None
    for frame in range(r.frames):

        def draw(f=first_frame + frame, carry=None):
            return render_one(one, field=field, device=device, first_frame=f, clip=clip, carry=carry)

        if in_turn:  # box after box: the frame's time is the whole turn's, waits included
            t0 = time.perf_counter()
            part = collective(comm, lambda: _in_turn(comm, order, one.render, draw))
            seconds += time.perf_counter() - t0
            t0 = time.perf_counter()
            image = _last_to_first(comm, order, part.raw)
        else:
            part = collective(comm, draw)
            seconds += part.seconds
            comm.Barrier()  # compositing starts when the slowest rank's frame is done: its wait is not ours
            t0 = time.perf_counter()
            image = tree_reduce(comm, tree, r.mode, part.raw, part.scene.camera)
        if comm.rank == 0:
            total = image if total is None else total + image
        merge += time.perf_counter() - t0
        parts = part
    slowest = comm.reduce(seconds, op=mpi_max(), root=0)
    prepare = parts.extra.get("prepare_seconds", 0.0)
    facts = comm.gather(_rank_facts(field, tree, comm.rank, read_seconds, seconds, prepare), root=0)
    if comm.rank != 0:
        return None
    raw = total / r.frames
    resolved = parts.scene.model_copy(update=dict(render=r.model_copy(update=dict(min_transmittance=0.0))))
    tf_in = scene.transfer
    auto = (tf_in.vmin is None, tf_in.vmax is None)
    if r.mode in ("mip", "projection") and (auto[0] or auto[1] or tf_in.scale is None):
        tf = resolved.transfer.model_copy(update=dict(vmin=tf_in.vmin, vmax=tf_in.vmax, scale=tf_in.scale))
        resolved = resolved.model_copy(update=dict(transfer=image_range(tf, raw, *auto)))
    if shares is not None:  # the slowest rank's read of its share and redistribution
        loading = {k: max(f["stages"][k] for f in facts) for k in ("read", "redistribute", "ghosts")}
    else:
        loading = {"read": max(f["read_seconds"] for f in facts)}
    stages = {**loading, "prepare": max(f["prepare_seconds"] for f in facts), "render": slowest, "composite": merge}
    extra = {
        **parts.extra,
        "ranks": comm.size,
        "read_in_shares": shares is not None,
        "stages": stages,
        "per_rank": facts,
    }
    return dataclasses.replace(parts, scene=resolved, raw=raw, seconds=slowest + merge, extra=extra)


def _carries(scene, field) -> bool:
    """Whether the scene's renderer (or the default for the field and mode) carries rays from box to box
    (:attr:`~fieldscope.render.renderers.base.Renderer.carries`)."""
    from ..errors import InvalidParameterError
    from ..render import renderers

    named = scene.render.renderer.name if scene.render.renderer else None
    try:
        renderer = renderers.get(named) if named else renderers.default_for(field.kind, scene.render.mode)
    except InvalidParameterError:
        return False  # the render itself says why
    return renderer.carries


def _in_turn(comm, order: list[int], settings, draw):
    """This rank's box of one frame drawn in its turn: after the rank in front of it (``order``: ranks front
    to back) hands it the rays' state (:class:`~fieldscope.render.clip.Carry`), and before the rank behind.
    Returns ``draw(carry)``'s result, whose image on the last rank is the whole image, or ``None`` where a
    rank in front failed: it hands on no state, so the ranks behind draw nothing and
    :func:`collective` stops every rank with its message."""
    at = order.index(comm.rank)
    carry = Carry.fresh(settings.width * settings.height)
    ready = True
    if at > 0:
        ready = comm.recv(source=order[at - 1], tag=CARRY_TAG)
        if ready:
            comm.Recv(carry.state, source=order[at - 1], tag=CARRY_TAG)
    part, error = None, None
    if ready:
        try:
            part = draw(carry=carry)
        except Exception as e:  # noqa: BLE001 - handed on as "no state", raised below
            error = e
    if at + 1 < len(order):
        comm.send(ready and error is None, dest=order[at + 1], tag=CARRY_TAG)
        if ready and error is None:
            comm.Send(carry.state, dest=order[at + 1], tag=CARRY_TAG)
    if error is not None:
        raise error
    return part


def _last_to_first(comm, order: list[int], raw: np.ndarray) -> np.ndarray | None:
    """The last rank's image (the whole, drawn in turn) on rank 0; ``None`` on the others."""
    last = order[-1]
    if last == 0:
        return raw if comm.rank == 0 else None
    if comm.rank == last:
        comm.send(raw.shape, dest=0, tag=CARRY_TAG)
        comm.Send(np.ascontiguousarray(raw, np.float32), dest=0, tag=CARRY_TAG)
    elif comm.rank == 0:
        image = np.empty(comm.recv(source=last, tag=CARRY_TAG), np.float32)
        comm.Recv(image, source=last, tag=CARRY_TAG)
        return image
    return None


#: The last shares read and the last grid block cut, so the frames of one view (the explorer's) reuse them.
_KEPT: dict = {}


def _kept(key, make):
    """``make()``, unless the last call with ``key`` made it (one entry per kind, the first item of the key)."""
    kind = key[0]
    if kind not in _KEPT or _KEPT[kind][0] != key:
        _KEPT.pop(kind, None)  # the old one goes before the new one is made
        _KEPT[kind] = (key, make())
    return _KEPT[kind][1]


def _read_shares(comm, scene):
    """:func:`~fieldscope.distributed.load.load` of the scene's data, kept for the next frame of the same
    data (:func:`fieldscope.io.source_key`), renderer and step."""
    from ..io import source_key
    from .load import load, ray_step

    source = scene.data
    r = scene.render
    draw = dict(renderer=r.renderer.name if r.renderer else None, mode=r.mode)
    key = ("shares", source_key(source), r.step, tuple(draw.values()), comm.size)
    return _kept(key, lambda: load(comm, source, step=functools.partial(ray_step, settings=r), **draw))


def _rank_facts(field, tree: Node, rank: int, read_seconds: float, render_seconds: float, prepare: float) -> dict:
    """One rank's record for ``--json`` ``per_rank``: elements held (its own and ghosts), the bytes of the
    file it read, seconds (reading and redistributing, its frames and, of those, preparing the field),
    peak memory."""
    import resource

    held = len(getattr(field, "positions", ()))
    meta = getattr(field, "meta", None) or {}
    own = int(np.count_nonzero(owners(tree, field.positions) == rank)) if held else 0
    return {
        "rank": rank,
        "elements": own,
        "ghosts": held - own,
        "bytes_read": int(meta.get("rank_bytes_read", meta.get("bytes_read", 0))),
        "read_seconds": read_seconds,
        "stages": meta.get("rank_stages", {"read": read_seconds}),
        "prepare_seconds": prepare,
        "render_seconds": render_seconds,
        "peak_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    }


def collective(comm, work):
    """``work()`` on every rank, then a check all of them join: when any rank failed, every rank raises,
    with the first failing rank's message (a rank that went on would wait forever for the others; and
    ranks that failed alike, each with its own numbers, would print as many messages)."""
    error = None
    try:
        value = work()
    except Exception as e:  # noqa: BLE001 - passed on to every rank below
        error = e
    messages = comm.allgather(None if error is None else (type(error).__name__, str(error)))
    failed = [m for m in messages if m is not None]
    if not failed:
        return value
    from ..device import Cancelled

    if any(name == Cancelled.__name__ for name, _ in failed):  # a frame no longer wanted: stopped everywhere
        raise Cancelled from error
    if error is not None and str(error) == failed[0][1]:
        raise error
    from ..errors import FieldscopeError

    raise FieldscopeError(failed[0][1]) from error

"""The host side of phase-space sheet rendering (:mod:`.psea`): a frame's work list and its passes.

A frame starts from the sheet's 8³-cube blocks and their bounding boxes (computed once per field on the
device). In a periodic box a block crossing a face is drawn with its periodic images, each clipped to the
box. Each block instance is projected to the image: those off screen are culled, the rest are paired with
every 32 × 32 tile their projected box touches (Kaehler 2018's per-tile frustum culling). A block whose
projected cubes are smaller than a pixel is drawn from a coarser Lagrangian grid (stride 2, 4 or 8, each
tetrahedron carrying stride³ × m / 6: the mass is conserved). The depth range of the visible instances
bounds each pixel's depth slices, laid out over its ray's span through the data's box
(:func:`.psea.slice_range_kernel`).

With a clip range (:class:`~fieldscope.render.clip.Clip`) the instances whose bounds miss the clip box are
culled too, and the kernels clip every chord to the box. The depth slices still span the whole data, clipped
or not: adjacent boxes then share one slice layout.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import warp as wp

from ... import device as devices
from ...fields.tetra import BLOCK
from ..camera import FISHEYE
from ..memory import available_bytes, check_memory
from .common import work_items
from .psea import (
    EMPTY,
    TILE,
    EventTargets,
    WorkList,
    block_bounds_kernel,
    box_pixels_kernel,
    exact_resolve_kernel,
    kbuffer_resolve_kernel,
    ray_table_kernel,
    sheet_raster_kernel,
    slice_range_kernel,
)

#: A block is drawn at stride s when its cubes at that stride still span at most this many pixels.
LOD_PIXELS = 1.0
#: CUDA threads per (tile, block) pair (a block holds 3072 tetrahedra).
CUDA_SPLIT = 32
#: Bytes per pixel and pair of depth slices: their double sum D, the first one's float D, two float moments
#: P and two pairs of 8-bit depth marks (psea.pair_word).
PAIR_BYTES = 24
#: Bytes per pixel of its slices' layout (two floats).
RANGE_BYTES = 8
#: Bytes of per-pixel event lists the exact reference holds at once (it renders bands of tile rows).
EXACT_BAND_BYTES = 1 << 30
#: Block bounds are widened by this fraction of the data's extent before culling them against a clip box:
#: the host adds a periodic shift in double precision, the kernel in single (the kernel's test is exact).
CLIP_MARGIN = 1e-5


def block_bounds(field, dev: str, held: bool = False) -> tuple[np.ndarray, np.ndarray, int]:
    """Bounding boxes ``(lo, hi)`` of the field's blocks (each in its own periodic frame) and blocks per side;
    of every block of the whole sheet for a sheet held in blocks (:class:`~fieldscope.fields.sheet.HeldBlocks`),
    unless ``held``: then those of the blocks it holds, computed from them (empty boxes, lo > hi, elsewhere)."""
    if field.blocks is not None and not held:
        return field.blocks.block_lo, field.blocks.block_hi, field.blocks.per_side
    cache = field.__dict__.setdefault("_block_bounds", {})
    if dev not in cache:
        m = field.n if field.box is not None else field.n - 1
        nb = -(-m // BLOCK)
        lo = wp.zeros(nb**3, dtype=wp.vec3, device=dev)
        hi = wp.zeros(nb**3, dtype=wp.vec3, device=dev)
        devices.launch(block_bounds_kernel(), nb**3, [field.device_arg(dev), nb, lo, hi], dev)
        cache[dev] = (lo.numpy().astype(np.float64), hi.numpy().astype(np.float64), nb)
    return cache[dev]


def _project(cam, width: int, height: int, lo: np.ndarray, hi: np.ndarray):
    """Pixel rectangles ``(x0, x1, y0, y1)`` (inclusive, unclamped) of boxes, their ray-depth ranges, and
    whether they reach behind a perspective eye (such boxes cover the whole image)."""
    eye, right, up, fwd = (np.array(v, dtype=np.float64) for v in (cam.eye, cam.right, cam.up, cam.forward))
    bits = np.array([[(c >> a) & 1 for a in range(3)] for c in range(8)], dtype=bool)
    corners = np.where(bits[None], hi[:, None], lo[:, None]) - eye  # (boxes, 8, 3)
    if cam.kind >= FISHEYE:  # the boxes' hulls of directions, bounded as the rasteriser bounds its tetrahedra
        rect = _box_rects(cam, lo, hi)
        rect = np.stack([np.floor(rect[:, 0] - 0.5), np.ceil(rect[:, 1] - 0.5), np.floor(rect[:, 2] - 0.5),
                         np.ceil(rect[:, 3] - 0.5)], axis=1)  # fmt: skip
        near = np.linalg.norm(np.clip(eye, lo, hi) - eye, axis=1)
        return rect, near, np.linalg.norm(corners, axis=2).max(axis=1), near == 0
    z, u, v = corners @ fwd, corners @ right, corners @ up
    ortho = cam.ortho != 0
    behind = np.zeros(len(lo), dtype=bool) if ortho else z.min(axis=1) <= 1e-6 * max(1.0, float(np.abs(z).max()))
    if not ortho:
        zz = np.where(z > 0, z, 1.0)
        u, v = u / zz, v / zz
    # (a stereo eye's frustum is shifted, a sub-pixel sample's image too)
    x = ((u - cam.shift) / cam.half_w + 1.0) * 0.5 * width - cam.offset[0]
    y = (1.0 - v / cam.half_h) * 0.5 * height - cam.offset[1]
    rect = np.stack(
        [
            np.floor(x.min(axis=1) - 0.5),
            np.ceil(x.max(axis=1) - 0.5),
            np.floor(y.min(axis=1) - 0.5),
            np.ceil(y.max(axis=1) - 0.5),
        ],
        axis=1,
    )
    rect[behind] = [0, width - 1, 0, height - 1]
    if ortho:
        near, far = z.min(axis=1), z.max(axis=1)
    else:
        near = np.linalg.norm(np.clip(eye, lo, hi) - eye, axis=1)
        far = np.linalg.norm(corners, axis=2).max(axis=1)
    return rect, near, far, behind


def _box_rects(cam, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """:func:`~.psea.box_pixels` of each box, on the CPU (a few thousand blocks)."""
    if len(lo) == 0:
        return np.zeros((0, 4))
    rects = wp.empty(len(lo), dtype=wp.vec4, device="cpu")
    inputs = [cam, wp.array(lo.astype(np.float32), dtype=wp.vec3, device="cpu"),
              wp.array(hi.astype(np.float32), dtype=wp.vec3, device="cpu"), rects]  # fmt: skip
    wp.launch(box_pixels_kernel(), len(lo), inputs, device="cpu")
    out = rects.numpy().astype(np.float64)
    return np.clip(out, -1e9, 1e9)


@dataclass
class Plan:
    """One frame's work: block instances and their (tile, instance) pairs, sorted by tile."""

    inst_block: np.ndarray
    inst_stride: np.ndarray
    inst_shift: np.ndarray
    pair_inst: np.ndarray
    pair_tile: np.ndarray
    blocks: int
    tiles_x: int
    tiles_y: int
    z_near: float
    z_far: float
    lo: np.ndarray  # the data's box (holds every tetrahedron): the depth slices span the rays' part in it
    hi: np.ndarray
    clip_lo: np.ndarray | None = None  # the clip box (None: whole rays)
    clip_hi: np.ndarray | None = None

    def work(self, dev: str, rows: tuple[int, int] | None = None, per_pair: bool | None = None) -> tuple[WorkList, int]:
        """The device work list for the tile rows ``rows`` (all by default), and its number of work units:
        one per tile on the CPU, one per (tile, block) pair on CUDA (``per_pair`` forces a layout)."""
        pt, pi = self.pair_tile, self.pair_inst
        if rows is not None:
            keep = (pt >= rows[0] * self.tiles_x) & (pt < rows[1] * self.tiles_x)
            pt, pi = pt[keep], pi[keep]
        w = WorkList()
        w.inst_block = wp.array(self.inst_block, dtype=int, device=dev)
        w.inst_stride = wp.array(self.inst_stride, dtype=int, device=dev)
        w.inst_shift = wp.array(self.inst_shift.astype(np.float32), dtype=wp.vec3, device=dev)
        w.pair_inst = wp.array(pi, dtype=int, device=dev)
        w.pair_tile = wp.array(pt, dtype=int, device=dev)
        if per_pair is None:
            per_pair = dev != "cpu"
        if not per_pair:
            # One unit per tile: each tile's pixels belong to one thread (CPU atomics are not atomic).
            tiles, starts = np.unique(pt, return_index=True)
            ends = np.append(starts[1:], len(pt))
            w.split = 1
        else:
            starts = np.arange(len(pt))
            ends = starts + 1
            w.split = CUDA_SPLIT
        w.unit_start = wp.array(starts.astype(np.int32), dtype=int, device=dev)
        w.unit_end = wp.array(ends.astype(np.int32), dtype=int, device=dev)
        w.blocks = self.blocks
        w.tiles_x = self.tiles_x
        w.clip = int(self.clip_lo is not None)
        if self.clip_lo is not None:
            w.clip_lo, w.clip_hi = wp.vec3(*self.clip_lo), wp.vec3(*self.clip_hi)
        return w, len(starts)


def plan(field, cam, width: int, height: int, dev: str, cull: bool = True, lod: bool = True, clip=None) -> Plan:
    """The work list of one view of ``field`` (a :class:`~fieldscope.fields.sheet.SheetField`); ``clip``
    (:class:`~fieldscope.render.clip.Clip`) keeps only the part of each ray inside its box (its lattice box
    does not matter: sheets have no sample lattice)."""
    lo, hi, nb = block_bounds(field, dev)
    m = field.n if field.box is not None else field.n - 1
    blocks = np.arange(nb**3)
    if field.box is not None:
        box = field.box
        inst_block, inst_shift = [], []
        for shift in np.array(np.meshgrid([-box, 0.0, box], [-box, 0.0, box], [-box, 0.0, box])).T.reshape(-1, 3):
            inside = np.all((lo + shift < box) & (hi + shift > 0.0), axis=1)
            inst_block.append(blocks[inside])
            inst_shift.append(np.broadcast_to(shift, (int(inside.sum()), 3)))
        inst_block = np.concatenate(inst_block)
        order = np.argsort(inst_block, kind="stable")
        inst_block, inst_shift = inst_block[order], np.concatenate(inst_shift)[order]
        i_lo = np.clip(lo[inst_block] + inst_shift, 0.0, box)
        i_hi = np.clip(hi[inst_block] + inst_shift, 0.0, box)
    else:
        inst_block, inst_shift = blocks, np.zeros((len(blocks), 3))
        i_lo, i_hi = lo, hi
    rect, near, far, _ = _project(cam, width, height, i_lo, i_hi)
    on_screen = (rect[:, 1] >= 0) & (rect[:, 0] <= width - 1) & (rect[:, 3] >= 0) & (rect[:, 2] <= height - 1)
    visible = on_screen if cull else np.ones(len(rect), dtype=bool)
    if clip is not None and cull:
        visible = visible & _meets(i_lo, i_hi, clip, field)
    if field.blocks is not None:  # drawn: the blocks held (those meeting the clip box are)
        visible = visible & field.blocks.held[inst_block]
    tiles_x, tiles_y = -(-width // TILE), -(-height // TILE)

    stride = np.ones(nb**3, dtype=np.int32)
    if lod and cam.kind < FISHEYE:  # (a fisheye's or panorama's pixels are angles: drawn at full detail)
        b_rect, _, _, behind = _project(cam, width, height, lo, hi)
        cube_px = np.maximum(b_rect[:, 1] - b_rect[:, 0], b_rect[:, 3] - b_rect[:, 2]) / BLOCK
        full = np.all(np.stack(np.unravel_index(blocks, (nb,) * 3), axis=1) * BLOCK + BLOCK <= m, axis=1)
        for _ in range(3):
            coarser = full & ~behind & (2 * stride * cube_px <= LOD_PIXELS) & (stride < BLOCK)
            stride[coarser] *= 2

    if cull:
        tx0 = np.clip(rect[:, 0], 0, width - 1).astype(np.int64) // TILE
        tx1 = np.clip(rect[:, 1], 0, width - 1).astype(np.int64) // TILE
        ty0 = np.clip(rect[:, 2], 0, height - 1).astype(np.int64) // TILE
        ty1 = np.clip(rect[:, 3], 0, height - 1).astype(np.int64) // TILE
    else:
        tx0 = ty0 = np.zeros(len(rect), dtype=np.int64)
        tx1 = np.full(len(rect), tiles_x - 1)
        ty1 = np.full(len(rect), tiles_y - 1)
    idx = np.flatnonzero(visible)
    nx, ny = tx1[idx] - tx0[idx] + 1, ty1[idx] - ty0[idx] + 1
    count = nx * ny
    pair_inst = np.repeat(idx, count)
    k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    pair_tile = (np.repeat(ty0[idx], count) + k // np.repeat(nx, count)) * tiles_x + np.repeat(tx0[idx], count)
    pair_tile += k % np.repeat(nx, count)
    # Within a tile, blocks front to back: most events then arrive behind the k nearest so far and leave the
    # k-buffer at its first comparison.
    order = np.lexsort((near[pair_inst], pair_tile))

    if on_screen.any():  # the slices span what is in view, culled or not
        z_far = float(far[on_screen].max()) * (1 + 1e-5) + 1e-30
        z_near = max(float(near[on_screen].min()), 1e-4 * z_far)
    else:
        z_near, z_far = 1.0, 2.0
    return Plan(
        inst_block=inst_block.astype(np.int32),
        inst_stride=stride[inst_block],
        inst_shift=inst_shift,
        pair_inst=pair_inst[order].astype(np.int32),
        pair_tile=pair_tile[order].astype(np.int32),
        blocks=nb,
        tiles_x=tiles_x,
        tiles_y=tiles_y,
        z_near=z_near,
        z_far=z_far,
        lo=np.asarray(field.bounds[0], dtype=np.float64),
        hi=np.asarray(field.bounds[1], dtype=np.float64),
        clip_lo=None if clip is None else np.array(clip.lo),
        clip_hi=None if clip is None else np.array(clip.hi),
    )


def _meets(lo: np.ndarray, hi: np.ndarray, clip, field) -> np.ndarray:
    """Which boxes ``lo``–``hi`` reach inside the clip box (widened by :data:`CLIP_MARGIN`)."""
    margin = CLIP_MARGIN * float(np.ptp(field.bounds, axis=0).max())
    return np.all((lo < np.array(clip.hi) + margin) & (hi > np.array(clip.lo) - margin), axis=1)


def _targets(dev: str, streams: bool, cam=None) -> EventTargets:
    """Empty targets; for a fisheye or equirect ``cam``, with its pixels' ray table (24 bytes a pixel)."""
    tg = EventTargets()
    tg.ray_o = wp.empty(0, dtype=wp.vec3, device=dev)
    tg.ray_d = wp.empty(0, dtype=wp.vec3, device=dev)
    if cam is not None and cam.kind >= FISHEYE:
        n = cam.width * cam.height
        tg.ray_o = devices.empty(n, wp.vec3, dev, "the view's ray table")
        tg.ray_d = devices.empty(n, wp.vec3, dev, "the view's ray table")
        devices.launch(ray_table_kernel(), n, [cam, tg.ray_o, tg.ray_d], dev)
    tg.column = wp.empty(0, dtype=wp.float32, device=dev)
    tg.slots = wp.empty(0, dtype=wp.int64, device=dev)
    tg.d_sum = wp.empty(0, dtype=wp.float64, device=dev)
    tg.p_sum = wp.empty(0, dtype=wp.float32, device=dev)
    tg.marks = wp.empty(0, dtype=wp.uint32, device=dev)
    tg.ranges = wp.empty(0, dtype=wp.vec2, device=dev)
    tg.count = wp.empty(0, dtype=wp.int32, device=dev)
    tg.events = wp.empty(0, dtype=wp.int64, device=dev)
    tg.k, tg.slices = 1, 1
    tg.streams = int(streams)
    return tg


def _raster(action: str, cam, field, p: Plan, tg: EventTargets, dev: str, rows=None, cancel=None) -> None:
    work, units = p.work(dev, rows)
    inputs = [cam, field.device_arg(dev), work, tg]
    devices.launch(sheet_raster_kernel(action), units * work.split, inputs, dev, cancel=cancel)


def column(field, cam, p: Plan, dev: str, accum: wp.array, streams: bool = False, cancel=None) -> None:
    """Exact column Σ v × chord per pixel (v = ρ, or 1 for the stream count), added into ``accum``
    (``width × height`` floats)."""
    tg = _targets(dev, streams, cam)
    tg.column = accum
    _raster("column", cam, field, p, tg, dev, cancel=cancel)


def kbuffer_bytes(width: int, height: int, k: int, slices: int) -> int:
    """Bytes of the k-buffer (8 per event), the depth slices (:data:`PAIR_BYTES` a pair) and their layout
    (:data:`RANGE_BYTES`) of a ``width`` × ``height`` frame."""
    return width * height * (8 * k + PAIR_BYTES * (-(-slices // 2)) + RANGE_BYTES)


def _kbuffer_arrays(dev: str, k: int, slices: int, width: int, height: int):
    """Fresh k-buffer and slice arrays, refused in one line when Warp could not index them or memory is short
    (idle buffers other threads keep count as available: they are dropped to make room)."""
    pixels = width * height
    what = f"a {k}-event k-buffer with {slices} depth slices"
    devices.check_elements(pixels * k, what, f"{width}x{height} pixels x {k} events")
    devices.check_elements(pixels * slices, what, f"{width}x{height} pixels x {slices} slices")
    pairs = -(-slices // 2)
    devices.check_elements(pixels * pairs * 4, what, f"{width}x{height} pixels x {pairs} slice pairs x 4 words")
    need = kbuffer_bytes(width, height, k, slices)
    free = available_bytes(dev)
    check_memory(need - devices.BUFFERS.make_room(need, dev, free), dev, what)
    # Running densities add and cancel the slices' sums: each pair's is kept in double precision.
    return (
        devices.empty(pixels * k, wp.int64, dev, what),
        devices.empty(pixels * pairs, wp.float64, dev, what),
        devices.empty(pixels * pairs * 4, wp.float32, dev, what),  # D, P and marks (psea.pair_word)
        devices.empty(pixels, wp.vec2, dev, what),
    )


def kbuffer(
    field, cam, p: Plan, dev: str, tf, mp, accum: wp.array, k: int, slices: int, streams: bool = False, cancel=None
):
    """Kaehler's k-buffer + depth slices of one frame, added into ``accum`` (premultiplied RGBA).

    The arrays are kept for this thread's next frame of the same size (:data:`fieldscope.device.BUFFERS`):
    a viewer's frames reuse hundreds of MiB whose fresh pages would cost more to fault in than to clear.
    """
    width, height = cam.width, cam.height
    nbytes = kbuffer_bytes(width, height, k, slices)
    key = (width, height, int(k), int(slices))
    make = functools.partial(_kbuffer_arrays, dev, k, slices, width, height)
    with devices.BUFFERS.borrow("psea k-buffer", key, nbytes, dev, make) as (slots, d_sum, p_sum, ranges):
        tg = _targets(dev, streams, cam)
        tg.k, tg.slices = int(k), int(slices)
        tg.slots, tg.d_sum, tg.p_sum, tg.marks, tg.ranges = slots, d_sum, p_sum, p_sum.view(wp.uint32), ranges
        tg.slots.fill_(EMPTY)
        tg.d_sum.zero_()
        tg.p_sum.zero_()  # and the marks: none
        inputs = [cam, wp.vec3(*p.lo), wp.vec3(*p.hi), p.z_near, p.z_far, tg]
        devices.launch(slice_range_kernel(), width * height, inputs, dev, cancel=cancel)
        _raster("kbuffer", cam, field, p, tg, dev, cancel=cancel)
        inputs = [cam, tg, tf, mp, accum]
        devices.launch(kbuffer_resolve_kernel(), work_items(width, height), inputs, dev, cancel=cancel)


def exact(
    field, cam, p: Plan, dev: str, tf, mp, accum: wp.array, streams: bool = False, progress=None, cancel=None
) -> int:
    """The reference image: every event of every pixel, sorted and composited exactly. Returns the events.

    Pixels are done in bands of tile rows whose event lists fit :data:`EXACT_BAND_BYTES`; a band's list is
    refused in one line when Warp could not index it (2³¹ events) or memory is short.
    """
    width, height = cam.width, cam.height
    tg = _targets(dev, streams, cam)
    tg.count = devices.zeros(width * height, wp.int32, dev, "the exact sheet reference's event counts")
    _raster("count", cam, field, p, tg, dev, cancel=cancel)
    counts_dev = tg.count
    counts = counts_dev.numpy().astype(np.int64)
    per_row = counts.reshape(height, width).sum(axis=1)
    row_events = np.add.reduceat(per_row, np.arange(0, height, TILE))
    bands, r0, total = [], 0, 0
    for r in range(p.tiles_y):
        if r > r0 and total + row_events[r] > EXACT_BAND_BYTES // 8:
            bands.append((r0, r))
            r0, total = r, 0
        total += row_events[r]
    bands.append((r0, p.tiles_y))
    for b0, b1 in bands:
        y0, y1 = b0 * TILE, min(b1 * TILE, height)
        band = counts[y0 * width : y1 * width]
        n = int(band.sum())
        what = f"{n:,} events of the exact sheet reference (pixel rows {y0}-{y1 - 1})"
        devices.check_elements(n, what)  # the int32 list offsets below hold every event index
        check_memory(8 * n, dev, what)
        start = np.zeros(width * height, dtype=np.int32)
        start[y0 * width : y1 * width] = np.cumsum(band) - band
        starts = wp.array(start, dtype=wp.int32, device=dev)
        tg.count = wp.clone(starts)  # the fill pass advances it per event
        tg.events = devices.empty(max(n, 1), wp.int64, dev, what)
        _raster("fill", cam, field, p, tg, dev, rows=(b0, b1), cancel=cancel)
        inputs = [y0 * width, starts, counts_dev, tg.events, tf, mp, accum]
        devices.launch(exact_resolve_kernel(), (y1 - y0) * width, inputs, dev, cancel=cancel)
        if progress is not None:
            progress(y1 / height)
    return int(counts.sum())

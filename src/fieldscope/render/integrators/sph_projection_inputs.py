"""The inputs of an SPH projection (:mod:`.sph_projection`): particles on the image plane, the kernel's tables
and the pyramid of lattices they scatter into.

What depends on the field alone is prepared once and kept on the field's device arrays
(:meth:`~fieldscope.fields.base.Field.prepared`): positions relative to the field's centre in float32 (so a view
far from the origin keeps its precision), supports, the periodic images of a box's particles and the weights.
A render then only moves them onto its image plane, in one device kernel (:func:`image_plane_kernel`): no host
pass over the particles. Periodic boxes: particles whose support a box face cuts are replaced by their
periodic images (:func:`periodic_images`).

Which images need the partial line integrals depends on the view. Seen along a box axis, every ray inside the
box's silhouette crosses the whole box depth, so the images shifted along the view add up to one whole column
of the particle: only the images shifted across the view are made, each deposits its whole column, and the
pixels outside the silhouette (the only ones a cut-off part reaches) are set to zero afterwards. No partial
line integral is needed. Other views integrate every cut image inside the box with sub-pixel rays
(:func:`.clipped_kernel`).
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

from dataclasses import dataclass

import numpy as np
import warp as wp

from ... import device as devices
from ...device import KERNEL_OPTIONS, kernel_factory
from ...errors import InvalidParameterError
from ...sph import pyramid
from ...sph.kernels import area_table, column_table, depth_table, lattice_sum_table, spline_sum_table

#: Cosine from which a view direction counts as along a box axis (its silhouette is then a rectangle).
AXIS_ALIGNED = 1.0 - 1e-9
#: Particles converted at a time on the host (bounds the float64 temporaries to a few tens of MB).
CHUNK = 1 << 20


def periodic_images(pos, support, box, axis=None):
    """The images of a periodic box's particles whose support a box face cuts, overlapping the box.

    Positions lie in [0, box] (:attr:`~fieldscope.fields.sph.SphField.periodic`). With ``axis`` (a view along
    that box axis) only the faces across the other two axes count, and images are shifted across them only.

    Returns
    -------
    keep : numpy.ndarray of bool
        The particles no (counted) face cuts (drawn as they are).
    images, source : numpy.ndarray
        (M, 3) image positions (float64) and the particle each is an image of (int64).
    """
    box = np.asarray(box, dtype=np.float64)
    axes = [a for a in range(3) if a != axis]
    keep = np.ones(len(pos), dtype=bool)
    for a in range(0, len(pos), CHUNK):  # in pieces, a column at a time: no (N, 3) temporaries
        h = support[a : a + CHUNK]
        for k in axes:
            x = pos[a : a + CHUNK, k]
            keep[a : a + CHUNK] &= (x - h >= 0.0) & (x + h <= box[k])
    straddles = np.flatnonzero(~keep)
    sp, sh = np.asarray(pos[straddles], np.float64), support[straddles, None]
    images, source = [], []
    steps = [[0] if k == axis else [-1, 0, 1] for k in range(3)]
    for shift in np.array(np.meshgrid(*steps, indexing="ij")).reshape(3, -1).T:
        q = sp + shift * box
        hits = np.all(((q - sh < box) & (q + sh > 0.0))[:, axes], axis=1)
        images.append(q[hits])
        source.append(straddles[hits])
    return keep, np.concatenate(images), np.concatenate(source)


@dataclass
class ParticleSet:
    """Particles (or periodic images) of one scatter on the device: positions relative to the field's
    ``origin`` (float32), supports, and the particle each is an image of (``None``: the particles themselves)."""

    x: wp.array
    h: wp.array
    source: wp.array | None
    largest: float
    #: (supports, counts): a histogram of the supports (:data:`SIZE_BINS` a factor of two), what
    #: :func:`lift_for` prices a view's deposits by without a pass over the particles.
    sizes: tuple[np.ndarray, np.ndarray]

    @property
    def count(self) -> int:
        return self.h.shape[0]


def _upload(field, device: str, parts) -> ParticleSet:
    """A :class:`ParticleSet` of ``parts``: ``(positions, source)`` pairs, the given positions of the images
    of particles ``source``, or (``positions`` ``None``) the particles ``source`` themselves (``None``: all)."""
    origin = _origin(field)
    sizes = [len(field.positions) if src is None else len(src) for _, src in parts]
    x = np.empty((sum(sizes), 3), np.float32)
    h = np.empty(len(x), np.float32)
    gather = any(src is not None for _, src in parts)
    src_all = np.empty(len(x), np.int32) if gather else None
    start = 0
    for (pos, src), size in zip(parts, sizes, strict=True):
        for a in range(0, size, CHUNK):  # relative to the centre in float64, a piece at a time
            rows = slice(a, min(a + CHUNK, size))
            index = rows if src is None else src[rows]
            out = slice(start + rows.start, start + rows.stop)
            # In float64 (the origin is), a buffered loop into the float32 rows: no (n, 3) float64 temporary.
            np.subtract(field.positions[index] if pos is None else pos[rows], origin, out=x[out], casting="unsafe")
            h[out] = field.support[index]
            if gather:
                src_all[out] = np.arange(rows.start, rows.stop) if src is None else index
        start += size
    src = None if src_all is None else devices.upload(src_all, wp.int32, device)
    largest = float(h.max(initial=0.0))
    sizes = _size_histogram(h)
    return ParticleSet(devices.upload(x, wp.vec3, device), devices.upload(h, wp.float32, device), src, largest, sizes)


#: Bins a factor of two of the supports' histogram (:attr:`ParticleSet.sizes`): 1 % apart.
SIZE_BINS = 64


def _size_histogram(h: np.ndarray, keep=None) -> tuple[np.ndarray, np.ndarray]:
    """The supports ``h`` (> 0; with ``keep``, a function of a row slice, only the rows it selects) as
    (bin centres, counts) on a fixed grid of :data:`SIZE_BINS` bins a factor of two, a piece at a time (no
    float64 copy of the particles). The grid is the same for every set, so sets holding the same
    particles price alike."""
    if not len(h):
        return np.ones(1), np.zeros(1)
    first = int(np.floor(np.log2(float(h.min())) * SIZE_BINS))
    counts = np.zeros(int(np.floor(np.log2(float(h.max())) * SIZE_BINS)) - first + 1)
    for a in range(0, len(h), CHUNK):
        rows = slice(a, min(a + CHUNK, len(h)))
        part = h[rows] if keep is None else h[rows][keep(rows)]
        # In place, in float32: a few bytes a particle of this piece, nothing of the whole.
        index = np.log2(part, dtype=np.float32)
        index *= SIZE_BINS
        np.floor(index, out=index)
        index -= first
        np.clip(index, 0, len(counts) - 1, out=index)
        counts += np.bincount(index.astype(np.int32), minlength=len(counts))
    held = np.flatnonzero(counts)
    return 2.0 ** ((held + first + 0.5) / SIZE_BINS), counts[held]


def clipped_sizes(s: ParticleSet, origin: np.ndarray, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """:attr:`ParticleSet.sizes` of the particles of ``s`` whose support meets the box [lo, hi] (field
    units): what a clipped projection deposits, the same whichever file or rank holds them."""
    x, h = s.x.numpy(), s.h.numpy()
    lo, hi = np.asarray(lo, np.float64) - origin, np.asarray(hi, np.float64) - origin

    def meets(rows):
        gap = np.maximum(np.maximum(lo - x[rows], x[rows] - hi), 0.0)
        return np.einsum("ij,ij->i", gap, gap) < h[rows].astype(np.float64) ** 2

    return _size_histogram(h, meets)


def _clip_sizes(field, particles: ParticleSet, device: str, axis, clip) -> tuple[np.ndarray, np.ndarray]:
    """:func:`clipped_sizes` of a clip box, kept on the field (the last box only): a rank or an explorer
    redraws the same box frame after frame, and the sizes need a pass over the particles."""
    box = (tuple(map(float, clip.lo)), tuple(map(float, clip.hi)))
    key = ("projection clip sizes", device, "all" if not field.periodic else axis, box)
    field.forget(lambda k: k[0] == "projection clip sizes" and k != key)
    return field.prepared(
        "projection clip sizes", key, lambda: clipped_sizes(particles, _origin(field), clip.lo, clip.hi)
    )


def _origin(field) -> np.ndarray:
    return 0.5 * (field.bounds[0] + field.bounds[1])


def view_axis(forward: np.ndarray) -> int | None:
    """The box axis a view direction runs along, or ``None`` for an oblique view."""
    a = int(np.argmax(np.abs(forward)))
    return a if abs(forward[a]) >= AXIS_ALIGNED else None


def particle_sets(field, device: str, axis: int | None) -> tuple[ParticleSet, ParticleSet | None]:
    """The regular and the cut particle sets of a projection along box axis ``axis`` (``None``: oblique),
    prepared once per field, device and kind of view (only the last kind is kept: a field seen along x after
    z rebuilds them)."""
    group = "all" if not field.periodic else axis

    def build():
        if not field.periodic:
            return _upload(field, device, [(None, None)]), None
        keep, images, source = periodic_images(field.positions, field.support, field.box, axis)
        inside = np.flatnonzero(keep)
        if axis is None:
            return _upload(field, device, [(None, inside)]), _upload(field, device, [(images, source)])
        return _upload(field, device, [(None, inside), (images, source)]), None

    key = ("projection particles", device, group)
    field.forget(lambda k: k[0] == "projection particles" and k[1] == device and k != key)
    return field.prepared("projection particles", key, build)


def weights_array(field, device: str, attribute: str | None) -> wp.array:
    """Per-particle masses (``attribute=None``: column density) or masses × ``attribute``, on the device."""

    def build():
        w = field.masses if attribute is None else field.masses * np.asarray(field.particle_values(attribute))
        return devices.upload(np.asarray(w, dtype=np.float32), wp.float32, device)

    return field.prepared("projection weights", ("projection weights", device, attribute), build)


@kernel_factory(variants=lambda: [(False,), (True,)])
def image_plane_kernel(gather: bool) -> wp.Kernel:
    """Kernel ``(offset, x, source, w, corner, right, up, forward, c, m)``: each particle's image-plane
    position ``c = ((x − corner)·right, (x − corner)·up, (x − corner)·forward)`` and weight ``m`` (its own, or
    with ``gather`` that of the particle it is an image of)."""

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def image_plane(
        offset: int,
        x: wp.array(dtype=wp.vec3),
        source: wp.array(dtype=wp.int32),
        w: wp.array(dtype=wp.float32),
        corner: wp.vec3,
        right: wp.vec3,
        up: wp.vec3,
        forward: wp.vec3,
        c: wp.array(dtype=wp.vec3),
        m: wp.array(dtype=wp.float32),
    ):
        i = wp.tid() + offset
        d = x[i] - corner
        c[i] = wp.vec3(wp.dot(d, right), wp.dot(d, up), wp.dot(d, forward))
        if wp.static(gather):
            m[i] = w[source[i]]
        else:
            m[i] = w[i]

    return image_plane


def _tables(kernel: str, thresholds: tuple[float, float] | None, periodic: bool, device: str) -> dict:
    """The kernel's line-integral, area, depth, lattice-sum and coefficient-sum tables on ``device``."""
    if thresholds is None:  # every particle's exact pixel integral: no samples, no coefficients
        sums = splines = np.ones((2, 2, 2, 2), np.float32)
    else:
        coarse, lift = thresholds
        # One row per 1/64 of ``coarse`` either way: the sums' interpolation in r stays as fine as it was
        # over the classic [coarse, 2 coarse].
        rows = lambda lo, hi: 1 + int(np.ceil(64 * (hi - lo) / coarse))  # noqa: E731
        sums = lattice_sum_table(kernel, coarse, 2.0 * lift, nr=rows(coarse, 2.0 * lift))
        splines = spline_sum_table(kernel, lift, 2.0 * lift, nr=rows(lift, 2.0 * lift))
    return dict(
        column=wp.array(np.ascontiguousarray(column_table(kernel).T), dtype=wp.vec2, device=device),
        area=wp.array(area_table(kernel), dtype=wp.float32, device=device),
        # Only periodic images cut by a face need partial line integrals.
        depth=wp.array(
            depth_table(kernel) if periodic else np.zeros((2, 2), np.float32), dtype=wp.float32, device=device
        ),
        sums=wp.array(sums, dtype=wp.float32, device=device),
        spline_sums=wp.array(splines, dtype=wp.float32, device=device),
    )


#: Deposits a projection may spend to sample its large particles more finely (:func:`lift_for`): 2²⁴,
#: about 0.1 s on two CPU cores. A sparse view (thousands of particles, or a small image) affords the
#: finest sampling within it; a dense one (10⁶ overlapping particles) keeps the coarsest, whose errors
#: average out.
DEPOSIT_BUDGET = float(2**24)


def deposits(r: np.ndarray, coarse: float, lift: float, counts: np.ndarray | None = None) -> float:
    """About how many deposits particles of supports ``r`` (pixels; ``counts`` of each, default one) make:
    (2r + 1)² pixel integrals below ``coarse``, πr² samples up to 2 ``lift`` and π r_k² on the pyramid
    level k where r_k = r / 2^k spans ``lift`` to 2 ``lift`` spacings."""
    r = np.asarray(r, np.float64)
    cost = np.where(r < coarse, (2.0 * r + 1.0) ** 2, np.pi * r * r)
    big = r >= 2.0 * lift
    cost[big] = np.pi * (r[big] / 2.0 ** np.floor(np.log2(r[big] / lift))) ** 2
    return float(cost.sum() if counts is None else cost @ counts)


def lift_for(r: np.ndarray, coarse: float, lowest: float, highest: float, counts=None) -> float:
    """The support (lattice spacings) from which particles of supports ``r`` (pixels; ``counts`` of each,
    default one) move up the pyramid: the highest of ``highest``, ``highest`` − 1, … ``lowest`` whose
    deposits (:func:`deposits`) fit :data:`DEPOSIT_BUDGET` or cost no more than ``lowest``'s.

    A particle sampled on a coarse level at r spacings per support is drawn to ~3 r⁻³ (L1; 3 % at r = 4,
    0.2 % at 8): where particles overlap, such errors average out, but a lone large particle keeps its
    own. Sampling finer costs r² per particle, which a sparse view affords and a dense one does not.
    """
    budget = max(DEPOSIT_BUDGET, deposits(r, coarse, lowest, counts))
    lift = highest
    while lift > lowest and deposits(r, coarse, lift, counts) > budget:
        lift -= 1.0
    return max(lift, lowest)


@dataclass
class ProjectionInputs:
    """What :func:`.sph_projection.project` scatters.

    ``regular`` and ``cut`` are ``ProjectionData`` structs (``cut``, the images integrated inside the box with
    sub-pixel rays, ``None`` without a box or for a view along a box axis); ``size`` the number of lattice
    floats; ``silhouette`` the box's rectangle ``(u0, u1, v0, v1)`` on the image plane (image-plane coordinates from
    the top-left corner), outside which the image is zero, or ``None`` where nothing needs to be cut away.
    """

    regular: object
    cut: object | None
    size: int
    silhouette: tuple[float, float, float, float] | None


def projection_inputs(
    struct,
    field,
    camera,
    width: int,
    height: int,
    device: str,
    attribute=None,
    thresholds=(4.0, 4.0, 8.0),
    clip=None,
):
    """Device structs of an SPH field's particles projected on ``camera``'s (orthographic) image plane.

    Parameters
    ----------
    struct
        The projection kernels' ``ProjectionData`` struct type (passed in by :mod:`.sph_projection`, which
        imports this module).
    field
        A :class:`~fieldscope.fields.sph.SphField`.
    camera
        The :class:`~fieldscope.render.camera.Camera`; must be orthographic.
    width, height
        Image size (pixels).
    attribute
        What is projected: ``None`` the masses (column density), else the name of a field whose mass-weighted
        column (m × value) is projected.
    thresholds
        ``(coarse, lowest, highest)``: the support in pixels below which a particle gets its exact pixel
        integral, and the range of supports in lattice spacings from which particles move up the pyramid
        (:mod:`.sph_projection`; :func:`lift_for` picks one); ``None`` gives every particle the exact pixel
        integral on the image lattice (the reference).
    clip
        The :class:`~fieldscope.render.clip.Clip` of a clipped projection: its box picks the particles the
        pyramid's sampling is priced by (:func:`lift_for`).

    Returns
    -------
    ProjectionInputs
    """
    if camera.projection != "ortho":
        raise InvalidParameterError("SPH projections need an orthographic camera (--camera ortho)")
    eye, right, up, forward = camera.frame()
    x0, x1, y0, y1 = camera.extent(width, height)
    pixel = (x1 - x0) / width
    axis = view_axis(forward) if field.periodic else None
    regular_set, cut_set = particle_sets(field, device, axis)
    weights = weights_array(field, device, attribute)
    # The image's top-left corner on the eye plane (the extent is in world right/up coordinates).
    corner = x0 * right + y1 * up + np.dot(eye, forward) * forward

    largest = max(regular_set.largest, 0.0 if cut_set is None else cut_set.largest)
    if thresholds is not None:
        coarse, lowest, highest = thresholds
        # A clipped projection prices only what meets its box, so the parts of a distributed render, or a
        # region read and the whole file, sample alike.
        sizes = regular_set.sizes if clip is None else _clip_sizes(field, regular_set, device, axis, clip)
        supports, counts = sizes
        thresholds = (coarse, lift_for(supports / pixel, coarse, lowest, highest, counts))
    levels = 1 if thresholds is None else pyramid.levels_for(largest / pixel, thresholds[1])
    level_dims = pyramid.dims((width, height), levels)
    start = pyramid.starts(level_dims)
    shared = _tables(field.kernel, thresholds, field.periodic, device)
    shared.update(
        level_start=wp.array(start[:-1].astype(np.int32), dtype=wp.int32, device=device),
        level_nx=wp.array(np.array([d[0] for d in level_dims], np.int32), dtype=wp.int32, device=device),
        level_ny=wp.array(np.array([d[1] for d in level_dims], np.int32), dtype=wp.int32, device=device),
    )
    lo, hi = (np.zeros(3), np.asarray(field.box, np.float64)) if field.periodic else (np.zeros(3), np.zeros(3))
    frame = [wp.vec3(*map(float, v)) for v in (corner - _origin(field), right, up, forward)]

    def on_plane(s: ParticleSet):
        p = struct()
        p.c = devices.empty(s.count, wp.vec3, device, "projected particle positions")
        p.m = devices.empty(s.count, wp.float32, device, "projected particle weights")
        p.h = s.h
        gather = s.source is not None
        source = s.source if gather else wp.zeros(1, dtype=wp.int32, device=device)
        devices.launch(image_plane_kernel(gather), s.count, [s.x, source, weights, *frame, p.c, p.m], device)
        for k, v in shared.items():
            setattr(p, k, v)
        p.levels = levels
        p.pixel = pixel
        p.coarse, p.lift = (1.0e30, 1.0e30) if thresholds is None else thresholds
        p.corner, p.right, p.up, p.forward = (wp.vec3(*map(float, v)) for v in (corner, right, up, forward))
        p.box_lo, p.box_hi = wp.vec3(*map(float, lo)), wp.vec3(*map(float, hi))
        return p

    regular = on_plane(regular_set)
    cut = None if cut_set is None else on_plane(cut_set)
    silhouette = None
    if axis is not None:
        corners = np.array(np.meshgrid(*[[0.0, b] for b in field.box], indexing="ij")).reshape(3, -1).T
        u, v = (corners - corner) @ right, (corners - corner) @ up
        silhouette = (u.min(), u.max(), v.min(), v.max())
    return ProjectionInputs(regular, cut, int(start[-1]), silhouette)


def silhouette_cover(silhouette, pixel: float, width: int, height: int) -> np.ndarray | None:
    """Each pixel's covered fraction of the box's silhouette ``(u0, u1, v0, v1)`` (image-plane units from the
    top-left corner, v up), ``(height, width)``; ``None`` where the silhouette covers the whole image."""
    u0, u1, v0, v1 = silhouette
    a = np.arange(width + 1) * pixel
    b = -np.arange(height + 1) * pixel
    cu = np.clip((np.minimum(a[1:], u1) - np.maximum(a[:-1], u0)) / pixel, 0.0, 1.0)
    cv = np.clip((np.minimum(b[:-1], v1) - np.maximum(b[1:], v0)) / pixel, 0.0, 1.0)
    if cu.min() >= 1.0 and cv.min() >= 1.0:
        return None
    return cv[:, None] * cu[None, :]

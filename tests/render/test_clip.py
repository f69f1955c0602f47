"""The clip range: adjacent boxes, rendered apart and composited, give the image of the whole.

For every renderer and mode of the shared ray prologue (grid DVR, the scalar kernels on grids, SPH and
Voronoi fields, the Voronoi walk and marches) the data is split by a plane into two boxes (by three planes
into four, one thinner than a step, for some), each box is rendered with ``render(clip=Clip(box))`` on the
whole's lattice, and the images are composited: DVR premultiplied *over*, front to back (the box on the
camera's side first); projections summed; MIP the NaN-aware maximum; slices the one drawn (finite). The
composite must equal the whole image to 1e-5, absolute, on values divided by the whole image's largest
magnitude. Early ray termination is off (``min_transmittance=0``): a box cannot know that the boxes in front
of it made the ray opaque.
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

import fieldscope as fs
from fieldscope import datasets
from fieldscope.render.camera import CameraParams
from fieldscope.render.clip import Clip
from fieldscope.render.integrators.common import MarchParams, ray_prologue, segment, segment_t

SIZE = 32
TOLERANCE = 1e-5
#: Where the split plane lies, as a fraction of the data's extent (off the voxel and lattice planes).
SPLIT = 0.43


@pytest.fixture(scope="module")
def fields() -> dict:
    return {
        "grid": datasets.load_demo("shells", n=32),
        "smooth": datasets.load_demo("marschner_lobb", n=24),
        "sph": datasets.load_demo("sph_clumps", n=2000),
        "voronoi": datasets.load_demo("voronoi_cloud", n=1500),
    }


def scene_of(mode: str, projection: str | None = None, renderer: str | dict | None = None, **render) -> fs.Scene:
    camera = fs.Camera(projection=projection, azimuth=25, elevation=15) if mode != "slice" else fs.Camera()
    spec = {"name": "resampled", "grid": 16} if renderer == "resampled" else renderer
    settings = dict(mode=mode, width=SIZE, height=SIZE, min_transmittance=0.0, renderer=spec)
    settings.update(render)
    return fs.Scene(camera=camera, render=fs.RenderSettings(**settings))


def slabs(field, axis: int, cuts: list[float]) -> list[Clip]:
    """The boxes between consecutive planes x[axis] = cut, low to high, reaching far past the data on every
    other side (the grid an SPH field is resampled to is larger than the particles' bounds)."""
    lo, hi = (np.asarray(b, dtype=np.float64) for b in field.bounds)
    lo, hi = lo - 100.0 * (hi - lo), hi + 100.0 * (hi - lo)
    planes = [lo[axis], *cuts, hi[axis]]
    boxes = []
    for a, b in zip(planes[:-1], planes[1:], strict=True):
        box_lo, box_hi = lo.copy(), hi.copy()
        box_lo[axis], box_hi[axis] = a, b
        boxes.append(Clip(tuple(box_lo), tuple(box_hi)))
    return boxes


def split_at(field, axis: int, fraction: float = SPLIT) -> float:
    lo, hi = field.bounds
    return float(lo[axis] + fraction * (hi[axis] - lo[axis]))


def composite(mode: str, front: np.ndarray, back: np.ndarray) -> np.ndarray:
    """The two boxes' images combined as a sort-last compositor does."""
    if mode == "dvr":  # premultiplied over, front to back
        return front + (1.0 - front[..., 3:4]) * back
    if mode == "projection":
        return front + back
    if mode == "mip":
        return np.fmax(front, back)
    return np.where(np.isfinite(front), front, back)  # slice: drawn in one box only


def assert_split_composites(field, scene: fs.Scene, axis: int, cuts: list[float] | None = None, **options):
    """Render the whole and the boxes between the planes x[axis] = cut (default: one plane, at ``SPLIT``);
    their composite, front to back, equals the whole."""
    cuts = cuts or [split_at(field, axis)]
    whole = fs.render(scene, field=field, device="cpu", **options)
    parts = [fs.render(scene, field=field, device="cpu", clip=box, **options).raw for box in slabs(field, axis, cuts)]
    camera = whole.scene.camera
    eye, _, _, forward = camera.frame()
    # The eye is outside the data: the boxes on its side come first (orthographic: against the view).
    high_first = forward[axis] < 0 if camera.projection == "ortho" else eye[axis] > cuts[-1]
    mode = scene.render.mode
    got = None
    for part in parts[::-1] if high_first else parts:
        got = part if got is None else composite(mode, got, part)
    image = whole.raw
    scale = float(np.nanmax(np.abs(image)))
    assert scale > 0
    np.testing.assert_array_equal(np.isnan(got), np.isnan(image))
    np.testing.assert_allclose(np.nan_to_num(got) / scale, np.nan_to_num(image) / scale, rtol=0, atol=TOLERANCE)
    # Both halves draw something of the data, or the test would prove nothing (a slice plane lies in one).
    if len(parts) == 2:
        drawn = [bool(np.abs(np.nan_to_num(part)).max() > 1e-3 * scale) for part in parts]
        assert drawn.count(True) == (1 if mode == "slice" and axis == "xyz".index(scene.render.slice_axis) else 2)


AXES = {"along": 2, "across": 0}  # the views look about −z: z-planes cut the rays, x-planes run beside them


@pytest.mark.parametrize("split", AXES)
@pytest.mark.parametrize("projection", ["ortho", "perspective"])
@pytest.mark.parametrize("skip_empty", [False, True])
@pytest.mark.parametrize("interpolation", ["nearest", "trilinear"])
def test_grid_dvr_boxes_composite_to_the_whole(fields, interpolation, skip_empty, projection, split):
    march = {"name": "grid_march", "skip_empty": skip_empty}
    scene = scene_of("dvr", projection, renderer=march, interpolation=interpolation)
    assert_split_composites(fields["grid"], scene, AXES[split])


@pytest.mark.parametrize("split", AXES)
def test_jittered_grid_dvr_boxes_composite_to_the_whole(fields, split):
    """A progressive frame jitters its rays and steps per (pixel, frame): every box draws the same streams.
    (One frame: the average of several frames' composites is not the composite of their averages.)"""
    assert_split_composites(fields["grid"], scene_of("dvr", "perspective"), AXES[split], first_frame=3)


@pytest.mark.parametrize(
    "kind, renderer, mode, interpolation",
    [
        ("grid", "grid_march", "dvr", "nearest"),
        ("grid", "grid_march", "dvr", "trilinear"),
        ("smooth", None, "projection", "trilinear"),
        ("smooth", None, "mip", "trilinear"),
        ("voronoi", "voronoi-linear", "dvr", "trilinear"),
        ("voronoi", "voronoi-walk", "dvr", "trilinear"),
    ],
)
def test_a_slab_thinner_than_a_step_composites(fields, kind, renderer, mode, interpolation):
    """Four boxes along the view, one 0.3 steps deep: its ta and tb cut one segment, the same one its
    neighbours cut; and one holding the last 0.2 steps of the rays that leave through z = lo, which cuts their
    last, shortened segment."""
    field = fields[kind]
    scene = scene_of(mode, renderer=renderer, interpolation=interpolation)
    step = fs.render(scene, field=field, device="cpu").scene.render.step
    middle = split_at(field, AXES["along"])
    cuts = [float(field.bounds[0][AXES["along"]]) + 0.2 * step, middle, middle + 0.3 * step]
    assert_split_composites(field, scene, AXES["along"], cuts)


@pytest.mark.parametrize("split", AXES)
@pytest.mark.parametrize("mode", ["mip", "projection", "slice"])
def test_grid_scalar_boxes_composite_to_the_whole(fields, mode, split):
    assert_split_composites(fields["smooth"], scene_of(mode), AXES[split])


@pytest.mark.parametrize("split", AXES)
@pytest.mark.parametrize(
    "renderer, mode",
    [
        ("projection", "mip"),
        ("projection", "projection"),
        ("projection", "slice"),
        ("resampled", "dvr"),
        ("resampled", "mip"),
        ("resampled", "projection"),
        ("resampled", "slice"),
    ],
)
def test_sph_boxes_composite_to_the_whole(fields, renderer, mode, split):
    assert_split_composites(fields["sph"], scene_of(mode, renderer=renderer), AXES[split])


VORONOI = [
    ("voronoi-walk", "dvr"),
    ("voronoi-walk", "mip"),
    ("voronoi-walk", "projection"),
    *((r, m) for r in ("voronoi-nearest", "voronoi-linear") for m in ("dvr", "mip", "projection", "slice")),
    ("projection", "mip"),
    ("projection", "projection"),
    ("projection", "slice"),
]


@pytest.mark.parametrize("split", AXES)
@pytest.mark.parametrize("renderer, mode", VORONOI)
def test_voronoi_boxes_composite_to_the_whole(fields, renderer, mode, split):
    assert_split_composites(fields["voronoi"], scene_of(mode, renderer=renderer), AXES[split])


@pytest.mark.parametrize(
    "kind, renderer, mode",
    [
        ("grid", None, "dvr"),
        ("smooth", None, "mip"),
        ("smooth", None, "projection"),
        ("smooth", None, "slice"),
        ("voronoi", "voronoi-walk", "dvr"),
        ("voronoi", "voronoi-walk", "mip"),
        ("voronoi", "voronoi-linear", "projection"),
    ],
)
def test_a_clip_box_outside_the_data_draws_nothing(fields, kind, renderer, mode):
    field = fields[kind]
    hi = np.asarray(field.bounds[1], dtype=np.float64)
    away = Clip(tuple(hi + 1.0), tuple(hi + 2.0))
    raw = fs.render(scene_of(mode, renderer=renderer), field=field, device="cpu", clip=away).raw
    if mode in ("dvr", "projection"):
        np.testing.assert_array_equal(raw, 0.0)
    else:
        assert np.all(np.isnan(raw))


@pytest.mark.parametrize("kind, mode", [("grid", "dvr"), ("smooth", "projection"), ("voronoi", "dvr")])
def test_the_data_bounds_as_lattice_box_are_the_default(fields, kind, mode):
    """Clip(lattice = the data's bounds) draws what the default lattice (the field's own bounds) draws, and a
    clip box holding all the data draws the image without a clip, bit for bit."""
    field = fields[kind]
    renderer = "voronoi-nearest" if kind == "voronoi" else None
    scene = scene_of(mode, renderer=renderer)
    lo, hi = (tuple(float(x) for x in b) for b in field.bounds)
    low = slabs(field, AXES["along"], [split_at(field, AXES["along"])])[0]
    lattice = Clip(low.lo, low.hi, lattice_lo=lo, lattice_hi=hi)
    np.testing.assert_array_equal(
        fs.render(scene, field=field, device="cpu", clip=lattice).raw,
        fs.render(scene, field=field, device="cpu", clip=low).raw,
    )
    everything = Clip(tuple(x - 1.0 for x in lo), tuple(x + 1.0 for x in hi), lattice_lo=lo, lattice_hi=hi)
    np.testing.assert_array_equal(
        fs.render(scene, field=field, device="cpu", clip=everything).raw,
        fs.render(scene, field=field, device="cpu").raw,
    )


@wp.kernel
def _sample_places(
    cam: CameraParams,
    mp: MarchParams,
    lo: wp.vec3,
    hi: wp.vec3,
    t_segment: wp.array2d(dtype=wp.float32),
    t_alone: wp.array2d(dtype=wp.float32),
    cut: wp.array(dtype=wp.int32),
):
    pid = wp.tid()
    r = ray_prologue(cam, mp, pid, lo, hi)
    for k in range(r.first, wp.min(r.end, r.first + t_segment.shape[1])):
        t, seg, exact = segment(r, k)
        t_segment[pid, k - r.first] = t
        t_alone[pid, k - r.first] = segment_t(r, k)
    if r.head >= 0 and r.tail < r.nfull:
        cut[pid] = 1


def test_segment_t_is_the_sample_that_segment_gives(device):
    """:func:`segment_t` (the SPH walk's sample places) equals :func:`segment`'s t bit for bit on every
    drawn segment: full ones, the last shortened one, and those a clip slab cuts at both ends."""
    from fieldscope.render.renderers.base import march_params

    scene = scene_of("dvr", step=0.07, frames=2)
    mp = march_params(scene, frame=1, clip=Clip((0.31, -1.0, -1.0), (0.62, 2.0, 2.0), (0.0,) * 3, (1.0,) * 3))
    cam = scene.camera.framed(np.array([[0.0] * 3, [1.0] * 3]), 1.0).params(SIZE, SIZE)
    shape = (SIZE * SIZE, 32)  # every segment of the slab: its depth over the step is below 32 on any ray
    t_segment = wp.full(shape, np.nan, dtype=wp.float32, device=device)
    t_alone = wp.full(shape, np.nan, dtype=wp.float32, device=device)
    cut = wp.zeros(SIZE * SIZE, dtype=wp.int32, device=device)
    lo, hi = wp.vec3(0.0, 0.0, 0.0), wp.vec3(1.0, 1.0, 1.0)
    wp.launch(_sample_places, SIZE * SIZE, [cam, mp, lo, hi, t_segment, t_alone, cut], device=device)
    a, b = t_segment.numpy(), t_alone.numpy()
    assert np.isfinite(a).sum() > SIZE * SIZE and cut.numpy().sum() > SIZE
    np.testing.assert_array_equal(a, b)
    mp.clip = 0  # whole rays: the last segment of each is the shortened one
    wp.launch(_sample_places, SIZE * SIZE, [cam, mp, lo, hi, t_segment, t_alone, cut], device=device)
    np.testing.assert_array_equal(t_segment.numpy(), t_alone.numpy())

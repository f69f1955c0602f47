"""The clip range on phase-space sheets (issue 15): the images of two adjacent boxes composite to the whole.

Each box draws only the chords of its rays inside it. Composited front to back — the sum for the column
density, premultiplied *over* for DVR, the box on the camera's side first — they give the image of the
whole: to float32 rounding for the exact renderers (column density, ``psea-exact``); for Kaehler's k-buffer
(``psea``) the optical depth composites exactly under a linear extinction, while the colour of the events
beyond the k-buffer is classified per depth slice, which boxes cut differently than the whole does.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import warp as wp

import fieldscope as fs
from fieldscope.datasets import sheet
from fieldscope.render.clip import Clip
from fieldscope.render.integrators import psea, psea_plan

#: Where the boxes meet: off the 16³ lattice's planes (spacing 6.25) and off the box's centre.
SPLIT = 43.0
WIDTH, HEIGHT = 48, 40
#: Log-density colours, fairly transparent (α ≤ 0.4): the back box shows through the front one.
LOG_TF = fs.TransferFunction(scale="log", vmin=0.1, vmax=100.0, unit_distance=100.0)
#: Absorption only: constant colour, extinction linear in ρ (the densities, at most 1.7 × 10⁵ at the
#: caustics, stay below vmax).
ABSORPTION = fs.TransferFunction(
    colors=[(0, 1, 1, 1), (1, 1, 1, 1)], opacity=[(0, 0), (1, 1)], scale="linear", vmin=0.0, vmax=2.0e5,
    unit_distance=0.005,
)  # fmt: skip
#: (projection, camera, axis split): looking along −z, a split in x lies across the view, one in z along it.
VIEWS = [
    pytest.param(proj, az, el, axis, id=f"{proj}-{name}")
    for proj in ("ortho", "perspective")
    for az, el, axis, name in ((0, 0, 0, "across"), (0, 0, 2, "along"), (30, 20, 0, "oblique"))
]


@functools.cache
def field():
    """The Zel'dovich demo at 16³ particles (past shell crossing: folds and multi-stream regions)."""
    return sheet(n=16)


def boxes(axis: int) -> tuple[Clip, Clip]:
    """The data's box (0–100 per axis) cut at :data:`SPLIT` along ``axis``: the low part, the high part."""
    hi, lo = [100.0] * 3, [0.0] * 3
    hi[axis] = lo[axis] = SPLIT
    return Clip((0.0,) * 3, tuple(hi)), Clip(tuple(lo), (100.0,) * 3)


def render(camera, device, mode="dvr", tf=LOG_TF, clip=None, **settings) -> np.ndarray:
    """The raw image; no early ray termination (it stops the whole and each box at different places)."""
    scene = fs.Scene(camera=camera, transfer=tf, render=fs.RenderSettings(
        width=WIDTH, height=HEIGHT, mode=mode, min_transmittance=0.0, **settings))  # fmt: skip
    return fs.render(scene, field=field(), device=device, clip=clip).raw


def camera_and_boxes(proj, az, el, axis):
    """The camera, and the two boxes, the one on the camera's side first.

    An orthographic view keeps the height of the bounding sphere's framing (1.08 × the box's diagonal), the
    view the k-buffer's composite errors were measured in: the default framing of a view along an axis fits
    the box face instead, and on those pixels the along-the-view split measures 1.40× the whole's error.
    """
    height = 1.08 * float(np.linalg.norm(np.ptp(field().bounds, axis=0))) if proj == "ortho" else None
    camera = fs.Camera(projection=proj, azimuth=az, elevation=el, ortho_height=height)
    eye = camera.framed(field().bounds, WIDTH / HEIGHT).frame()[0]
    low, high = boxes(axis)
    return camera, ((high, low) if eye[axis] > SPLIT else (low, high))


def over(front: np.ndarray, back: np.ndarray) -> np.ndarray:
    """Premultiplied RGBA ``front`` over ``back``."""
    return front + (1.0 - front[..., 3:4]) * back


@pytest.mark.parametrize("proj, az, el, axis", VIEWS)
def test_column_densities_of_adjacent_boxes_add_to_the_whole(device, proj, az, el, axis):
    camera, (near, far) = camera_and_boxes(proj, az, el, axis)
    whole = render(camera, device, "projection", renderer="psea")
    parts = [render(camera, device, "projection", renderer="psea", clip=c) for c in (near, far)]
    assert all(p.max() > 0.05 * whole.max() for p in parts)  # both boxes hold some of the mass in view
    np.testing.assert_allclose(parts[0] + parts[1], whole, rtol=0, atol=1e-5 * whole.max())


@pytest.mark.parametrize("proj, az, el, axis", VIEWS)
def test_exact_dvr_of_adjacent_boxes_composites_to_the_whole(device, proj, az, el, axis):
    camera, (near, far) = camera_and_boxes(proj, az, el, axis)
    whole = render(camera, device, renderer="psea-exact")
    front, back = (render(camera, device, renderer="psea-exact", clip=c) for c in (near, far))
    assert 0.2 < whole[..., 3].max() < 0.9 and front[..., 3].max() > 0.05 and back[..., 3].max() > 0.05
    np.testing.assert_allclose(over(front, back), whole, rtol=0, atol=1e-5)


@pytest.mark.parametrize("proj, az, el, axis", VIEWS)
def test_kbuffer_dvr_of_adjacent_boxes_keeps_the_optical_depth_and_the_error(device, proj, az, el, axis):
    """Kaehler's k-buffer with few events (k = 4) and slices (32), so most events go to the slices.

    The optical depth the slices carry is exact for any k (ALGORITHMS.md §2), so under a linear extinction
    the boxes composite to the whole to float32 rounding (measured ≤ 3 × 10⁻⁷), and both to the exact
    image to the rounding of the slices' float32 moments (≤ 2.5 × 10⁻⁵, as in test_psea).
    Colours are not: each box resolves its own k nearest events exactly, and the depth slice the boxes'
    boundary cuts is classified once per box at that box's mean density, not once at the slice's. Neither
    is nearer the truth, so the test is that the composite's error against ``psea-exact`` stays that of the
    whole image (measured: 0.97–1.08× of it, the whole's own error being 0.019–0.030 in α and colour).
    """
    camera, (near, far) = camera_and_boxes(proj, az, el, axis)
    kbuffer = dict(renderer="psea", k=4, voxel_slices=32)
    whole = render(camera, device, tf=ABSORPTION, **kbuffer)
    exact = render(camera, device, tf=ABSORPTION, renderer="psea-exact")
    parts = (render(camera, device, tf=ABSORPTION, clip=c, **kbuffer) for c in (near, far))
    assert 0.2 < whole[..., 3].max() < 0.9
    np.testing.assert_allclose(over(*parts), whole, rtol=0, atol=1e-5)
    np.testing.assert_allclose(whole, exact, rtol=0, atol=3e-5)

    whole = render(camera, device, **kbuffer)
    exact = render(camera, device, renderer="psea-exact")
    composite = over(*(render(camera, device, clip=c, **kbuffer) for c in (near, far)))
    whole_error, composite_error = np.abs(whole - exact).max(), np.abs(composite - exact).max()
    assert whole_error > 5e-3  # the slices do approximate here
    assert composite_error < 1.25 * whole_error


def test_a_clip_box_outside_the_data_draws_an_empty_image(device):
    camera = fs.Camera(projection="perspective", azimuth=30, elevation=20)
    outside = Clip((150.0, 0.0, 0.0), (250.0, 100.0, 100.0))  # beside the box, in view
    assert np.all(render(camera, device, "projection", renderer="psea", clip=outside) == 0)
    for renderer in ("psea", "psea-exact"):
        assert np.all(render(camera, device, renderer=renderer, clip=outside) == 0)


def test_the_plan_culls_blocks_outside_the_clip_box_and_keeps_the_slices_of_the_whole():
    """Boxes must share one layout of log-depth slices to composite: the depth range of the whole data."""
    scene = fs.Scene(camera=fs.Camera(azimuth=30, elevation=20), render=fs.RenderSettings(width=96, height=80))
    big = sheet(n=24)  # 3³ blocks of 8³ cubes
    cam = scene.resolved(big).camera.params(96, 80)
    whole = psea_plan.plan(big, cam, 96, 80, "cpu")
    corner = psea_plan.plan(big, cam, 96, 80, "cpu", clip=Clip((0.0,) * 3, (30.0,) * 3))
    nowhere = psea_plan.plan(big, cam, 96, 80, "cpu", clip=Clip((200.0,) * 3, (300.0,) * 3))
    assert 0 < len(corner.pair_inst) < len(whole.pair_inst) and len(nowhere.pair_inst) == 0
    assert (corner.z_near, corner.z_far) == (whole.z_near, whole.z_far) == (nowhere.z_near, nowhere.z_far)
    assert whole.clip_lo is None and np.array_equal(corner.clip_hi, [30.0] * 3)


def test_the_kernel_clips_alone_when_blocks_are_not_culled(device):
    """The per-chord clip decides; culling only skips work: with culling off the clipped image is the same."""
    camera = fs.Camera(projection="perspective", azimuth=30, elevation=20)
    near, _ = boxes(0)
    for mode, renderer in (("projection", "psea"), ("dvr", "psea-exact")):
        culled = render(camera, device, mode, renderer=renderer, clip=near)
        np.testing.assert_array_equal(render(camera, device, mode, renderer=renderer, clip=near, cull=False), culled)


def test_the_cuda_work_layout_clips_alike(device):
    """CUDA's layout (each (tile, block) pair over CUDA_SPLIT threads), run on one thread, clips the same."""
    camera = fs.Camera(projection="perspective", azimuth=30, elevation=20)
    near, _ = boxes(2)
    clipped = render(camera, device, "projection", renderer="psea", clip=near)
    scene = fs.Scene(camera=camera, render=fs.RenderSettings(width=WIDTH, height=HEIGHT, mode="projection"))
    cam = scene.resolved(field()).camera.params(WIDTH, HEIGHT)
    work, units = psea_plan.plan(field(), cam, WIDTH, HEIGHT, device, clip=near).work(device, per_pair=True)
    tg = psea_plan._targets(device, False)
    tg.column = wp.zeros(WIDTH * HEIGHT, dtype=wp.float32, device=device)
    inputs = [0, cam, field().device_arg(device), work, tg]
    wp.launch(psea.sheet_raster_kernel("column"), dim=units * work.split, inputs=inputs, device=device)
    np.testing.assert_allclose(tg.column.numpy().reshape(HEIGHT, WIDTH), clipped, rtol=1e-5, atol=1e-6 * clipped.max())


def _meeting(whole, clip) -> np.ndarray:
    """The blocks of ``whole`` with an image (periodic shift, clipped to the box) meeting ``clip``'s box."""
    lo, hi, nb = psea_plan.block_bounds(whole, "cpu")
    box, meets = whole.box, np.zeros(nb**3, bool)
    for shift in np.array(np.meshgrid(*[[-box, 0.0, box]] * 3)).T.reshape(-1, 3):
        a, b = np.clip(lo + shift, 0.0, box), np.clip(hi + shift, 0.0, box)
        inside = np.all((lo + shift < box) & (hi + shift > 0.0), axis=1)
        meets |= inside & np.all((a < np.array(clip.hi) + 1e-3) & (b > np.array(clip.lo) - 1e-3), axis=1)
    return np.flatnonzero(meets)


@pytest.mark.parametrize(("renderer", "mode"), [("psea-exact", "dvr"), ("psea", "projection"), ("psea", "dvr")])
def test_a_sheet_held_in_blocks_draws_what_the_whole_draws(device, renderer, mode):
    """A sheet holding only some Lagrangian blocks (an MPI rank's, with the whole's block boxes and sample)
    draws a clip box its blocks cover as the whole sheet does, to the bit; holding all, the whole image."""
    whole = sheet(n=32)  # 4³ blocks
    camera = fs.Camera(azimuth=25, elevation=15)
    scene = fs.Scene(camera=camera, transfer=LOG_TF, render=fs.RenderSettings(
        width=WIDTH, height=HEIGHT, mode=mode, min_transmittance=0.0, renderer=renderer))  # fmt: skip
    every = whole.keeping(np.arange(4**3))
    assert np.array_equal(fs.render(scene, field=every, device=device).raw,
                          fs.render(scene, field=whole, device=device).raw)  # fmt: skip
    clip = Clip((0.0,) * 3, (100.0, 30.0, 100.0))
    kept = _meeting(whole, clip)
    assert 0 < len(kept) < 4**3
    part = whole.keeping(kept)
    assert len(part.positions) == len(kept) * 9**3 and np.array_equal(part.sample_values(), whole.sample_values())
    np.testing.assert_array_equal(
        fs.render(scene, field=part, device=device, clip=clip).raw,
        fs.render(scene, field=whole, device=device, clip=clip).raw,
    )


def test_a_sheet_held_in_blocks_refuses_the_cubes_it_does_not_hold():
    from fieldscope.errors import DataError

    part = sheet(n=16).keeping([0])
    assert part.cube_vertices([0]).shape == (1, 6, 4, 3)
    with pytest.raises(DataError, match="does not hold"):
        part.cube_vertices([15])  # a cube of block 1 along z

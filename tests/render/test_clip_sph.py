"""The clip range for SPH: two adjacent boxes rendered apart and composited equal the whole.

DVR composites front to back (premultiplied *over*), projections add. The exact renderers match the
whole to 1e-5 of the image's maximum; the stochastic renderer matches it in distribution.
"""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope import datasets
from fieldscope.errors import InvalidParameterError
from fieldscope.fields import SphField
from fieldscope.render.clip import Carry, Clip
from fieldscope.render.integrators.sph_projection import project
from fieldscope.render.renderers.stochastic import StochasticOptions


def halves(field, axis: int, at: float):
    """The field's bounds cut in two across ``axis`` at fraction ``at`` of their extent: (low box, high box)."""
    lo, hi = (np.array(b, dtype=np.float64) for b in field.bounds)
    cut = lo[axis] + at * (hi[axis] - lo[axis])
    a_hi, b_lo = hi.copy(), lo.copy()
    a_hi[axis] = b_lo[axis] = cut
    return Clip(tuple(lo), tuple(a_hi)), Clip(tuple(b_lo), tuple(hi))


def over(front: np.ndarray, back: np.ndarray) -> np.ndarray:
    """Premultiplied RGBA ``front`` over ``back``."""
    return front + (1.0 - front[..., 3:4]) * back


def dvr_scene(azimuth: float, elevation: float, **render) -> fs.Scene:
    settings = dict(width=24, height=20, min_transmittance=0.0, **{"step": 0.02, **render})
    return fs.Scene(
        camera=fs.Camera(projection="ortho", azimuth=azimuth, elevation=elevation),
        render=fs.RenderSettings(**settings),
    )


def composite(scene, field, device, axis, at, **kw):
    """(whole, low box over high box or the reverse, whichever the rays meet first), both raw."""
    whole = fs.render(scene, field=field, device=device, **kw)
    low, high = (fs.render(scene, field=field, device=device, clip=c, **kw).raw for c in halves(field, axis, at))
    forward = whole.scene.camera.frame()[3]
    joined = over(low, high) if forward[axis] > 0 else over(high, low)
    return whole, joined, (low, high)


# Views along −z (azimuth 0, elevation 0), along −x (azimuth 90) and oblique; split planes across the view
# (depth split) and along it (image-plane split), never through a pixel centre.
VIEWS = [((0.0, 0.0), 2, 0.437), ((0.0, 0.0), 0, 0.531), ((90.0, 0.0), 0, 0.462), ((30.0, 20.0), 1, 0.473)]


@pytest.mark.parametrize(("view", "axis", "at"), VIEWS)
def test_exact_sph_dvr_boxes_composite_to_the_whole(device, view, axis, at):
    field = datasets.sph_clumps(n=4000, clumps=4, seed=2)
    whole, joined, (low, high) = composite(dvr_scene(*view, normalise=False), field, device, axis, at)
    assert whole.renderer == "exact" and whole.raw[..., 3].max() > 0.3
    assert low[..., 3].max() > 0.05 and high[..., 3].max() > 0.05  # both boxes draw something
    np.testing.assert_allclose(joined, whole.raw, rtol=0, atol=1e-5 * whole.raw.max())


def test_exact_sph_dvr_boxes_composite_to_the_whole_in_perspective(device):
    """Perspective rays all cross a depth plane: the lattice of each is anchored at the data's bounds."""
    field = datasets.sph_clumps(n=4000, clumps=4, seed=2)
    scene = dvr_scene(20.0, 10.0, normalise=False)
    scene = scene.model_copy(update=dict(camera=fs.Camera(projection="perspective", azimuth=20.0, elevation=10.0)))
    whole, joined, _ = composite(scene, field, device, 2, 0.52)
    assert whole.raw[..., 3].max() > 0.3
    np.testing.assert_allclose(joined, whole.raw, rtol=0, atol=1e-5 * whole.raw.max())


def test_exact_multiphase_dvr_boxes_composite_to_the_whole(device):
    """Phases mix per segment (extinctions add): a cut segment's exact α mixes them the same way."""
    field = datasets.bubble(n=6000)
    scene = dvr_scene(30.0, 20.0, renderer="exact", step=0.03)
    whole, joined, _ = composite(scene, field, device, 2, 0.41)
    assert whole.scene.phases and whole.raw[..., 3].max() > 0.3
    np.testing.assert_allclose(joined, whole.raw, rtol=0, atol=1e-5 * whole.raw.max())


def test_no_clip_and_a_clip_holding_everything_draw_the_same_image(device):
    field = datasets.sph_clumps(n=2000, clumps=3, seed=1)
    scene = dvr_scene(30.0, 20.0, normalise=False)
    lo, hi = field.bounds
    plain = fs.render(scene, field=field, device=device).raw
    big = fs.render(scene, field=field, device=device, clip=Clip(tuple(lo - 1), tuple(hi + 1))).raw
    np.testing.assert_array_equal(big, plain)
    empty = fs.render(scene, field=field, device=device, clip=Clip(tuple(hi + 1), tuple(hi + 2))).raw
    assert not empty.any()


def projection_camera(azimuth: float, elevation: float) -> fs.Camera:
    return fs.Camera(
        projection="ortho", target=(0.5, 0.5, 0.5), ortho_height=1.2, distance=2.0, azimuth=azimuth, elevation=elevation
    )


@pytest.mark.parametrize("preset", ["quality", "exact"])
@pytest.mark.parametrize(("view", "axis", "at"), VIEWS)
def test_sph_column_density_of_boxes_adds_to_the_whole(device, view, axis, at, preset):
    """Particles the split plane cuts scatter into both boxes, each deposit scaled by its ray's fraction
    inside; the fractions of the two boxes sum to one along every ray."""
    field = datasets.sph_clumps(n=6000, clumps=4, seed=2)
    cam = projection_camera(*view)
    whole = project(field, cam, 40, 40, device, preset=preset)
    parts = [project(field, cam, 40, 40, device, preset=preset, clip=c) for c in halves(field, axis, at)]
    assert whole.max() > 0 and min(p.max() for p in parts) > 0.05 * whole.max()
    np.testing.assert_allclose(parts[0] + parts[1], whole, rtol=0, atol=1e-5 * whole.max())


def test_boxes_meeting_at_a_t_junction_add_to_the_whole(device):
    """Four boxes, the planes across x = 0.557 staggered (a k-d tree's leaves): a pixel at a particle's rim,
    whose centre ray misses the support, goes to one box, which must be one the support reaches (it went to
    the box of the ray's closest approach, which may lie beyond the support: 1.3 % of a pixel was lost)."""
    f = datasets.load_demo("sph_clumps", n=4000)
    field = SphField(f.positions, f.support, f.masses, kernel=f.kernel)
    settings = fs.RenderSettings(mode="projection", width=40, height=40)
    scene = fs.Scene(camera=fs.Camera(projection="ortho", azimuth=0, elevation=15), render=settings)
    whole = fs.render(scene, field=field, device=device).raw
    far = 100.0
    boxes = []
    for (x0, x1), y in (((-far, 0.557), 0.586), ((0.557, far), 0.448)):
        boxes += [Clip((x0, -far, -far), (x1, y, far)), Clip((x0, y, -far), (x1, far, far))]
    parts = [fs.render(scene, field=field, device=device, clip=c).raw for c in boxes]
    np.testing.assert_allclose(sum(parts), whole, rtol=0, atol=1e-5 * whole.max())


def test_clipped_projections_keep_the_mass_inside_the_box(device):
    """A lone particle cut in half by a depth plane puts half its mass in each box."""
    field = SphField(
        np.array([[0.5, 0.5, 0.5]]), np.array([0.2]), np.array([2.0]), densities=np.array([1.0]), kernel="cubic"
    )
    cam = projection_camera(0.0, 0.0)
    low, high = (project(field, cam, 48, 48, device, clip=c) for c in halves(field, 2, 0.5))
    pixel = 1.2 / 48
    assert low.sum() * pixel**2 == pytest.approx(1.0, rel=2e-3)
    np.testing.assert_allclose(low, high, rtol=0, atol=1e-5 * low.max())  # the kernel is even in depth


def test_periodic_images_are_clipped_too(device):
    """Periodic images a box face cuts integrate inside the periodic box and the clip box both."""
    rng = np.random.default_rng(3)
    pos = rng.uniform(0.0, 1.0, (300, 3))
    field = SphField(pos, rng.uniform(0.05, 0.2, 300), np.full(300, 1 / 300), box=1.0, kernel="cubic")
    assert field.periodic
    cam = projection_camera(30.0, 20.0)
    whole = project(field, cam, 32, 32, device)
    parts = [project(field, cam, 32, 32, device, clip=c) for c in halves(field, 0, 0.47)]
    np.testing.assert_allclose(parts[0] + parts[1], whole, rtol=0, atol=1e-5 * whole.max())


def test_attribute_means_composite_through_their_two_sums(device):
    """A mass-weighted mean is Σ m A / Σ m: boxes add numerators and denominators, then divide."""
    field = datasets.sph_clumps(n=4000, clumps=3, seed=4).select("temperature")
    cam = projection_camera(30.0, 20.0)
    settings = fs.RenderSettings(mode="projection", width=32, height=32)
    whole = fs.render(fs.Scene(camera=cam, render=settings), field=field, device=device)
    num = den = 0.0
    for c in halves(field, 2, 0.52):
        num = num + project(field, cam, 32, 32, device, "temperature", clip=c)
        den = den + project(field, cam, 32, 32, device, clip=c)
    mean = np.where(den > 0, num / np.maximum(den, 1e-38), np.nan)
    seen = np.isfinite(whole.raw)
    np.testing.assert_array_equal(np.isfinite(mean), seen)
    np.testing.assert_allclose(mean[seen], whole.raw[seen], rtol=1e-4)


def test_stochastic_boxes_composite_to_the_whole_in_distribution(device):
    """Frame by frame, low box over high box is a draw of the whole's image (the same rays, other random
    numbers). Over F independent frames of each, the per-pixel means differ by z = Δ / √(s²_a/F + s²_b/F);
    for the same distribution Σ z² / pixels ≈ 1 (bound 1.5 at F = 48, ~700 drawn pixels; 1.07 measured) and
    the image mean's |z| < 4. The bound rejects a wrong composite (the back box not attenuated by the front
    one: Σ z² / pixels = 23)."""
    field = datasets.bubble(n=6000)
    options = StochasticOptions(sampling="uniform", p_max=0.3)
    scene = dvr_scene(30.0, 20.0, renderer=options, step=0.03)
    frames = 48
    low_box, high_box = halves(field, 2, 0.41)

    def frame(k, clip=None):
        r = fs.render(scene, field=field, device=device, first_frame=k, clip=clip)
        assert r.scene.render.renderer.p_max == 0.3
        return r.raw

    whole = np.stack([frame(1 + k) for k in range(frames)])
    # Other frame indices: other random draws, the same jitter statistics.
    low = np.stack([frame(1001 + k, low_box) for k in range(frames)])
    high = np.stack([frame(1001 + k, high_box) for k in range(frames)])
    forward = fs.render(scene, field=field, device=device).scene.camera.frame()[3]
    assert forward[2] < 0  # the rays meet the high box first

    def agreement(joined):
        diff = joined.mean(axis=0) - whole.mean(axis=0)
        var = (joined.var(axis=0, ddof=1) + whole.var(axis=0, ddof=1)) / frames
        drawn = var > 1e-12
        chi2 = float(np.mean(diff[drawn] ** 2 / var[drawn]))
        means_a, means_b = joined.mean(axis=(1, 2, 3)), whole.mean(axis=(1, 2, 3))
        z = (means_a.mean() - means_b.mean()) / np.sqrt((means_a.var(ddof=1) + means_b.var(ddof=1)) / frames)
        return chi2, float(z), int(drawn.sum())

    chi2, z, drawn = agreement(over(high, low))
    assert drawn > 500 and whole.std(axis=0).max() > 0.02  # really stochastic, over many pixels
    assert chi2 < 1.5 and abs(z) < 4.0, (chi2, z)
    wrong_chi2, wrong_z, _ = agreement(high + low)
    assert wrong_chi2 > 3.0 or abs(wrong_z) > 6.0, (wrong_chi2, wrong_z)


def in_turn(scene, field, device, boxes, **kw) -> np.ndarray:
    """The boxes drawn one after another, front to back, each from the rays' state the last one left
    (:class:`~fieldscope.render.clip.Carry`): the last box's raw image."""
    carry = Carry.fresh(scene.render.width * scene.render.height)
    for clip in boxes:
        part = fs.render(scene, field=field, device=device, clip=clip, carry=carry, **kw)
    return part.raw


def front_to_back(scene, field, device, axis, at):
    low, high = halves(field, axis, at)
    forward = fs.render(scene.model_copy(update=dict(render=scene.render.model_copy(update=dict(width=2, height=2)))),
                        field=field, device=device).scene.camera.frame()[3]  # fmt: skip
    return [low, high] if forward[axis] > 0 else [high, low]


IMPORTANCE = StochasticOptions(sampling="importance", p_min=0.02, p_max=0.5)


@pytest.mark.parametrize(("view", "axis", "at"), VIEWS)
def test_stochastic_boxes_drawn_in_turn_are_the_whole_image(device, view, axis, at):
    """With each ray's state carried from box to box, the view probability p_t = 1 − (1 − T)² sees the
    transmittance in front of the box and the draws are keyed on the whole ray's chunks: two boxes drawn
    in turn give the one-box image at the same seed and frame, not only one of the same distribution."""
    field = datasets.bubble(n=6000)
    scene = dvr_scene(*view, renderer=IMPORTANCE, step=0.03)
    for frame in (0, 3):  # the first (centred) and a jittered frame
        whole = fs.render(scene, field=field, device=device, first_frame=frame).raw
        joined = in_turn(scene, field, device, front_to_back(scene, field, device, axis, at), first_frame=frame)
        assert whole.std() > 0.02
        np.testing.assert_allclose(joined, whole, rtol=0, atol=1e-5 * whole.max())


def test_stochastic_boxes_thinner_than_a_chunk_in_perspective_are_the_whole_image(device):
    """Three boxes, the middle one thinner than a chunk of samples (chunks then start in one box and end in
    the next but one), seen in perspective from inside the data, with phases: the image of the whole."""
    field = datasets.bubble(n=6000)
    scene = fs.Scene(
        camera=fs.Camera(projection="perspective", azimuth=20, elevation=10, distance=0.45),
        render=fs.RenderSettings(width=20, height=18, min_transmittance=0.0, step=0.01, renderer=IMPORTANCE),
    )
    lo, hi = (np.array(b, dtype=np.float64) for b in field.bounds)
    cuts = lo[2] + np.array([0.0, 0.47, 0.52, 1.0]) * (hi[2] - lo[2])  # 0.05 of the extent: ~4 steps
    boxes = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        box_lo, box_hi = lo.copy(), hi.copy()
        box_lo[2], box_hi[2] = a, b
        boxes.append(Clip(tuple(box_lo), tuple(box_hi)))
    whole = fs.render(scene, field=field, device=device)
    eye = whole.scene.camera.frame()[0]
    assert lo[2] < eye[2] < hi[2]  # the eye is inside: front to back is not one way for every ray...
    # ...but the k-d order is (the eye's side first at each split): slabs by their distance from the eye.
    order = sorted(boxes, key=lambda c: max(c.lo[2] - eye[2], eye[2] - c.hi[2], 0.0))
    joined = in_turn(scene, field, device, order)
    assert whole.scene.phases
    np.testing.assert_allclose(joined, whole.raw, rtol=0, atol=1e-5 * whole.raw.max())


def test_stochastic_boxes_composited_apart_are_not_the_whole_image(device):
    """The control: drawn at once and composited, each box's p_t starts from T = 1 and the draws differ."""
    field = datasets.bubble(n=6000)
    scene = dvr_scene(30.0, 20.0, renderer=IMPORTANCE, step=0.03)
    whole = fs.render(scene, field=field, device=device).raw
    front, back = (
        fs.render(scene, field=field, device=device, clip=c).raw for c in front_to_back(scene, field, device, 2, 0.41)
    )
    assert np.abs(over(front, back) - whole).max() > 100 * 1e-5 * whole.max()


def test_only_a_renderer_that_carries_takes_a_carry(device):
    field = datasets.bubble(n=500)
    scene = dvr_scene(0.0, 0.0, renderer="exact")
    low, _ = halves(field, 2, 0.5)
    with pytest.raises(InvalidParameterError, match="does not carry rays"):
        fs.render(scene, field=field, device=device, clip=low, carry=Carry.fresh(24 * 20))

"""Oracles for grid DVR: constant slab, empty-space skipping, tiling, progressive frames."""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.fields import GridField
from fieldscope.render.transfer import TransferFunction

COLOUR = (0.2, 0.5, 0.8)


def slab(rho: float = 0.5, depth: float = 1.0) -> GridField:
    """Constant density ρ in [0, 1] × [0, 1] × [0, depth]."""
    return GridField(np.full((4, 4, 8), rho, dtype=np.float32), spacing=(0.25, 0.25, depth / 8))


def slab_scene(kappa: float, step: float, **render) -> fs.Scene:
    tf = TransferFunction(
        colors=[(0.0, *COLOUR), (1.0, *COLOUR)],
        opacity=[(0.0, 0.0), (1.0, 1.0)],
        vmin=0.0,
        vmax=1.0,
        unit_distance=1.0 / kappa,
    )
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, ortho_height=0.5, target=(0.5, 0.5, 0.5))
    settings = dict(width=16, height=16, step=step, min_transmittance=0.0)
    settings.update(render)
    return fs.Scene(transfer=tf, camera=cam, render=fs.RenderSettings(**settings))


@pytest.mark.parametrize("step", [0.1, 0.037, 1.0 / 3.0, 0.25, 2.0])
@pytest.mark.parametrize("depth", [1.0, 0.6])
def test_constant_slab_transmittance_and_colour(device, step, depth):
    kappa, rho = 3.0, 0.5  # TF opacity(ρ) = ρ, σ = κ·ρ
    result = fs.render(slab_scene(kappa, step), field=slab(rho, depth), device=device)
    transmittance = np.exp(-kappa * rho * depth)
    alpha = result.raw[..., 3]
    np.testing.assert_allclose(alpha, 1.0 - transmittance, rtol=1e-5)
    for c in range(3):
        np.testing.assert_allclose(result.raw[..., c], COLOUR[c] * (1.0 - transmittance), rtol=1e-5)


def test_slab_with_nearest_interpolation(device):
    result = fs.render(slab_scene(2.0, 0.05, interpolation="nearest"), field=slab(0.25), device=device)
    np.testing.assert_allclose(result.raw[..., 3], 1.0 - np.exp(-2.0 * 0.25), rtol=1e-5)


def test_perspective_ray_length_through_slab(device):
    """The centre ray of a perspective camera on the axis crosses the slab's full depth."""
    scene = slab_scene(1.0, 0.01, width=15, height=15)
    scene.camera = fs.Camera(projection="perspective", azimuth=0, elevation=0, target=(0.5, 0.5, 0.5), distance=3.0)
    result = fs.render(scene, field=slab(0.5), device=device)
    np.testing.assert_allclose(result.raw[7, 7, 3], 1.0 - np.exp(-0.5), rtol=1e-5)


def test_early_termination_stops_opaque_rays(device):
    scene = slab_scene(50.0, 0.01, min_transmittance=1e-2)
    alpha = fs.render(scene, field=slab(1.0), device=device).raw[..., 3]
    # Stopped just past T = 1e-2: the last segment's α = 1 - e^{-0.5} may overshoot it.
    assert np.all(alpha > 0.99) and np.all(alpha < 1.0 - 1e-2 * np.exp(-0.5) + 1e-6)


BONE_SKIN = TransferFunction(
    colors=[(0.0, 0.3, 0.1, 0.05), (0.25, 0.9, 0.6, 0.45), (0.4, 0.95, 0.9, 0.85), (1.0, 1.0, 1.0, 1.0)],
    opacity=[(0.0, 0.0), (0.2, 0.0), (0.25, 0.08), (0.33, 0.02), (0.4, 0.0), (0.45, 0.5), (0.8, 1.0), (1.0, 1.0)],
    vmin=0.0,
    vmax=255.0,
)


def test_empty_space_skipping_changes_nothing_on_ct_head(device, ct_head):
    field = fs.load(ct_head)
    base = dict(width=160, height=160, min_transmittance=1e-4)
    scene = fs.Scene(transfer=BONE_SKIN, camera=fs.Camera(up="-z", azimuth=90, elevation=15))
    on = fs.render(
        scene.model_copy(update=dict(render=fs.RenderSettings(**base, skip_empty=True))), field=field, device=device
    )
    off = fs.render(
        scene.model_copy(update=dict(render=fs.RenderSettings(**base, skip_empty=False))), field=field, device=device
    )
    assert np.abs(on.raw - off.raw).max() <= 1e-5
    assert on.raw[..., 3].max() > 0.9  # the head is really there
    empty = BONE_SKIN.resolved(field).is_transparent(*field.macrocells())
    assert 0.2 < empty.mean() < 0.95  # and skipping really skipped


def test_tiled_cpu_launch_equals_single_launch(ct_head):
    field = fs.load(ct_head)
    scene = fs.Scene(
        transfer=BONE_SKIN,
        camera=fs.Camera(up="-z", azimuth=30),
        render=fs.RenderSettings(width=97, height=61, frames=2),
    )
    tiled = fs.render(scene, field=field, device="cpu", tiled=True)
    single = fs.render(scene, field=field, device="cpu", tiled=False)
    assert tiled.raw.tobytes() == single.raw.tobytes()


def test_tiles_cover_every_item_once():
    from fieldscope.device import tiles

    for n in (1, 7, 100, 1001):
        for workers in (1, 2, 16):
            covered = np.concatenate([np.arange(o, o + c) for o, c in tiles(n, workers)])
            assert np.array_equal(covered, np.arange(n))


def test_progressive_frames_are_deterministic_and_converge(device):
    from fieldscope.datasets import marschner_lobb

    field = marschner_lobb(32)
    scene = fs.Scene(render=fs.RenderSettings(width=48, height=48, frames=4, seed=3))
    a = fs.render(scene, field=field, device=device)
    b = fs.render(scene, field=field, device=device)
    assert a.raw.tobytes() == b.raw.tobytes()
    other = fs.render(
        scene.model_copy(update=dict(render=scene.render.model_copy(update=dict(seed=4)))), field=field, device=device
    )
    assert not np.array_equal(a.raw, other.raw)
    one = fs.render(
        scene.model_copy(update=dict(render=scene.render.model_copy(update=dict(frames=1)))), field=field, device=device
    )
    assert np.abs(a.raw - one.raw).mean() < 0.02  # jittered average stays near the centred frame


def test_too_large_grids_are_refused_before_allocation(monkeypatch):
    from fieldscope.errors import ResourceError
    from fieldscope.render import memory

    with pytest.raises(ResourceError, match="more than 2\\^31 voxels"):
        GridField(np.broadcast_to(np.uint8(0), (2048, 2048, 1024)))
    monkeypatch.setattr(memory, "available_bytes", lambda device: 100_000)  # a machine with 100 kB free
    with pytest.raises(ResourceError, match="grid field 'value' needs .* MiB on cpu, only 0.1 MiB free"):
        fs.render(fs.Scene(render=fs.RenderSettings(width=8, height=8)), field=GridField(np.ones((64, 64, 64))))


def test_a_grid_with_non_finite_bounds_is_refused():
    from fieldscope.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError, match="non-finite bounds"):
        GridField(np.ones((4, 4, 4), np.float32), spacing=(1.0, 1.0, 1.0), origin=(0.0, np.nan, 0.0))
    with pytest.raises(InvalidParameterError, match="non-finite bounds"):
        GridField(np.ones((4, 4, 4), np.float32), spacing=(1e308, 1.0, 1.0))

"""A grid's sub-blocks (:mod:`fieldscope.distributed.blocks`): each rank's box drawn from its block equals
the same box drawn from the whole grid, on the whole's lattice, in every grid mode (one process, no MPI)."""

from __future__ import annotations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope import datasets
from fieldscope.distributed.blocks import block
from fieldscope.distributed.run import leaf_clip, tree_of


def _scene(mode: str, **camera) -> fs.Scene:
    settings = fs.RenderSettings(mode=mode, width=32, height=32, min_transmittance=0.0)
    return fs.Scene(camera=fs.Camera(**{"azimuth": 25, "elevation": 15, **camera}), render=settings)


@pytest.mark.parametrize(
    "mode, camera",
    [
        ("dvr", {}),
        ("dvr", {"azimuth": 0, "elevation": 80}),
        ("dvr", {"projection": "perspective", "target": (0.1, 0.0, 0.05), "distance": 0.3}),
        ("mip", {}),
        ("projection", {}),
        ("slice", {"projection": "ortho", "azimuth": 0, "elevation": 0}),
    ],
)
def test_each_box_drawn_from_its_block_is_the_box_drawn_from_the_whole(mode, camera):
    whole = datasets.load_demo("shells", n=32)
    tree = tree_of(whole, 3)
    scene = _scene(mode, **camera).resolved(whole, image_range=True)  # as every rank resolves it
    for rank in range(3):
        part = block(whole, tree, rank, scene.render.step)
        assert part.values.size < 0.75 * whole.values.size
        clip = leaf_clip(tree, rank, lattice=True)
        got = fs.render(scene, field=part, device="cpu", clip=clip)
        want = fs.render(scene, field=whole, device="cpu", clip=clip)
        assert got.scene.render.step == want.scene.render.step
        assert got.scene.camera == want.scene.camera
        if mode in ("dvr", "slice"):  # MIP and projections take their range from their image
            assert got.scene.transfer == want.scene.transfer
        np.testing.assert_array_equal(np.isnan(got.raw), np.isnan(want.raw))
        # A voxel coordinate measured from the block's origin rounds differently in float32 (~1e-6).
        scale = float(np.nanmax(np.abs(want.raw)))
        np.testing.assert_allclose(np.nan_to_num(got.raw) / scale, np.nan_to_num(want.raw) / scale, rtol=0, atol=1e-5)


def test_a_block_without_its_apron_differs_at_the_face():
    """The control: a block cut at the box itself (no reach, no apron) misses the voxels its face samples
    interpolate, so the test above can fail."""
    from fieldscope.distributed import blocks

    whole = datasets.load_demo("shells", n=32)
    tree = tree_of(whole, 2)
    scene = _scene("dvr").resolved(whole)
    clip = leaf_clip(tree, 0, lattice=True)
    want = fs.render(scene, field=whole, device="cpu", clip=clip).raw
    apron, blocks.APRON = blocks.APRON, -1
    try:
        got = fs.render(scene, field=block(whole, tree, 0, 0.0), device="cpu", clip=clip).raw
    finally:
        blocks.APRON = apron
    assert np.abs(got - want).max() > 1e-3

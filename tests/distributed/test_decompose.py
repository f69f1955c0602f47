"""The k-d tree decomposition: balanced leaves for any rank count, boxes that tile the data, and a
visibility order that every ray from the camera agrees with."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.cli import main
from fieldscope.distributed.decompose import decompose

from ..conftest import data_file


@pytest.mark.parametrize("ranks", [1, 2, 3, 4, 5, 7, 8])
def test_leaves_split_the_elements_evenly_and_tile_the_box(ranks):
    rng = np.random.default_rng(ranks)
    points = rng.normal(size=(10_000, 3)) * [3.0, 1.0, 0.5]  # elongated: the longest side is split first
    bounds = np.array([points.min(0) - 1, points.max(0) + 1])
    tree = decompose(points, bounds, ranks)
    leaves = tree.leaves()
    assert [leaf.rank for leaf in leaves] == list(range(ranks))
    counts = [int(np.all((points >= leaf.lo) & (points < leaf.hi), axis=1).sum()) for leaf in leaves]
    assert sum(counts) == len(points)
    assert max(counts) - min(counts) <= 2
    volume = sum(float(np.prod(np.subtract(leaf.hi, leaf.lo))) for leaf in leaves)
    assert volume == pytest.approx(float(np.prod(bounds[1] - bounds[0])), rel=1e-12)


def _entry(o, d, lo, hi):
    """Where the ray o + t d enters the box (inf where it misses)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (np.asarray(lo) - o) / d, (np.asarray(hi) - o) / d
    t0, t1 = np.nanmax(np.minimum(a, b)), np.nanmin(np.maximum(a, b))
    return max(t0, 0.0) if t1 > max(t0, 0.0) else np.inf


@pytest.mark.parametrize("projection", ["ortho", "perspective"])
@pytest.mark.parametrize("inside", [False, True])
def test_every_ray_meets_the_boxes_in_visibility_order(projection, inside):
    rng = np.random.default_rng(7)
    points = rng.random((5000, 3))
    tree = decompose(points, [[0, 0, 0], [1, 1, 1]], 7)
    target, distance = ((0.4, 0.55, 0.5), 0.15) if inside else ((0.5, 0.5, 0.5), 3.0)
    camera = fs.Camera(projection=projection, azimuth=37, elevation=-22, target=target, distance=distance)
    order = tree.visibility_order(camera)
    eye, right, up, forward = camera.frame()
    position = {rank: k for k, rank in enumerate(order)}
    for _ in range(200):
        u, v = rng.uniform(-0.6, 0.6, 2)
        if projection == "ortho":
            o, d = eye + u * right + v * up - 5.0 * forward, forward
        else:
            o, d = eye, forward + u * right + v * up
        hits = [(t, leaf.rank) for leaf in tree.leaves() if np.isfinite(t := _entry(o, d, leaf.lo, leaf.hi))]
        met = [rank for _, rank in sorted(hits)]
        assert [position[r] for r in met] == sorted(position[r] for r in met)


def test_info_says_how_a_file_would_be_split(capsys):
    path = data_file("sph/pysph_dam_break_3d_00891.hdf5")
    assert main(["info", str(path), "--ranks", "3", "--json"]) == 0
    ranks = json.loads(capsys.readouterr().out)["ranks"]
    n = len(fs.load(path).positions)
    assert [r["rank"] for r in ranks] == [0, 1, 2]
    assert sum(r["elements"] for r in ranks) == n
    assert max(r["elements"] for r in ranks) - min(r["elements"] for r in ranks) <= 2
    assert all(r["ghosts"] > 0 for r in ranks)
    assert main(["info", str(path), "--ranks", "3"]) == 0
    assert "split over 3 ranks" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:  # a bad flag: one line naming it, exit 2
        main(["info", str(path), "--ranks", "0"])
    assert e.value.code == 2
    assert "argument --ranks: expected a whole number of at least 1, got '0'" in capsys.readouterr().err

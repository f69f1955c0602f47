"""The end-to-end benchmark's parts (benchmarks/snapshots.py, benchmarks/bench_e2e.py) on tiny inputs: its files
read as written with nothing recomputed, its process measurement, its region choice and its targets."""

from __future__ import annotations

import math
import sys

import h5py
import numpy as np
import pytest
from scipy.spatial import cKDTree

import fieldscope as fs

from .conftest import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
import bench_e2e  # noqa: E402
import snapshots  # noqa: E402


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    where = tmp_path_factory.mktemp("snapshots")
    return where, snapshots.gadget_snapshot(3000, True, where, log=lambda _: None)


def test_snapshot_files_read_as_written_with_nothing_recomputed(files):
    where, path = files
    bare = snapshots.snapshot_path(where, 3000, False)
    with h5py.File(path, "r") as h5:
        header, gas = h5["Header"].attrs, h5["PartType0"]
        assert list(header["NumPart_Total"]) == [3000, 0, 0, 0, 0, 0] and header["BoxSize"] == snapshots.BOX
        h = gas["SmoothingLength"][()].astype(np.float64)
        rho = gas["Density"][()].astype(np.float64)
        m = gas["Masses"][()].astype(np.float64)
        assert gas["Coordinates"].dtype == np.float32 and gas["Coordinates"].chunks == (3000, 3)
        coordinates = gas["Coordinates"][()]
    assert coordinates.min() >= 0 and coordinates.max() < snapshots.BOX
    np.testing.assert_allclose(rho, 48 * m / (4 / 3 * np.pi * h**3), rtol=1e-6)  # Gadget's h read backwards
    field = fs.load(path)
    assert "smoothing" not in field.meta  # the file's h stand: no neighbour search at load
    np.testing.assert_array_equal(field.support, h)  # H = h, Gadget's convention
    np.testing.assert_allclose(field.densities, rho)
    assert fs.load(bare).densities is None
    with h5py.File(bare, "r") as h5:
        np.testing.assert_array_equal(h5["PartType0/Coordinates"][()], coordinates)


def test_snapshots_are_cached(files):
    where, path = files
    before = path.stat().st_mtime_ns
    assert snapshots.gadget_snapshot(3000, True, where, log=lambda _: pytest.fail("regenerated")) == path
    assert path.stat().st_mtime_ns == before


def test_subsampled_smoothing_lengths_hold_48_neighbours():
    # Uniform points in a unit cube: h = (3 · 48 / (4π n))^(1/3) holds 48 on average.
    rng = np.random.default_rng(1)
    n = 40_000
    pos = rng.uniform(0, 1, (n, 3))
    h = snapshots.smoothing_lengths(pos)
    inside = np.all((pos > 0.2) & (pos < 0.8), axis=1)  # far from the faces, where the ball is cut
    expected = (3 * 48 / (4 * np.pi * n)) ** (1 / 3)
    assert abs(np.median(h[inside]) / expected - 1) < 0.05
    counts = cKDTree(pos).query_ball_point(pos[inside][:2000], h[inside][:2000], return_length=True)
    assert 40 <= np.median(counts) <= 56


def test_morton_order_keeps_space_together():
    rng = np.random.default_rng(2)
    pos = rng.uniform(0, 100, (80_000, 3))
    first = pos[snapshots.morton_order(pos, 100.0)][:10_000]  # the first eighth of the Z curve: one octant
    assert np.mean(np.all(first < 50, axis=1)) > 0.97


def test_cell_files_read_as_periodic_voronoi_cells(tmp_path):
    path = snapshots.arepo_cells(2000, tmp_path, log=lambda _: None)
    cells = fs.load(path)
    assert cells.kind == "voronoi" and cells.boundary == "periodic"
    assert math.isclose(cells.volumes.sum(), snapshots.BOX**3, rel_tol=1e-5)


def test_measure_reports_the_childs_own_peak_and_record():
    script = "import json, numpy as np; a = np.ones(300 * 2**20 // 8); print('x'); print(json.dumps({'s': 1}))"
    run = bench_e2e.measure([sys.executable, "-c", script])
    assert run.rc == 0 and run.info == {"s": 1}
    assert 300 * 2**20 <= run.rss < 500 * 2**20 and run.seconds > 0 and run.cpu > 0
    bad = bench_e2e.measure([sys.executable, "-c", "raise SystemExit('no such thing')"])
    assert bad.rc == 1 and bad.error == "no such thing"


def test_the_region_is_the_median_cell(files):
    _, path = files
    text, share = bench_e2e.median_region(path)
    lo, hi = np.array(text.split(","), dtype=float).reshape(2, 3)
    np.testing.assert_allclose(hi - lo, snapshots.BOX / 4)
    with h5py.File(path, "r") as h5:
        pos = h5["PartType0/Coordinates"][()]
    cells = np.clip((pos / snapshots.BOX * 4).astype(int), 0, 3)
    counts = np.bincount((cells[:, 0] * 4 + cells[:, 1]) * 4 + cells[:, 2], minlength=64)
    assert share * len(pos) == np.sort(counts)[32]


def _runs(seconds, info=None):
    return [bench_e2e.Run(seconds, seconds, 2**20, 0, info) for _ in range(3)]


def test_targets_are_judged_on_their_rows():
    projection = bench_e2e.Row("projection", 1_000_000, _runs(1.2, {"extent": [0, 100, 0, 100]}), {"yt": _runs(4.0)})
    framed = bench_e2e.Row("projection", 1_000_000, _runs(1.2, {"extent": [-38, 138, -38, 138]}), {"yt": _runs(3.0)})
    slow = bench_e2e.Row("projection-nodens", 1_000_000, _runs(1.7))
    memory = bench_e2e.Row("dvr", 10_000_000, _runs(9.0), bytes_per_particle=120.0)
    renders = {
        "renders": [{"call_seconds": 2.0, "prepare": {"upload": 0.9}, "prepare_seconds": 0.9}, {"call_seconds": 1.0}]
    }
    first = bench_e2e.Row("first-render", 1_000_000, _runs(3.0, renders))
    bench_e2e.set_targets([projection, framed, slow, memory, first])
    assert projection.target == "≤ 1.5 s **pass**; ≥ 3× yt **pass**; the box fills the image **pass**"
    assert framed.target == "≤ 1.5 s **pass**; ≥ 3× yt **FAIL**; the box fills the image **FAIL**"
    assert slow.target == "≤ 1.6 s **FAIL**"
    assert memory.target == "≤ 100 B/particle **FAIL**"
    assert first.target == "first − preparation ≤ 1.2× repeated (1.10) **pass**"

"""Each default's error bound against its kind's exact reference, on the shared real files (small frames).

The rows come from ``benchmarks/bench_fidelity.py`` (which prints the README's fidelity table at 256²). SPH:
the ``quality`` and ``fast`` projection presets against ``exact`` (relative L1, Wendland C2) stay within half
of swiftsimio ``fast``'s error on the same file and reference, and no pixel is negative. Sheets, Voronoi
cells and grids: RMSE (0–255) against ``psea-exact``, the Voronoi walk and the fine-step march without
empty-space skipping, pinned at about 1.5× what was measured at these sizes. Files missing from
``../shared/data`` skip (fail under ``FIELDSCOPE_REQUIRE_DATA=1``).
"""

from __future__ import annotations

import sys

import pytest

from .conftest import ROOT, data_file

sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_fidelity  # noqa: E402

SPH_SIZE = 64
IMAGE_SIZE = 96
SHEET_RMSE = {"arepo_dm_L50n32_snap_004.hdf5": 0.32, "arepo_dm_L50n32_snap_007.hdf5": 0.8}  # measured 0.21, 0.53
VORONOI_RMSE = {  # (nearest dvr, linear dvr, nearest projection, linear projection), measured × 1.5
    "arepo_auriga_cosmo.hdf5": (0.22, 13.3, 0.78, 18.4),
    "arepo_noh3d_snap_004.hdf5": (0.22, 1.33, 0.56, 8.5),
    "arepo_sfbox_L8n32_z15.hdf5": (0.81, 3.0, 2.5, 15.7),
}
GRID_RMSE = {  # measured 0.164, 0.167, 0.142, 0.305
    "vis_male_128x256x256_uint8.raw": 0.25,
    "tooth_103x94x161_uint8.raw": 0.25,
    "headsq/quarter.nhdr": 0.22,
    "colin27_t1_ch2.nii.gz": 0.46,
}


@pytest.mark.parametrize("name", bench_fidelity.SPH_FILES)
def test_sph_projection_presets_within_half_of_swiftsimio(name):
    pytest.importorskip("swiftsimio")
    rows = bench_fidelity.sph_rows(data_file(f"sph/{name}"), SPH_SIZE, peers=("swiftsimio",), kernels=("wendland_c2",))
    for r in rows:
        swift = r["peers"]["swiftsimio fast"]
        assert r["error"] <= 0.5 * swift, (r["renderer"], r["error"], swift)
        assert r["min"] >= 0.0, (r["renderer"], r["min"])


@pytest.mark.parametrize("name", sorted(SHEET_RMSE))
def test_psea_defaults_against_psea_exact(name):
    (r,) = bench_fidelity.sheet_rows(data_file(f"darkmatter/{name}"), IMAGE_SIZE)
    assert r["error"] <= SHEET_RMSE[name], r


@pytest.mark.parametrize("name", sorted(VORONOI_RMSE))
def test_voronoi_reconstructions_against_the_walk(name):
    rows = bench_fidelity.voronoi_rows(
        data_file(f"voronoi/{name}"), IMAGE_SIZE, names=("voronoi-nearest", "voronoi-linear")
    )
    for r, bound in zip(rows, VORONOI_RMSE[name], strict=True):
        assert r["error"] <= bound, r


@pytest.mark.parametrize("name", sorted(GRID_RMSE))
def test_grid_march_defaults_against_the_fine_march(name):
    (r,) = bench_fidelity.grid_rows(data_file(f"grid/{name}"), IMAGE_SIZE, peers=False)
    assert r["error"] <= GRID_RMSE[name], r

"""SPH kernels: normalisation, line integrals, and the device functions against the host ones."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from fieldscope import device as devices
from fieldscope.sph import kernels as K


@pytest.mark.parametrize("name", list(K.KERNELS))
def test_kernel_integrates_to_one(name):
    q = np.linspace(0.0, 1.0, 400001)
    integral = np.trapezoid(4 * np.pi * q * q * K.w(name, q), q)
    assert integral == pytest.approx(1.0, abs=1e-8)
    assert K.w(name, np.array([1.0, 1.5]))[0] == 0.0 and K.w(name, np.array([1.5]))[0] == 0.0


@pytest.mark.parametrize("name", list(K.KERNELS))
def test_line_integral_matches_quadrature_and_projects_to_one(name):
    for b in (0.0, 0.13, 0.45, 0.77, 0.99):
        z = np.linspace(-np.sqrt(1 - b * b), np.sqrt(1 - b * b), 200001)
        direct = np.trapezoid(K.w(name, np.sqrt(b * b + z * z)), z)
        assert K.line_integral(name, b)[0] == pytest.approx(direct, rel=1e-7, abs=1e-12)
    b = np.linspace(0.0, 1.0, 4001)
    assert np.trapezoid(2 * np.pi * b * K.line_integral(name, b), b) == pytest.approx(1.0, abs=2e-6)


@pytest.mark.parametrize("name", list(K.KERNELS))
def test_projection_tables(name):
    """The device tables are what they claim: F and ∇²F in b², the area CDF, partial line integrals,
    and lattice sums that are Riemann sums of F."""
    col = K.column_table(name)
    b = np.sqrt(np.linspace(0.0, 1.0, col.shape[1]))
    np.testing.assert_allclose(col[0, ::97], K.line_integral(name, b[::97]), atol=2e-6)
    # The Laplacian integrates to zero over the disc (F's flux vanishes at the edge) and equals the
    # numerical one at a few radii.
    assert np.trapezoid(np.pi * col[1], b * b) == pytest.approx(0.0, abs=1e-3)  # 2πb db = π d(b²)
    for q in (0.2, 0.5, 0.8):
        e = 1e-3
        f = lambda x: K.line_integral(name, x)[0]  # noqa: E731
        numeric = (f(q + e) - 2 * f(q) + f(q - e)) / e**2 + (f(q + e) - f(q - e)) / (2 * e) / q
        assert np.interp(q * q, b * b, col[1]) == pytest.approx(numeric, rel=1e-2, abs=1e-2)
    area = K.area_table(name)
    assert area[0].max() == 0.0 and area[:, 0].max() == 0.0 and area[-1, -1] == 1.0
    assert area[area.shape[0] // 2, -1] == pytest.approx(0.5, abs=1e-6)  # half the mass below y = 0
    depth = K.depth_table(name)
    np.testing.assert_allclose(depth[:, -1], K.line_integral(name, np.linspace(0, 1, depth.shape[0])), atol=1e-4)
    np.testing.assert_allclose(depth[:, depth.shape[1] // 2], depth[:, -1] / 2, atol=1e-4)  # symmetric in z
    sums = K.lattice_sum_table(name, 3.0, 6.0)
    assert np.abs(sums[0] - 1).max() < 3e-3  # Riemann sums of a unit integral on 3–6 points per H


def test_support_conventions():
    assert K.swift_support("cubic") == pytest.approx(1.825742) and K.swift_support("wendland_c2") == pytest.approx(
        1.936492
    )
    assert K.SUPPORT["gadget"] == 1.0 and K.SUPPORT["phantom"] == 2.0
    with pytest.raises(Exception, match="unknown SPH kernel 'gauss'"):
        K.check_kernel("gauss")


@wp.kernel
def _eval_all(q: wp.array(dtype=float), out: wp.array2d(dtype=float)):
    i = wp.tid()
    out[0, i] = K.w_cubic(q[i])
    out[1, i] = K.w_quartic(q[i])
    out[2, i] = K.w_quintic(q[i])
    out[3, i] = K.w_wendland_c2(q[i])
    out[4, i] = K.w_wendland_c4(q[i])
    out[5, i] = K.w_wendland_c6(q[i])


def test_device_kernels_equal_host_kernels(device):
    devices.init()
    q = np.linspace(0.0, 1.2, 1201).astype(np.float32)
    out = wp.zeros((6, len(q)), dtype=float, device=device)
    wp.launch(_eval_all, dim=len(q), inputs=[wp.array(q, dtype=float, device=device), out], device=device)
    got = out.numpy()
    assert list(K.DEVICE_KERNELS) == list(K.KERNELS)
    for row, name in enumerate(K.KERNELS):
        np.testing.assert_allclose(got[row], K.w(name, q.astype(np.float64)), rtol=2e-5, atol=2e-6)


def test_kernel_tables_are_kept_on_disk_between_processes(tmp_path, monkeypatch):
    """A table is built once and read back (the same bytes) by later processes; a damaged file is rebuilt."""
    monkeypatch.setenv("FIELDSCOPE_CACHE_DIR", str(tmp_path))
    K.area_table.cache_clear()
    built = K.area_table("quartic", 33)
    (stored,) = (tmp_path / "tables").glob("area_table-quartic-33-*.npy")
    K.area_table.cache_clear()
    again = K.area_table("quartic", 33)
    assert again.dtype == np.float32 and np.array_equal(again, built)
    stored.write_bytes(stored.read_bytes()[:40])  # truncated, as by a crash mid-write elsewhere
    K.area_table.cache_clear()
    assert np.array_equal(K.area_table("quartic", 33), built) and np.load(stored).shape == built.shape
    K.area_table.cache_clear()

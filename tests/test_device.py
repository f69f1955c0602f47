"""Devices and ahead-of-time CUDA compilation of every kernel module."""

from __future__ import annotations

import pytest
import warp as wp

from fieldscope import device as devices
from fieldscope.errors import DeviceError


def test_auto_picks_cuda_when_present():
    expected = "cuda:0" if devices.cuda_available() else "cpu"
    assert devices.resolve("auto") == expected
    assert devices.resolve("cpu") == "cpu"
    with pytest.raises(DeviceError, match="not available"):
        devices.resolve("cuda:99")


def test_every_kernel_module_compiles_for_cuda_hopper(tmp_path):
    """CUDA compile errors must fail CI even on machines without a GPU (sm_90 via NVRTC)."""
    kernels = devices.all_kernels()
    assert len(kernels) >= 10  # 4 DVR variants + 6 scalar variants
    paths = devices.compile_aot(arch=90, module_dir=tmp_path)
    modules = {k.module.name for k in kernels}
    cubins = [p for p in paths if str(p).endswith(".cubin") or str(p).endswith(".ptx")]
    assert len(cubins) == len(modules)
    assert all(p.exists() and p.stat().st_size > 1000 for p in cubins)


@wp.kernel
def _mark(offset: int, out: wp.array(dtype=wp.int32)):
    out[offset + wp.tid()] = 1


@pytest.mark.parametrize("tiled", [True, False])
def test_cancellable_launch_covers_every_item_or_stops_between_rounds(tiled):
    n = 10_000
    out = wp.zeros(n, dtype=wp.int32, device="cpu")
    devices.launch(_mark, n, [out], "cpu", tiled, cancel=lambda: False)
    assert out.numpy().sum() == n  # rounds cover every item once

    out.zero_()
    asked = []

    def cancel():
        asked.append(1)
        return len(asked) > 3  # three rounds run, then the view changes

    with pytest.raises(devices.Cancelled):
        devices.launch(_mark, n, [out], "cpu", tiled, cancel=cancel)
    size = -(-n // devices.CANCEL_ROUNDS)
    assert out.numpy().sum() == 3 * size and out.numpy()[: 3 * size].all()

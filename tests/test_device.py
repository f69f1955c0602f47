"""Devices and ahead-of-time CUDA compilation of every kernel module."""

from __future__ import annotations

import pytest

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

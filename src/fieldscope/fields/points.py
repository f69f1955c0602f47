"""Any field at arbitrary points (voxel centres, particle positions): the one point-sampling kernel.

The simplest integrator of :mod:`fieldscope.fields.base`'s recipe: a kernel factory over the sampler
registry. It lives beside the fields because a field needs it for itself (the SPH summation density
ρ_i = Σ_j m_j W(|x_i − x_j|, H_j) samples the particles at their own positions), and resampling uses it too.
"""

# No "from __future__ import annotations": Warp evaluates kernel annotations, closures included.

import numpy as np
import warp as wp

from .. import device as devices
from ..device import KERNEL_OPTIONS, kernel_factory
from .base import SAMPLERS


@kernel_factory(variants=lambda: [(key,) for key in SAMPLERS])
def point_kernel(key: tuple) -> wp.Kernel:
    """Kernel ``(offset, data, points, out)``: out[i] = field(points[i])."""
    data_type, sample, _ = SAMPLERS[key]

    @wp.kernel(module="unique", module_options=KERNEL_OPTIONS)
    def sample_points_kernel(
        offset: int, data: data_type, points: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.float32)
    ):
        i = wp.tid() + offset
        out[i] = sample(data, points[i])

    return sample_points_kernel


def sample_points(key: tuple, data, points: np.ndarray, device: str) -> np.ndarray:
    """The field of sampler ``key`` (device struct ``data``) at ``points`` (N, 3), as float64."""
    pts = wp.array(np.ascontiguousarray(points, dtype=np.float32), dtype=wp.vec3, device=device)
    out = wp.zeros(len(points), dtype=wp.float32, device=device)
    devices.launch(point_kernel(key), len(points), [data, pts, out], device)
    return out.numpy().astype(np.float64)

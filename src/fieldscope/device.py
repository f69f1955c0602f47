"""Compute devices: Warp initialisation, device choice and the tiled CPU launcher.

Warp executes a CPU launch on a single thread. :func:`launch` therefore splits a CPU launch of ``n``
independent work items (pixels, particles...) into contiguous tiles and runs them concurrently from a
thread pool; Warp's CPU launches release the GIL, so the tiles run on all cores. Every kernel launched
this way takes ``offset: int`` as its first argument and works on item ``wp.tid() + offset``. Items are
independent, so the tiled result equals a single launch bit for bit (a test proves it).

Kernels are built by *kernel factories* (functions closing over ``@wp.func`` samplers and returning a
kernel). :func:`kernel_factory` caches them and records every variant, so that :func:`compile_aot` can
compile every kernel module for CUDA ahead of time on a machine without a GPU.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import itertools
import os
import sys
import tempfile
import threading
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import warp as wp

from .errors import DeviceError

_init_lock = threading.Lock()
_initialised = False
_pool: ThreadPoolExecutor | None = None

#: Modules that define kernel factories; imported by :func:`all_kernels`.
KERNEL_MODULES = (
    "fieldscope.render.integrators.grid_march",
    "fieldscope.render.integrators.projection",
    "fieldscope.render.integrators.psea",
    "fieldscope.render.integrators.sph_march",
    "fieldscope.render.integrators.sph_stochastic",
    "fieldscope.render.integrators.sph_projection",
    "fieldscope.render.integrators.voronoi_march",
    "fieldscope.resample.points",
    "fieldscope.resample.sph_grid",
    "fieldscope.resample.voronoi_grid",
    "fieldscope.sph.importance",
    "fieldscope.sph.pyramid",
)

#: Warp module options of every fieldscope kernel: forward-only (no adjoints to compile) and -O3 on
#: the CPU (Warp's CPU default is -O2; CUDA builds use -O3 already).
KERNEL_OPTIONS = {"enable_backward": False, "optimization_level": 3}
#: Rounds a cancellable launch is split into (the most work done after a cancel is one round's).
CANCEL_ROUNDS = 16


class Cancelled(Exception):
    """A launch stopped because its ``cancel`` callback answered true (not an error: the work is unwanted)."""


_FACTORIES: list[tuple[Callable, Callable[[], Iterable[tuple]]]] = []


def init() -> None:
    """Initialise Warp once, quietly: its banner, its module-load timings and its "no CUDA driver"
    notice on CPU-only machines would pollute ``--json`` output; later warnings still show."""
    global _initialised
    with _init_lock:
        if not _initialised:
            wp.config.log_level = wp.LOG_ERROR
            with _native_stderr_captured() as captured:
                try:
                    wp.init()
                except Exception:
                    os.write(2, captured())
                    raise
            wp.config.log_level = wp.LOG_WARNING
            _initialised = True


@contextlib.contextmanager
def _native_stderr_captured():
    """Send file descriptor 2 to a temporary file (Warp's native library prints there directly)."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)

        def captured() -> bytes:
            tmp.seek(0)
            return tmp.read()

        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def cpu_workers() -> int:
    """Number of CPU threads used by :func:`launch` (``FIELDSCOPE_THREADS`` overrides)."""
    env = os.environ.get("FIELDSCOPE_THREADS")
    if env:
        return max(1, int(env))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def cuda_available() -> bool:
    init()
    return wp.get_cuda_device_count() > 0


def available_devices() -> list[str]:
    """Names of the devices fieldscope can run on: ``cpu`` and every ``cuda:N``."""
    init()
    return ["cpu"] + [f"cuda:{i}" for i in range(wp.get_cuda_device_count())]


def resolve(name: str | None = "auto") -> str:
    """Turn ``auto``, ``cpu``, ``cuda`` or ``cuda:N`` into a Warp device name.

    ``auto`` picks ``cuda:0`` when a CUDA device is present and ``cpu`` otherwise.
    """
    init()
    name = (name or "auto").strip().lower()
    if name == "auto":
        return "cuda:0" if cuda_available() else "cpu"
    if name == "cuda":
        name = "cuda:0"
    if name not in available_devices():
        have = ", ".join(available_devices())
        raise DeviceError(f"device '{name}' is not available (available: {have})")
    return name


def _executor() -> ThreadPoolExecutor:
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=cpu_workers(), thread_name_prefix="fieldscope-cpu")
    return _pool


def tiles(n: int, workers: int, per_worker: int = 16) -> list[tuple[int, int]]:
    """Split ``range(n)`` into contiguous ``(offset, count)`` tiles.

    Several tiles per worker balance the load when items cost unequal time (rays that terminate early).
    """
    count = max(1, min(n, workers * per_worker))
    size = -(-n // count)
    return [(o, min(size, n - o)) for o in range(0, n, size)]


def launch(
    kernel: wp.Kernel,
    n: int,
    inputs: Sequence,
    device: str,
    tiled: bool = True,
    cancel: Callable[[], bool] | None = None,
) -> None:
    """Launch ``kernel(offset, *inputs)`` over ``n`` items on ``device``.

    On the CPU with ``tiled`` (the default) the launch is split into tiles run concurrently on all cores;
    on CUDA it is one launch. The call returns when the work is done. With ``cancel``, the items go in
    :data:`CANCEL_ROUNDS` consecutive rounds and ``cancel()`` is asked between them: when it answers true
    the launch stops and :class:`Cancelled` is raised (a viewer whose view changed drops the frame).
    """
    if n <= 0:
        return
    if cancel is not None:
        size = -(-n // CANCEL_ROUNDS)
        for offset in range(0, n, size):
            if cancel():
                raise Cancelled
            _launch_range(kernel, offset, min(size, n - offset), inputs, device, tiled)
        return
    _launch_range(kernel, 0, n, inputs, device, tiled)


def _launch_range(kernel: wp.Kernel, offset: int, n: int, inputs: Sequence, device: str, tiled: bool) -> None:
    if device != "cpu" or not tiled or cpu_workers() == 1:
        wp.launch(kernel, dim=n, inputs=[offset, *inputs], device=device)
        return
    # Compile/load before fanning out, so the threads never race to build the module.
    wp.load_module(kernel.module, device=device)
    parts = tiles(n, cpu_workers())
    futures = [
        _executor().submit(wp.launch, kernel, dim=c, inputs=[offset + o, *inputs], device=device) for o, c in parts
    ]
    for f in futures:
        f.result()


def scatter(kernel: wp.Kernel, n: int, inputs: Sequence, size: int, device: str) -> wp.array:
    """Launch the scatter ``kernel(offset, *inputs, out)`` over ``n`` items and return ``out`` (``size`` floats).

    The kernel adds into ``out`` with ``wp.atomic_add``. On CUDA that is one launch into one array; on the
    CPU, where Warp's atomics are plain additions, every thread adds into its own private copy and the
    copies are summed at the end, so the result is the same without races.
    """
    if device != "cpu" or cpu_workers() == 1:
        out = wp.zeros(size, dtype=wp.float32, device=device)
        if n > 0:
            wp.launch(kernel, dim=n, inputs=[0, *inputs, out], device=device)
        return out
    wp.load_module(kernel.module, device=device)
    private: dict[int, wp.array] = {}

    def run(o: int, c: int) -> None:
        key = threading.get_ident()
        if key not in private:
            private[key] = wp.zeros(size, dtype=wp.float32, device=device)
        wp.launch(kernel, dim=c, inputs=[o, *inputs, private[key]], device=device)

    for f in [_executor().submit(run, o, c) for o, c in tiles(n, cpu_workers())]:
        f.result()
    first, *rest = private.values()
    total = first.numpy()  # a view: the sum accumulates in place
    for buf in rest:
        total += buf.numpy()
    return first


def kernel_factory(variants: Callable[[], Iterable[tuple]]):
    """Decorate a kernel factory: cache its kernels and record ``variants`` for AOT compilation.

    Parameters
    ----------
    variants
        Callable returning every argument tuple the factory can be called with.
    """

    def wrap(factory: Callable) -> Callable:
        cached = functools.lru_cache(maxsize=None)(factory)
        _FACTORIES.append((cached, variants))
        return functools.wraps(factory)(cached)

    return wrap


def product(*choices: Iterable) -> Callable[[], list[tuple]]:
    """Helper for :func:`kernel_factory`: every combination of the given choices."""
    return lambda: list(itertools.product(*choices))


def all_kernels() -> list[wp.Kernel]:
    """Every kernel every factory can make (one per variant)."""
    for name in KERNEL_MODULES:
        importlib.import_module(name)
    kernels = []
    for factory, variants in _FACTORIES:
        for args in variants():
            kernels.append(factory(*args))
    return kernels


def compile_aot(arch: int = 90, module_dir: str | os.PathLike | None = None) -> list[Path]:
    """Compile every kernel module for CUDA ``sm_<arch>`` ahead of time (no GPU needed).

    Returns the compiled artifact paths. A CUDA-only compile error raises here.
    """
    init()
    paths: list[Path] = []
    seen = set()
    for k in all_kernels():
        if k.module.name in seen:
            continue
        seen.add(k.module.name)
        paths += wp.compile_aot_module(k.module, device=None, arch=arch, module_dir=module_dir)
    return paths

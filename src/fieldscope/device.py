"""Compute devices: Warp initialisation, device choice and the tiled CPU launcher.

Warp executes a CPU launch on a single thread. :func:`launch` therefore splits a CPU launch of ``n``
independent work items (pixels, particles...) into contiguous tiles and runs them concurrently from a
thread pool; Warp's CPU launches release the GIL, so the tiles run on all cores. Every kernel launched
this way takes ``offset: int`` as its first argument and works on item ``wp.tid() + offset``. Items are
independent, so the tiled result equals a single launch bit for bit (a test proves it).

Kernels are built by *kernel factories* (functions closing over ``@wp.func`` samplers and returning a
kernel). :func:`kernel_factory` caches them and records every variant, so that :func:`compile_aot` can
compile every kernel module for CUDA ahead of time on a machine without a GPU.

Large buffers are allocated through :func:`allocate`, which refuses an array Warp cannot index (2³¹ elements
or more) and turns an allocation failure into the one-line :class:`~fieldscope.errors.ResourceError`.
Buffers kept from frame to frame live in :data:`BUFFERS`, bounded in total.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import itertools
import os
import pkgutil
import sys
import tempfile
import threading
import weakref
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import warp as wp

from .errors import DeviceError, ResourceError

_init_lock = threading.Lock()
_initialised = False
_pool: ThreadPoolExecutor | None = None

#: Subpackages that hold no kernels and need more than the core install (the explorer's web stack):
#: :func:`kernel_modules` does not import them.
NO_KERNELS = ("fieldscope.app",)


#: Warp module options of every fieldscope kernel: forward-only (no adjoints to compile) and -O3 on
#: the CPU (Warp's CPU default is -O2; CUDA builds use -O3 already).
KERNEL_OPTIONS = {"enable_backward": False, "optimization_level": 3}
#: Rounds a cancellable launch is split into (the most work done after a cancel is one round's).
CANCEL_ROUNDS = 16
#: Most elements of one array or one launch: Warp refuses an array dimension of 2³¹ or more, and its
#: kernels index arrays and number threads with 32-bit ints.
MAX_ELEMENTS = 2**31 - 1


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


_thread_device = threading.local()


def set_render_device(device: str) -> None:
    """Record ``device`` as the calling thread's render device (:func:`fieldscope.render` does, first thing):
    work a field does on its own behalf during the render (densities by summation for a transfer function's
    range) then runs there, not on the ``auto`` device."""
    _thread_device.name = device


def render_device() -> str:
    """The device of the calling thread's last render, or the ``auto`` device in a thread that has none."""
    name = getattr(_thread_device, "name", None)
    return name if name is not None else resolve("auto")


def _executor() -> ThreadPoolExecutor:
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=cpu_workers(), thread_name_prefix="fieldscope-cpu")
    return _pool


def concurrently(fn: Callable, items: Iterable) -> None:
    """``fn(item)`` for every item, on the CPU worker threads at once (Warp's CPU launches release the GIL);
    returns when all are done, raising the first error."""
    for f in [_executor().submit(fn, item) for item in items]:
        f.result()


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
    on CUDA it is one launch. With ``cancel``, a tiled CPU launch asks ``cancel()`` before each tile starts
    (no extra launches or waits: a CLI render that can be interrupted costs what one that cannot does);
    otherwise the items go in :data:`CANCEL_ROUNDS` consecutive rounds and ``cancel()`` is asked between
    them. When it answers true no more work starts and :class:`Cancelled` is raised (a viewer whose view
    changed drops the frame); it is not asked again. Without ``cancel`` a CUDA launch returns at once (the
    device runs it in order with what follows); with it, at most :func:`rounds_in_flight` rounds are queued
    when ``cancel()`` is asked, so a stale frame stops within one round.
    """
    if n <= 0:
        return
    check_elements(n, f"a launch of {kernel.key}")
    if cancel is None or (device == "cpu" and tiled and cpu_workers() > 1):
        stop = None if cancel is None else _Stop(cancel)
        _launch_range(kernel, 0, n, inputs, device, tiled, stop)
        if stop is not None and stop.stopped:
            raise Cancelled
        return
    size = -(-n // CANCEL_ROUNDS)
    queued: deque = deque()
    for offset in range(0, n, size):
        while len(queued) > rounds_in_flight(device):
            wp.synchronize_event(queued.popleft())
        if cancel():
            raise Cancelled
        _launch_range(kernel, offset, min(size, n - offset), inputs, device, tiled)
        if device != "cpu":
            queued.append(wp.get_stream(device).record_event())


def rounds_in_flight(device: str) -> int:
    """Rounds of a cancellable launch still running when ``cancel()`` is asked before the next one.

    A CPU launch returns when its work is done (0). A CUDA launch returns at once: without a wait all the
    rounds would be queued before the first question. Each round's end is recorded as an event and waited
    for one round later (1), so the device never idles between rounds and a cancel stops the work within
    the round already running.
    """
    return 0 if device == "cpu" else 1


def check_elements(count: int, what: str, detail: str = "") -> None:
    """Refuse an array or launch of more than :data:`MAX_ELEMENTS` elements with a one-line reason (``detail``,
    e.g. the sizes the count comes from, goes in brackets)."""
    if count > MAX_ELEMENTS:
        detail = f" ({detail})" if detail else ""
        raise ResourceError(
            f"{what} needs {count:,} elements{detail}, more than the {MAX_ELEMENTS:,} one device array "
            "or launch can hold"
        )


def allocate(count: int, what: str, device: str, make: Callable[[], wp.array]) -> wp.array:
    """``make()`` (an allocation of ``count`` elements on ``device``), refused before it runs when Warp could
    not index it, and with an out-of-memory failure as one line naming ``what``."""
    check_elements(count, what)
    try:
        return make()
    except RuntimeError as e:
        if "Failed to allocate" not in str(e) and "out of memory" not in str(e).lower():
            raise
        raise ResourceError(f"{what} ({count:,} elements) does not fit on {device}: out of memory") from None


def empty(count: int, dtype, device: str, what: str) -> wp.array:
    """An uninitialised flat array through :func:`allocate`."""
    return allocate(count, what, device, lambda: wp.empty(count, dtype=dtype, device=device))


def upload(values, dtype, device: str) -> wp.array:
    """A device array of the numpy array ``values``; on the CPU it shares ``values``' memory (no second copy
    of a large input: Warp keeps the numpy array alive), elsewhere it is copied over."""
    if device == "cpu":
        return wp.array(np.ascontiguousarray(values), dtype=dtype, device=device, copy=False)
    return wp.array(values, dtype=dtype, device=device)


def zeros(count: int, dtype, device: str, what: str) -> wp.array:
    """A zeroed flat array through :func:`allocate`."""
    return allocate(count, what, device, lambda: wp.zeros(count, dtype=dtype, device=device))


class _Stop:
    """``cancel`` asked from many threads: one at a time, and never again once it has answered true."""

    def __init__(self, cancel: Callable[[], bool]):
        self.cancel, self.stopped = cancel, False
        self._lock = threading.Lock()

    def __call__(self) -> bool:
        with self._lock:
            self.stopped = self.stopped or bool(self.cancel())
            return self.stopped


def _launch_range(
    kernel: wp.Kernel, offset: int, n: int, inputs: Sequence, device: str, tiled: bool, stop: _Stop | None = None
) -> None:
    """Launch items ``offset`` … ``offset + n``; on the CPU in tiles over all cores, each started only if
    ``stop`` (if given) does not answer true."""
    if device != "cpu" or not tiled or cpu_workers() == 1:
        wp.launch(kernel, dim=n, inputs=[offset, *inputs], device=device)
        return
    # Compile/load before fanning out, so the threads never race to build the module.
    wp.load_module(kernel.module, device=device)

    def run(tile: tuple[int, int]) -> None:
        o, c = tile
        if stop is None or not stop():
            wp.launch(kernel, dim=c, inputs=[offset + o, *inputs], device=device)

    concurrently(run, tiles(n, cpu_workers()))


#: Groups of tiles per worker in a CPU scatter, each with its own copy of the output: more balance the load
#: (a free thread takes the next group), fewer copies cost less to clear and sum.
SCATTER_GROUPS = 4


def scatter_copies(device: str) -> int:
    """Copies of a :func:`scatter` target alive at once: one per scatter group on the CPU, plus the sum; one
    on CUDA, plus its host copy."""
    return (SCATTER_GROUPS * cpu_workers() if device == "cpu" else 1) + 1


def scatter(
    kernel: wp.Kernel,
    n: int,
    inputs: Sequence,
    size: int,
    device: str,
    cancel: Callable[[], bool] | None = None,
    what: str = "a scatter target",
) -> wp.array:
    """Launch the scatter ``kernel(offset, *inputs, out)`` over ``n`` items and return ``out`` (``size`` floats).

    The kernel adds into ``out`` with ``wp.atomic_add``. On CUDA that is one launch into one array; on the
    CPU, where Warp's atomics are plain additions, the tiles are dealt into :data:`SCATTER_GROUPS` per worker
    interleaved groups, each adding into its own private copy; a free thread takes the next group and runs its
    tiles in order, and the copies are summed in group order. So there are no races, the load stays balanced
    (every group samples the whole array), and the float sums are the same every run, whichever thread ran
    which group (with a copy per thread they were not, and a session no longer redrew its PNG bit for bit).
    ``cancel`` is asked as in :func:`launch`.
    """
    if device != "cpu" or cpu_workers() == 1:
        out = zeros(size, wp.float32, device, what)
        launch(kernel, n, [*inputs, out], device, tiled=False, cancel=cancel)
        return out
    wp.load_module(kernel.module, device=device)
    stop = None if cancel is None else _Stop(cancel)
    parts = tiles(n, cpu_workers()) if n > 0 else []
    groups = min(len(parts), SCATTER_GROUPS * cpu_workers())
    private: list[wp.array | None] = [None] * groups

    def run(g: int) -> None:
        for o, c in parts[g::groups]:
            if stop is not None and stop():
                return
            if private[g] is None:
                private[g] = zeros(size, wp.float32, device, what)
            wp.launch(kernel, dim=c, inputs=[o, *inputs, private[g]], device=device)

    check_elements(n, f"a launch of {kernel.key}")
    concurrently(run, range(groups))
    if stop is not None and stop.stopped:
        raise Cancelled
    kept = [buf for buf in private if buf is not None]
    if not kept:
        return zeros(size, wp.float32, device, what)
    first, *rest = kept
    total = first.numpy()  # a view: the sum accumulates in place
    for buf in rest:
        total += buf.numpy()
    return first


class BufferCache:
    """Device buffers kept from frame to frame, one set per thread and name, bounded in total.

    A viewer's frames reuse their large scratch buffers (k-buffers, depth slices: fresh pages would cost more
    to fault in than to clear), and the explorer renders its clients' frames in threads at once, so each
    thread keeps its own. Together they stay within ``budget`` bytes: a new set first evicts the least
    recently used sets no frame is using, and a set larger than the budget is not kept. A thread's sets
    are released when it ends (they are owned through a thread-local token), or at once by
    :meth:`release_thread`.
    """

    def __init__(self, budget: int):
        self.budget = budget
        # Reentrant: a thread's token may be collected (releasing its sets) while this thread holds the lock.
        self._lock = threading.RLock()
        self._entries: OrderedDict[tuple[int, str], dict] = OrderedDict()
        self._owner = threading.local()
        self._ids = itertools.count()

    def _owner_id(self) -> int:
        token = getattr(self._owner, "token", None)
        if token is None:
            token = self._owner.token = _OwnerToken(next(self._ids))
            weakref.finalize(token, self._drop_owner, token.id)
        return token.id

    def _drop_owner(self, owner: int) -> None:
        with self._lock:
            for key in [k for k in self._entries if k[0] == owner]:
                self._entries.pop(key, None)

    @contextlib.contextmanager
    def borrow(self, name: str, key: tuple, nbytes: int, device: str, make: Callable[[], tuple]):
        """This thread's buffers ``name`` for ``key`` on ``device`` (``make()`` builds them when the last ones
        were for another key), in use until the ``with`` block ends."""
        slot = (self._owner_id(), name)
        with self._lock:
            entry = self._entries.get(slot)
            if entry is not None and entry["key"] == (key, device):
                self._entries.move_to_end(slot)
                entry["busy"] = True
            else:
                self._entries.pop(slot, None)
                entry = None
                if nbytes <= self.budget:
                    self._evict(nbytes)
        if entry is None:
            entry = {"key": (key, device), "arrays": make(), "bytes": nbytes, "device": device, "busy": True}
            if nbytes <= self.budget:
                with self._lock:
                    self._entries[slot] = entry
        try:
            yield entry["arrays"]
        finally:
            entry["busy"] = False

    def _evict(self, nbytes: int) -> None:
        """Drop idle sets, oldest first, until ``nbytes`` more fit the budget (caller holds the lock)."""
        for slot in list(self._entries):
            if self._total() + nbytes <= self.budget:
                return
            entry = self._entries.get(slot)
            if entry is not None and not entry["busy"]:
                self._entries.pop(slot, None)

    def make_room(self, nbytes: int, device: str, free: int) -> int:
        """Drop idle sets on ``device``, oldest first, while ``nbytes`` exceed ``free`` plus what was dropped;
        returns the bytes dropped (memory a check may count as available)."""
        dropped = 0
        with self._lock:
            for slot, entry in list(self._entries.items()):
                if nbytes <= free + dropped:
                    break
                if entry["device"] == device and not entry["busy"] and self._entries.pop(slot, None) is not None:
                    dropped += entry["bytes"]
        return dropped

    def _total(self) -> int:
        return sum(e["bytes"] for e in self._entries.values())

    def cached_bytes(self, device: str | None = None, this_thread: bool = False) -> int:
        """Bytes kept (on ``device``; by the calling thread only with ``this_thread``)."""
        owner = self._owner_id() if this_thread else None
        with self._lock:
            return sum(
                e["bytes"]
                for (o, _), e in self._entries.items()
                if (device is None or e["device"] == device) and (owner is None or o == owner)
            )

    def release_thread(self) -> None:
        """Release the calling thread's buffers now (a server calls it when a client's thread is done)."""
        self._drop_owner(self._owner_id())


class _OwnerToken:
    """Held only by a thread-local: collected when its thread ends, which releases the thread's buffers."""

    def __init__(self, ident: int):
        self.id = ident


#: Total bytes of scratch buffers kept between frames over all threads (``FIELDSCOPE_BUFFER_BUDGET``).
BUFFER_BUDGET = int(os.environ.get("FIELDSCOPE_BUFFER_BUDGET", 8 << 30))
#: The buffers kept between frames (psea's k-buffers and depth slices).
BUFFERS = BufferCache(BUFFER_BUDGET)


def release_thread_buffers() -> None:
    """Release the buffers the calling thread keeps between frames (see :class:`BufferCache`)."""
    BUFFERS.release_thread()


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


def kernel_modules() -> list[str]:
    """Every module of the package (but :data:`NO_KERNELS`), imported: a kernel factory anywhere in it is
    registered, with no list of modules to keep."""
    names = []
    # The package's folder, not ``import fieldscope``: this low-level module stays out of the import graph's
    # circles (tests/fields/test_module_graph.py).
    for info in pkgutil.walk_packages([str(Path(__file__).parent)], "fieldscope."):
        if info.name.startswith(NO_KERNELS) or info.name.rsplit(".", 1)[-1].startswith("_"):
            continue
        importlib.import_module(info.name)
        names.append(info.name)
    return names


def all_kernels() -> list[wp.Kernel]:
    """Every kernel every factory can make (one per variant)."""
    kernel_modules()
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

"""Devices and ahead-of-time CUDA compilation of every kernel module."""

from __future__ import annotations

import functools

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


def test_the_kernel_modules_are_found_by_walking_the_package():
    """No hand-kept list: every module whose source defines a kernel factory is imported, so its kernels
    are compiled ahead of time too."""
    from pathlib import Path

    import fieldscope

    root = Path(fieldscope.__file__).parent
    defining = {
        "fieldscope." + ".".join(p.relative_to(root).with_suffix("").parts)
        for p in root.rglob("*.py")
        if "@kernel_factory(" in p.read_text()
    }
    assert len(defining) >= 8
    assert defining <= set(devices.kernel_modules())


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
    assert len(asked) == 4  # never asked again once it answered true
    marked = out.numpy()
    if tiled and devices.cpu_workers() > 1:
        # Asked before each tile starts (no extra launches): three whole tiles ran, no other item.
        parts = devices.tiles(n, devices.cpu_workers())
        ran = [marked[o : o + c].all() for o, c in parts]
        assert sum(ran) == 3 and all(marked[o : o + c].any() == r for (o, c), r in zip(parts, ran, strict=True))
    else:
        size = -(-n // devices.CANCEL_ROUNDS)
        assert marked.sum() == 3 * size and marked[: 3 * size].all()


def test_an_interruptible_cpu_launch_costs_no_more_launches_than_a_plain_one(monkeypatch):
    """A tiled CPU launch with ``cancel`` asks it per tile instead of splitting the work into rounds of tiles
    (16× the launches: 0.2 s more for a small SPH projection from the CLI, which always passes one)."""
    launches = []
    real = wp.launch
    monkeypatch.setattr(devices.wp, "launch", lambda *a, **k: launches.append(1) or real(*a, **k))
    out = wp.zeros(10_000, dtype=wp.int32, device="cpu")
    devices.launch(_mark, 10_000, [out], "cpu")
    plain = len(launches)
    devices.launch(_mark, 10_000, [out], "cpu", cancel=lambda: False)
    assert len(launches) - plain == plain and out.numpy().all()


def test_cuda_rounds_are_awaited_one_round_behind_cpu_rounds_need_no_wait():
    """CUDA launches return at once: each round's end is an event waited for one round later, so when cancel()
    is asked at most the round before is still running (a stale frame stops within one round)."""
    assert devices.rounds_in_flight("cpu") == 0
    assert devices.rounds_in_flight("cuda:0") == devices.rounds_in_flight("cuda:3") == 1


def test_arrays_and_launches_warp_cannot_index_are_refused_in_one_line():
    from fieldscope.errors import ResourceError

    with pytest.raises(ResourceError, match=r"a test buffer needs 2,147,483,648 elements \(2\^31\)") as e:
        devices.check_elements(2**31, "a test buffer", "2^31")
    assert "\n" not in str(e.value)
    with pytest.raises(ResourceError, match="needs 2,147,483,648 elements"):  # refused before Warp's ValueError
        devices.empty(2**31, wp.float32, "cpu", "a test buffer")
    with pytest.raises(ResourceError, match="a launch of .* needs 2,147,483,648 elements"):
        devices.launch(_mark, 2**31, [wp.zeros(1, dtype=wp.int32, device="cpu")], "cpu")


def test_an_allocation_that_fails_is_a_one_line_resource_error():
    """A real failed allocation (256 GiB on the CPU): Warp's RuntimeError becomes the one-line ResourceError."""
    from fieldscope.errors import ResourceError

    with pytest.raises(ResourceError) as e:
        devices.empty(2**31 - 1, wp.mat44d, "cpu", "a 256 GiB buffer")
    assert str(e.value) == "a 256 GiB buffer (2,147,483,647 elements) does not fit on cpu: out of memory"


def _buffers(nbytes: int):
    return (wp.empty(nbytes, dtype=wp.uint8, device="cpu"),)


class _Client:
    """A thread that draws frames with ``cache`` on request and stays alive until closed (like an explorer
    client's render thread)."""

    def __init__(self, cache):
        import queue
        import threading

        self.cache, self.jobs, self.done = cache, queue.Queue(), queue.Queue()
        self.thread = threading.Thread(target=self._run)
        self.thread.start()

    def _run(self):
        while (job := self.jobs.get()) is not None:
            nbytes, hold = job
            with self.cache.borrow("k", (nbytes,), nbytes, "cpu", functools.partial(_buffers, nbytes)):
                self.done.put(True)
                if hold is not None:
                    hold.wait(10)

    def frame(self, nbytes: int, hold=None):
        self.jobs.put((nbytes, hold))
        self.done.get(timeout=10)

    def close(self):
        self.jobs.put(None)
        self.thread.join()


def test_kept_buffers_stay_within_the_budget_evicting_the_least_recently_used_idle_ones():
    import threading

    cache = devices.BufferCache(budget=1000)
    release = threading.Event()
    busy, a, b = _Client(cache), _Client(cache), _Client(cache)
    try:
        busy.frame(400, hold=release)  # mid-frame: its buffers are in use
        a.frame(300)
        assert cache.cached_bytes() == 700
        b.frame(500)  # 500 more fit only without a's idle set, the oldest one not in use
        assert cache.cached_bytes() == 900
        b.frame(200)  # b's next frame of another size replaces b's set
        assert cache.cached_bytes() == 600
        with cache.borrow("k", (2000,), 2000, "cpu", lambda: _buffers(2000)) as arrays:
            assert arrays[0].shape == (2000,)  # larger than the whole budget: drawn, not kept
        assert cache.cached_bytes() == 600 and cache.cached_bytes(this_thread=True) == 0
    finally:
        release.set()
        for c in (busy, a, b):
            c.close()


def test_a_threads_buffers_are_released_when_it_ends_or_asks():
    import gc
    import threading

    cache = devices.BufferCache(budget=10_000)

    def frame():
        with cache.borrow("k", (100,), 100, "cpu", lambda: _buffers(100)):
            pass

    t = threading.Thread(target=frame)
    t.start()
    t.join()
    gc.collect()
    assert cache.cached_bytes() == 0  # only the ended thread's thread-local owned them
    frame()
    assert cache.cached_bytes(this_thread=True) == 100
    cache.release_thread()
    assert cache.cached_bytes() == 0


def test_reused_buffers_count_as_available_memory():
    """The memory check of new buffers first drops idle kept ones on that device (they are memory it can use)."""
    cache = devices.BufferCache(budget=10_000)
    with cache.borrow("k", (600,), 600, "cpu", lambda: _buffers(600)):
        assert cache.make_room(900, "cpu", free=100) == 0  # in use: never dropped
    assert cache.make_room(500, "cpu", free=1000) == 0  # fits without dropping anything
    assert cache.make_room(900, "cpu", free=100) == 600 and cache.cached_bytes() == 0


def _allocation_calls_without_device() -> list[str]:
    """``wp.<allocation>(...)`` calls in fields/, sph/, resample/ and render/ that name no device (Warp's
    default device would get them; type annotations like ``wp.array(dtype=...)`` are not calls to check)."""
    import ast
    from pathlib import Path

    alloc = {"zeros", "empty", "full", "ones", "array", "zeros_like", "empty_like", "full_like", "ones_like"}
    alloc |= {"HashGrid", "Volume", "Mesh", "Bvh"}
    root = Path(devices.__file__).parent
    found = []
    for package in ("fields", "sph", "resample", "render"):
        for path in sorted((root / package).rglob("*.py")):
            tree = ast.parse(path.read_text())
            annotations = set()
            for node in ast.walk(tree):
                if isinstance(node, ast.FunctionDef):
                    for a in node.args.args + node.args.kwonlyargs:
                        annotations |= {id(n) for n in ast.walk(a.annotation)} if a.annotation else set()
                elif isinstance(node, ast.AnnAssign):
                    annotations |= {id(n) for n in ast.walk(node.annotation)}
            for node in ast.walk(tree):
                f = getattr(node, "func", None)
                if isinstance(node, ast.Call) and id(node) not in annotations and isinstance(f, ast.Attribute):
                    if isinstance(f.value, ast.Name) and f.value.id == "wp" and f.attr in alloc:
                        if not any(k.arg == "device" for k in node.keywords):
                            found.append(f"{path.relative_to(root)}:{node.lineno} wp.{f.attr}")
    return found


def test_every_device_allocation_names_its_device():
    assert _allocation_calls_without_device() == []


def test_a_cpu_render_puts_everything_on_the_cpu_and_never_asks_for_the_auto_device(monkeypatch):
    """Densities by summation (no densities in the file) were computed on the ``auto`` device, building hash
    grids there, whatever device the render was on."""
    import fieldscope as fs
    from fieldscope import datasets

    asked = []
    resolve = devices.resolve
    monkeypatch.setattr(devices, "resolve", lambda name="auto": asked.append(name) or resolve(name))
    field = datasets.bubble(n=3000)
    field.densities = None  # derived by SPH summation
    scene = fs.Scene(render=fs.RenderSettings(width=16, height=16, renderer="stochastic"))
    fs.render(scene, field=field, device="cpu")
    assert asked == ["cpu"]
    arrays = list(_warp_arrays(field.__dict__))
    assert len(arrays) > 10 and {str(a.device) for a in arrays} == {"cpu"}


def _warp_arrays(obj, seen=None):
    """Every wp.array reachable from ``obj`` through dicts, sequences, Warp structs and plain objects."""
    seen = set() if seen is None else seen
    if id(obj) in seen or isinstance(obj, (str, bytes, int, float)) or obj is None:
        return
    seen.add(id(obj))
    if isinstance(obj, wp.array):
        yield obj
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _warp_arrays(v, seen)
    elif isinstance(obj, (list, tuple, set)):
        for v in obj:
            yield from _warp_arrays(v, seen)
    elif hasattr(obj, "_cls") and hasattr(obj._cls, "vars"):  # a Warp struct instance
        for name in obj._cls.vars:
            yield from _warp_arrays(getattr(obj, name), seen)
    elif hasattr(obj, "__dict__") and type(obj).__module__.startswith("fieldscope"):
        yield from _warp_arrays(vars(obj), seen)


def test_an_explorer_clients_thread_sums_densities_on_the_viewers_device(monkeypatch, tmp_path):
    """The explorer answers info (histograms of the values) on a client's control thread, before any frame:
    a field without densities is summed on the viewer's device there, not on the ``auto`` one."""
    import copy
    import threading

    import fieldscope as fs
    from fieldscope.app.viewer import Viewer

    asked, failures = [], []
    resolve = devices.resolve
    monkeypatch.setattr(devices, "resolve", lambda name="auto": asked.append(name) or resolve(name))

    def control_thread():
        try:
            viewer = Viewer(fs.Scene(data=fs.DataSource(demo="bubble", options={"n": 3000})), tmp_path, "cpu")
            viewer.field = copy.copy(viewer.field)  # the loaded field is cached for others: change a copy
            viewer.field.densities = None
            viewer.field.__dict__.pop("_summed", None)
            viewer.info("connect")
            assert "_summed" in viewer.field.__dict__  # the summation ran
        except Exception as e:  # reported below, from the test's thread
            failures.append(e)

    t = threading.Thread(target=control_thread)
    t.start()
    t.join()
    assert failures == [] and "auto" not in asked

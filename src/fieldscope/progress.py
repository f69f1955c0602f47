"""Progress of long work: the library names its stages, and whoever runs it chooses how they are shown.

Reading a file, building a Voronoi mesh or a kernel table, and preparing a field (cell tables, neighbour
grids, importance, resampling) each run inside :func:`stage`. By default a stage shows nothing and costs a
few microseconds; :func:`reporting` sends the stages that start in the current context (thread) to
*sinks*: :class:`Bars` draws ``tqdm`` bars on stderr (the CLI), a :class:`Status` sink sends
one line per stage (the explorer's status messages), and :class:`Timings` adds up each stage's seconds by
name (the CLI's ``--json`` ``"stages"``). Sinks may be shared by threads: each guards its own state.

Examples
--------
>>> from fieldscope import progress
>>> timings = progress.Timings()
>>> with progress.reporting(timings):
...     with progress.stage("mesh", total=2) as s:
...         s.update()
...         s.update()
>>> sorted(timings.seconds)
['mesh']
"""

from __future__ import annotations

import contextvars
import functools
import os
import sys
import threading
import time
from contextlib import contextmanager

#: Seconds a stage runs before its bar appears: shorter work is not worth a line on the terminal.
BAR_DELAY = 2.0
#: Seconds a stage runs before the explorer's status line names it.
STATUS_DELAY = 0.5

_SINKS: contextvars.ContextVar[tuple] = contextvars.ContextVar("fieldscope_progress_sinks", default=())
_OPEN: contextvars.ContextVar[tuple] = contextvars.ContextVar("fieldscope_progress_open", default=())


class Stage:
    """One named piece of work in progress.

    Attributes
    ----------
    name : str
        What it is (``read``, ``mesh``, ``kernel tables``, ``cell table``...): the key of its timings.
    what : str
        What it works on (a file name), shown beside the name; may be empty.
    total : int or None
        Steps in all, where known (datasets, rows, blocks); ``None`` = unknown.
    done : int
        Steps finished.
    started : float
        Its start on :func:`time.perf_counter`'s clock, in seconds.
    """

    def __init__(self, name: str, what: str = "", total: int | None = None):
        self.name, self.what, self.total, self.done = name, what, total, 0
        self.started = time.perf_counter()

    @property
    def label(self) -> str:
        """The name, and what it works on."""
        return f"{self.name} {self.what}" if self.what else self.name

    def update(self, n: int = 1) -> None:
        """``n`` more steps are done."""
        self.done += n

    def extend(self, n: int) -> None:
        """The work has ``n`` more steps than known so far (a reader finding another group of datasets)."""
        self.total = (self.total or 0) + n


@contextmanager
def stage(name: str, total: int | None = None, what: str = ""):
    """Run a block as the stage ``name`` (with ``total`` steps, where known); yields its :class:`Stage`.

    Directly inside a stage of the same name (a prepared resampling that calls the resampler) it is that
    stage: the work is counted once.

    Parameters
    ----------
    name : str
        The stage's name, the key of its timings: one of a few fixed words, not a file name.
    total : int, optional
        Steps in all, where known (``Stage.update`` marks them done).
    what : str
        What it works on (a file name), shown beside the name.
    """
    open_ = _OPEN.get()
    if open_ and open_[-1].name == name:
        yield open_[-1]
        return
    sinks = _SINKS.get()
    s = Stage(name, what, total)
    token = _OPEN.set((*_OPEN.get(), s))
    for sink in sinks:
        sink.start(s)
    try:
        yield s
    finally:
        _OPEN.reset(token)
        seconds = time.perf_counter() - s.started
        for sink in sinks:
            sink.end(s, seconds)


def staged(name: str, what=None):
    """Decorator: every call of the function runs as the stage ``name``; ``what``, a callable of the call's
    arguments, names what it works on."""

    def decorate(function):
        @functools.wraps(function)
        def call(*args, **kwargs):
            with stage(name, what=what(*args, **kwargs) if what else ""):
                return function(*args, **kwargs)

        return call

    return decorate


def current() -> Stage:
    """The innermost stage open in this context (code deep in a reader counts its steps on it without
    being passed it), or a stage that reports to nobody when none is open."""
    open_ = _OPEN.get()
    return open_[-1] if open_ else Stage("")


@contextmanager
def reporting(*sinks):
    """Send the stages that start in this context, inside the block, to ``sinks`` too (besides those of
    any enclosing :func:`reporting`)."""
    token = _SINKS.set((*_SINKS.get(), *sinks))
    try:
        yield
    finally:
        _SINKS.reset(token)


class Sink:
    """Receives stages as they :meth:`start` and :meth:`end` (a stage's steps are read off it)."""

    def start(self, s: Stage) -> None:
        pass

    def end(self, s: Stage, seconds: float) -> None:
        pass


class Timings(Sink):
    """Adds up the seconds of each stage by name (a stage run twice counts twice).

    Attributes
    ----------
    seconds : dict of str to float
        Seconds by stage name, in the order the stages first ended.
    """

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self._lock = threading.Lock()

    def end(self, s: Stage, seconds: float) -> None:
        with self._lock:
            self.seconds[s.name] = self.seconds.get(s.name, 0.0) + seconds


class _Delayed(Sink):
    """A sink that shows a stage once it has run ``delay`` seconds, and redraws it every ``interval``.

    A thread of the sink's own does the showing and redrawing, so work that counts no steps (one long Qhull
    call) still shows its time going by, and the library's threads never wait on a terminal or a socket.
    """

    def __init__(self, delay: float, interval: float):
        self.delay, self.interval = delay, interval
        self._stages: dict[int, Stage] = {}
        self._shown: dict[int, object] = {}
        self._lock = threading.Condition()
        self._ticker: threading.Thread | None = None

    def start(self, s: Stage) -> None:
        with self._lock:
            self._stages[id(s)] = s
            if self.delay <= 0:  # at once, on the caller's thread: a stage shorter than a tick still shows
                self._shown[id(s)] = self._show(s)
            if self._ticker is None:
                self._ticker = threading.Thread(target=self._tick, name="fieldscope-progress", daemon=True)
                self._ticker.start()
            self._lock.notify()

    def end(self, s: Stage, seconds: float) -> None:
        with self._lock:
            self._stages.pop(id(s), None)
            shown = self._shown.pop(id(s), None)
            if shown is not None:
                self._hide(shown, s)

    def _tick(self) -> None:
        with self._lock:
            while True:
                now = time.perf_counter()
                for key, s in list(self._stages.items()):
                    if key in self._shown:
                        self._redraw(self._shown[key], s)
                    elif now - s.started >= self.delay:
                        self._shown[key] = self._show(s)
                self._lock.wait(self.interval if self._stages else None)

    def _show(self, s: Stage):
        """Show ``s``; returns what :meth:`_redraw` and :meth:`_hide` are given."""
        raise NotImplementedError

    def _redraw(self, shown, s: Stage) -> None:
        pass

    def _hide(self, shown, s: Stage) -> None:
        pass


class Bars(_Delayed):
    """``tqdm`` bars on ``file`` (stderr when ``None``), one per stage running over ``delay`` seconds
    (:data:`BAR_DELAY` when ``None``)."""

    def __init__(self, file=None, delay: float | None = None):
        super().__init__(BAR_DELAY if delay is None else delay, interval=0.5)
        self.file = file

    def _show(self, s: Stage):
        from tqdm import tqdm

        bar = tqdm(total=s.total, initial=s.done, desc=s.label, file=self.file or sys.stderr, leave=False,
                   bar_format=self._format(s))  # fmt: skip
        bar.start_t -= time.perf_counter() - s.started  # the stage's time, not the bar's
        return bar

    @staticmethod
    def _format(s: Stage) -> str | None:
        return None if s.total else "{desc}: {elapsed}"  # no count of steps: the time alone

    def _redraw(self, bar, s: Stage) -> None:
        bar.total, bar.n, bar.bar_format = s.total, s.done, self._format(s)
        bar.refresh()

    def _hide(self, bar, s: Stage) -> None:
        bar.close()


class Status(_Delayed):
    """A status line per stage running over ``delay`` seconds (:data:`STATUS_DELAY` when ``None``), through
    ``send(message, done, total)``: when it shows, and again each time its count of steps has moved (the
    explorer's status messages)."""

    def __init__(self, send, delay: float | None = None):
        super().__init__(STATUS_DELAY if delay is None else delay, interval=0.25)
        self.send = send

    def _show(self, s: Stage) -> list:
        self.send(f"{s.label}…", s.done, s.total)
        return [s.done]

    def _redraw(self, sent: list, s: Stage) -> None:
        if s.done != sent[0]:
            sent[0] = s.done
            self.send(f"{s.label}…", s.done, s.total)


def bars_wanted(stream=None) -> bool:
    """Whether the command line should draw bars: ``FIELDSCOPE_PROGRESS=1`` forces them on, ``0`` off;
    otherwise only when ``stream`` (stderr) is a terminal."""
    forced = os.environ.get("FIELDSCOPE_PROGRESS", "").strip()
    if forced in ("0", "1"):
        return forced == "1"
    stream = stream or sys.stderr
    return bool(getattr(stream, "isatty", lambda: False)())

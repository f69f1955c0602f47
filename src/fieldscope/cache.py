"""Arrays kept on disk between processes: kernel tables, colormap tables (and what else is the same every
time but costs a noticeable part of a command to build).

Each array is one ``.npy`` file under :func:`cache_dir` named by its key, written whole or not at all (a
reader never sees a partial file). A file that cannot be read (missing, truncated, another dtype) is built
again; a cache that cannot be written is skipped, so a read-only home costs time, never a failure.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np


def cache_dir(kind: str) -> Path:
    """Where arrays of ``kind`` are kept: ``$FIELDSCOPE_CACHE_DIR/KIND``, else ``~/.cache/fieldscope/KIND``
    (``$XDG_CACHE_HOME`` if set), beside Warp's kernel cache."""
    if os.environ.get("FIELDSCOPE_CACHE_DIR"):
        return Path(os.environ["FIELDSCOPE_CACHE_DIR"]) / kind
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fieldscope" / kind


def stored_array(kind: str, key: str, dtype, build: Callable[[], np.ndarray]) -> np.ndarray:
    """The array stored under ``key``, or ``build()`` (as ``dtype``), stored for the next process."""
    path = cache_dir(kind) / f"{key}.npy"
    try:
        kept = np.load(path, allow_pickle=False)
        if kept.dtype == dtype:
            return kept
    except (OSError, ValueError, EOFError):
        pass
    built = np.asarray(build(), dtype=dtype)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.save(f, built)
        os.replace(tmp, path)
    except OSError:
        pass
    return built

"""Arrays kept on disk between processes: kernel tables, colormap tables, Voronoi meshes (and what else is
the same every time but costs a noticeable part of a command to build).

Each array is one ``.npy`` file under :func:`cache_dir` named by its key (:func:`stored_array`), or a set of
named arrays one ``.npz`` (:func:`load_arrays`, :func:`save_arrays`: large, so their folder is kept under a
size by removing the least recently used), written whole or not at all (a reader never sees a partial file).
A file that cannot be read (missing, truncated, another dtype) is built again; a cache that cannot be written
is skipped, so a read-only home costs time, never a failure.
"""

from __future__ import annotations

import contextlib
import os
import zipfile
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


def load_arrays(kind: str, key: str) -> dict[str, np.ndarray] | None:
    """The named arrays stored under ``key`` (one ``.npz``), or ``None`` when there are none or the file cannot
    be read; a file read is marked recently used (:func:`save_arrays` prunes the others first)."""
    path = cache_dir(kind) / f"{key}.npz"
    try:
        with np.load(path, allow_pickle=False) as kept:
            arrays = {name: kept[name] for name in kept.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
        return None
    try:
        os.utime(path)
    except OSError:  # a read-only cache still serves what it holds
        pass
    return arrays


def save_arrays(kind: str, key: str, arrays: dict[str, np.ndarray], limit: int) -> None:
    """Store named ``arrays`` under ``key`` (whole or not at all), then remove the least recently used files
    of ``kind`` until they take at most ``limit`` bytes; a cache that cannot be written is skipped."""
    path = cache_dir(kind) / f"{key}.npz"
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
        _prune(path.parent, "*.npz", limit)
    except OSError:
        with contextlib.suppress(OSError):  # nothing was written where the folder cannot be made
            tmp.unlink()


def _prune(folder: Path, pattern: str, limit: int) -> None:
    """Remove the least recently used files matching ``pattern`` until those left take at most ``limit`` bytes."""
    files = []
    for p in folder.glob(pattern):
        try:
            st = p.stat()
        except OSError:  # removed meanwhile by another process
            continue
        files.append((st.st_mtime, st.st_size, p))
    total = sum(size for _, size, _ in files)
    for _, size, p in sorted(files):
        if total <= limit:
            break
        p.unlink(missing_ok=True)
        total -= size

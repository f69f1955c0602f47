"""Delaunay adjacency of 3-D generators — the neighbour lists of a Voronoi mesh — built fast and kept on disk.

**Building.** The tetrahedralisation comes from TetGen (Si 2015, ACM TOMS 41, 11; the ``tetgen`` wheel, the
``mesh`` extra) where it is installed, else from Qhull (``scipy.spatial.Delaunay``). TetGen inserts the points
in a Hilbert-curve BRIO order (Amenta, Choi & Rote 2003) with exact predicates: 10⁶ clustered cells take
9–13 s where Qhull's 4-d hull of the lifted points takes ~75 s. Spatially sorting the input does not help
Qhull (it picks its own insertion order; measured 7.4 s against 7.7 s for 10⁵ cells), nor do its options
(``Qbb Qc Qz`` with or without ``Q12``/``Q3 Q5 Q8``: 4.7–5.8 s for 10⁵). Where the points are in general
position the Delaunay tetrahedralisation is unique, so both give the same edges (tested against Qhull); where
five or more generators are cospherical, exactly or to rounding (lattices, mirror images at a wall, a
generator and its periodic image with others), Qhull decides by its tolerances (adding flat tetrahedra) and
TetGen by exact predicates, and they differ only in neighbours whose shared Voronoi face has zero area — in
periodic clouds only between images at the outer edge of the image band, never at a cell (tested).

The adjacency is a CSR list over the points, each row in increasing index order — the same lists whichever
library built them (the walk takes the first of equally near exits, so the order is part of the mesh).

**Keeping.** A mesh is stored as one ``.npz`` per input in ``$FIELDSCOPE_CACHE_DIR/meshes`` (else
``~/.cache/fieldscope/meshes``, ``$XDG_CACHE_HOME`` if set; :mod:`fieldscope.cache`), beside the kernel
tables. The key is a digest of the arrays the mesh is built from (so a changed file, another particle type,
region, re-centring or unit choice is another key, and an unchanged file read again is the same one) and of
this module's and the Voronoi module's source (a stored mesh of an older version is never read). A file is
written whole or not at all (a temporary file, then a rename); one that cannot be read is built again; the
directory is kept under :data:`CACHE_BYTES` by removing the least recently used files.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from ..cache import load_arrays, save_arrays
from ..errors import DataError

#: Most bytes the stored meshes may take together (about 70 bytes per cell: 4 GiB is ~6·10⁷ cells).
CACHE_BYTES = 4 << 30

_SOURCE = hashlib.sha256(
    b"".join((Path(__file__).parent / f).read_bytes() for f in ("delaunay.py", "voronoi.py"))
).hexdigest()[:16]


def backend() -> str:
    """The library that builds tetrahedralisations here: ``tetgen`` if installed, else ``qhull``."""
    try:
        import tetgen  # noqa: F401
    except ImportError:
        return "qhull"
    return "tetgen"


def adjacency(points: np.ndarray, using: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The Delaunay neighbours of every point, as a CSR list.

    Parameters
    ----------
    points
        ``(n, 3)`` float64 coordinates (any length unit).
    using
        ``tetgen`` or ``qhull``; ``None`` = :func:`backend`.

    Returns
    -------
    start, neighbours
        int32 arrays: the neighbours of point i are ``neighbours[start[i]:start[i + 1]]``, increasing. A point
        equal to another is no vertex and has none.

    Raises
    ------
    fieldscope.errors.DataError
        The points span no volume (all coplanar or collinear) or the library failed.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    n = len(points)
    if (using or backend()) == "tetgen":
        i, j = _tetgen_edges(points)
        i, j = np.concatenate([i, j]), np.concatenate([j, i])
    else:
        i, j = _qhull_edges(points)
    # One int64 key per directed edge, (i << 32) | j: sorted, the rows come out grouped and each in
    # increasing order (shifts and masks, not a division by n: 10⁷ edges in 0.1 s rather than 0.6 s).
    keys = i.astype(np.int64) << 32
    keys |= j
    keys.sort()
    start = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(keys >> 32, minlength=n), out=start[1:])
    return start, (keys & 0xFFFFFFFF).astype(np.int32)


def _tetgen_edges(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each Delaunay edge once, from TetGen's tetrahedralisation of the points (no boundary, no quality)."""
    from tetgen import _tetgen

    tg = _tetgen.PyTetgen()
    tg.load_mesh(points, np.zeros((0, 3), dtype=np.int32))
    try:
        tg.tetrahedralize(plc=0, quality=0, quiet=1, zeroindex=1, edgesout=1, brio_hilbert=1)
    except RuntimeError as e:
        raise DataError(f"Delaunay tetrahedralisation of the generators failed ({str(e).splitlines()[0]})") from None
    edges = tg.return_edges()
    return edges[:, 0], edges[:, 1]


def _qhull_edges(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each Delaunay edge in both directions, from Qhull's tetrahedralisation."""
    from scipy.spatial import Delaunay

    # Qhull's joggle-free options: "Qbb" scales the last coordinate, "Qz" adds a point at infinity for
    # cospherical input (lattices), "Qc" keeps coplanar points; degenerate tetrahedra only add
    # neighbours whose faces have zero area, which the walk never takes.
    try:
        tri = Delaunay(points, qhull_options="Qbb Qc Qz")
    except Exception as e:  # QhullError has no stable import path
        raise DataError(f"Delaunay tetrahedralisation of the generators failed ({str(e).splitlines()[0]})") from None
    start, nbr = tri.vertex_neighbor_vertices
    return np.repeat(np.arange(len(points)), np.diff(start)), nbr


def mesh_key(*arrays) -> str:
    """The name a mesh built from ``arrays`` is stored under: a digest of their bytes, shapes and dtypes and
    of the mesh code's version."""
    h = hashlib.blake2b(_SOURCE.encode(), digest_size=20)
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def load(key: str) -> dict[str, np.ndarray] | None:
    """The mesh arrays stored under ``key``, or ``None`` when there are none or the file cannot be read."""
    return load_arrays("meshes", key)


def save(key: str, arrays: dict[str, np.ndarray]) -> None:
    """Store mesh ``arrays`` under ``key``, keeping the stored meshes under :data:`CACHE_BYTES`."""
    save_arrays("meshes", key, arrays, CACHE_BYTES)

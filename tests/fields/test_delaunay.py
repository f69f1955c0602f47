"""The Voronoi mesh's Delaunay adjacency: the same lists as scipy's Delaunay, by either library, kept on disk."""

from __future__ import annotations

import shutil
from itertools import combinations

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.datasets import voronoi_cloud
from fieldscope.errors import DataError
from fieldscope.fields import delaunay
from fieldscope.fields.voronoi import VoronoiField, VoronoiMesh

from ..conftest import data_file

NO_TETGEN = pytest.mark.skipif(delaunay.backend() != "tetgen", reason="tetgen is not installed")
BACKENDS = ["qhull", pytest.param("tetgen", marks=NO_TETGEN)]


@pytest.fixture(autouse=True)
def own_cache(tmp_path, monkeypatch):
    """Every test keeps its meshes in its own directory (so none is read from another test's)."""
    monkeypatch.setenv("FIELDSCOPE_CACHE_DIR", str(tmp_path / "cache"))


def reference_adjacency(points: np.ndarray) -> list[list[int]]:
    """Every point's Delaunay neighbours, increasing: the vertices sharing a tetrahedron of scipy's Delaunay."""
    from scipy.spatial import Delaunay

    rows = [set() for _ in points]
    for tet in Delaunay(points, qhull_options="Qbb Qc Qz").simplices:
        for a in tet:
            rows[a].update(int(b) for b in tet if b != a)
    return [sorted(r) for r in rows]


def rows(start: np.ndarray, nbr: np.ndarray) -> list[list[int]]:
    return [nbr[start[i] : start[i + 1]].tolist() for i in range(len(start) - 1)]


@pytest.mark.parametrize("using", BACKENDS)
def test_the_adjacency_of_a_clustered_periodic_mesh_is_scipys(using):
    cells = voronoi_cloud(n=20_000)
    points = VoronoiMesh(cells.positions, cells.volumes, cells.box, "periodic").points  # with their images
    start, nbr = delaunay.adjacency(points, using)
    assert start.dtype == nbr.dtype == np.int32 and len(start) == len(points) + 1 > 24_000
    assert rows(start, nbr) == reference_adjacency(points)  # the same lists, each row increasing


@pytest.mark.parametrize("seed", [4, 10, 12, 13])
def test_every_cell_of_a_periodic_mesh_has_scipys_neighbours(seed):
    # These clouds hold a generator and its periodic image nearly cospherical with others: the libraries
    # resolve that differently, but only between images at the band's outer edge, never at a cell.
    cells = voronoi_cloud(n=4000, seed=seed)
    mesh = VoronoiMesh(cells.positions, cells.volumes, cells.box, "periodic")
    assert mesh.built_by == delaunay.backend()
    n = mesh.count
    assert rows(mesh.nbr_start[: n + 1], mesh.nbr) == reference_adjacency(mesh.points)[:n]


def tetrahedra(points: np.ndarray, using: str) -> np.ndarray:
    """The tetrahedra ``(m, 4)`` either library makes of ``points``, as :func:`delaunay.adjacency` asks."""
    if using == "qhull":
        from scipy.spatial import Delaunay

        return Delaunay(points, qhull_options="Qbb Qc Qz").simplices
    from tetgen import _tetgen

    tg = _tetgen.PyTetgen()
    tg.load_mesh(np.ascontiguousarray(points), np.zeros((0, 3), dtype=np.int32))
    tg.tetrahedralize(plc=0, quality=0, quiet=1, zeroindex=1, brio_hilbert=1)
    return tg.return_tets()


def face_width(points: np.ndarray, tets: np.ndarray, i: int, j: int) -> float:
    """Width of the Voronoi face of Delaunay edge (i, j) over the edge's length: its vertices are the
    circumcentres of the edge's tetrahedra, and their second singular value is 0 when the face has no area."""
    around = tets[np.any(tets == i, axis=1) & np.any(tets == j, axis=1)]
    a = points[around[:, 0]]
    d = points[around[:, 1:]] - a[:, None]
    solid = np.abs(np.linalg.det(d)) > 1e-12 * np.abs(d).max() ** 3  # Qhull adds flat ones at degeneracies
    rhs = 0.5 * np.einsum("tij,tij->ti", d[solid], d[solid])
    centres = a[solid] + np.linalg.solve(d[solid], rhs[..., None])[..., 0]
    if len(centres) < 3:
        return 0.0
    return float(np.linalg.svd(centres - centres.mean(0), compute_uv=False)[1] / np.linalg.norm(points[i] - points[j]))


def lattice_mesh() -> VoronoiMesh:
    g = (np.arange(6) + 0.5) / 6
    points = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return VoronoiMesh(points, np.full(len(points), 1 / 216), 1.0, "periodic")


@NO_TETGEN
@pytest.mark.parametrize("source", ["lattice", "voronoi/arepo_auriga_cosmo.hdf5", "voronoi/arepo_noh3d_snap_004.hdf5"])
def test_where_generators_are_cospherical_the_libraries_differ_only_by_faces_of_no_area(source):
    mesh = lattice_mesh() if source == "lattice" else fs.load(data_file(source)).mesh  # a lattice, mirror walls
    points, n = mesh.points, mesh.count
    tets = {using: tetrahedra(points, using) for using in ("qhull", "tetgen")}
    edges = {using: {tuple(sorted(e)) for t in tets[using] for e in combinations(t.tolist(), 2)} for using in tets}
    differ = [(using, e) for using in tets for e in edges[using] - edges[other(using)] if min(e) < n]
    assert differ  # the two do choose differently here
    assert max(face_width(points, tets[using], *e) for using, e in differ) < 1e-9


def other(using: str) -> str:
    return "tetgen" if using == "qhull" else "qhull"


@pytest.mark.parametrize("using", BACKENDS)
def test_equal_points_have_no_neighbours_and_flat_input_is_a_clear_error(using):
    points = np.random.default_rng(0).uniform(0, 1, (60, 3))
    start, nbr = delaunay.adjacency(np.concatenate([points, points[:2]]), using)
    counts = np.diff(start)
    for a, b in ((0, 60), (1, 61)):  # one of two equal points is a vertex; which one is the library's choice
        assert min(counts[a], counts[b]) == 0 and max(counts[a], counts[b]) >= 4
    assert np.delete(counts, [0, 1, 60, 61]).min() >= 4
    flat = points.copy()
    flat[:, 2] = 0.5
    with pytest.raises(DataError, match="Delaunay tetrahedralisation of the generators failed"):
        delaunay.adjacency(flat, using)


def counted_builds(monkeypatch) -> list[int]:
    """A list that grows by one whenever an adjacency is built (not read back)."""
    builds = []
    build = delaunay.adjacency

    def counting(points, using=None):
        builds.append(len(points))
        return build(points, using)

    monkeypatch.setattr(delaunay, "adjacency", counting)
    return builds


def cells(seed: int = 0, n: int = 2000) -> VoronoiField:
    points = np.random.default_rng(seed).uniform(0, 1, (n, 3))
    return VoronoiField(points, np.full(n, 1.0 / n), {"density": np.ones(n)}, box=1.0, boundary="periodic")


def test_a_second_mesh_of_the_same_cells_is_read_back_not_built(tmp_path, monkeypatch):
    builds = counted_builds(monkeypatch)
    first = cells()
    built = first.mesh
    assert built.built_by == delaunay.backend() and len(builds) == 1 and first.preparation["mesh"] > 0
    stored = list((tmp_path / "cache" / "meshes").glob("*.npz"))  # FIELDSCOPE_CACHE_DIR/meshes
    assert len(stored) == 1 and stored[0].stat().st_size < 100 * len(built.points)  # ~70 bytes per generator
    again = cells()
    kept = again.mesh
    assert kept.built_by == "cache" and len(builds) == 1 and "mesh" in again.preparation
    for name in ("points", "centres", "owner", "nbr_start", "nbr", "seed", "seed_dims", "seed_inv", "lo", "hi"):
        np.testing.assert_array_equal(getattr(kept, name), getattr(built, name))
    _ = cells(seed=1).mesh  # other cells: another mesh
    assert len(builds) == 2 and len(list(stored[0].parent.glob("*.npz"))) == 2


def test_a_damaged_stored_mesh_is_built_again(tmp_path, monkeypatch):
    builds = counted_builds(monkeypatch)
    built = cells().mesh
    (path,) = (tmp_path / "cache" / "meshes").glob("*.npz")
    for damage in (path.read_bytes()[:1000], b"not a mesh"):  # truncated, not a zip
        path.write_bytes(damage)
        before = len(builds)
        again = cells().mesh
        assert again.built_by != "cache" and len(builds) == before + 1
        np.testing.assert_array_equal(again.nbr, built.nbr)
        assert cells().mesh.built_by == "cache" and len(builds) == before + 1  # and stored whole again


def test_a_mesh_of_the_wrong_shape_is_not_used(tmp_path, monkeypatch):
    builds = counted_builds(monkeypatch)
    built = cells().mesh
    (path,) = (tmp_path / "cache" / "meshes").glob("*.npz")
    delaunay.save(path.stem, {"nbr_start": built.nbr_start[:-1], "nbr": built.nbr, "seed": built.seed})
    assert cells().mesh.built_by != "cache" and len(builds) == 2


def test_the_cache_keeps_the_most_recently_used_meshes_under_its_limit(tmp_path, monkeypatch):
    _ = cells(seed=0).mesh
    (first,) = (tmp_path / "cache" / "meshes").glob("*.npz")
    monkeypatch.setattr(delaunay, "CACHE_BYTES", int(first.stat().st_size * 1.5))
    _ = cells(seed=1).mesh  # two do not fit: the older goes
    left = list(first.parent.glob("*.npz"))
    assert len(left) == 1 and left[0] != first


def test_a_second_load_of_a_file_skips_the_build_and_a_changed_file_rebuilds(tmp_path, monkeypatch):
    import h5py

    path = tmp_path / "auriga.hdf5"
    shutil.copy(data_file("voronoi/arepo_auriga_cosmo.hdf5"), path)
    path.chmod(0o644)
    builds = counted_builds(monkeypatch)
    first = fs.load(path)
    assert first.mesh.built_by != "cache" and len(builds) == 1
    again = fs.load(path)  # another process would read the file the same way
    assert again is not first and again.mesh.built_by == "cache" and len(builds) == 1
    scene = fs.Scene(render=fs.RenderSettings(renderer="voronoi-walk", mode="projection", width=24, height=24))
    image = fs.render(scene, field=again, device="cpu").raw
    np.testing.assert_array_equal(image, fs.render(scene, field=first, device="cpu").raw)
    with h5py.File(path, "r+") as h5:
        h5["PartType0/Coordinates"][0] += 1e-3 * np.ones(3)
    changed = fs.load(path)
    assert changed.mesh.built_by != "cache" and len(builds) == 2


def test_a_cache_that_cannot_be_written_costs_builds_not_failures(tmp_path, monkeypatch):
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    monkeypatch.setenv("FIELDSCOPE_CACHE_DIR", str(blocked))  # its meshes folder cannot be made
    builds = counted_builds(monkeypatch)
    assert cells().mesh.built_by != "cache" and cells().mesh.built_by != "cache" and len(builds) == 2

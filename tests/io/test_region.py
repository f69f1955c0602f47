"""Region reads: the image of a box read alone equals the whole file's image of that box, the bytes read
follow the region, and bad regions are one-line errors."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

import fieldscope as fs
from fieldscope.cli import main
from fieldscope.errors import InvalidParameterError
from fieldscope.io.region import Region, kept, runs
from fieldscope.render.clip import Clip

from ._snapshots import write_snapshot

N = 200_000
LO, HI = (0.3, 0.3, 0.3), (0.55, 0.55, 0.55)  # 1/64 of the unit box
KINDS = {
    "gadget, sorted, scanned": dict(),
    "gadget, shuffled, scanned": dict(order="random"),
    "swift, cell metadata with particle bounds": dict(swift=True, cells=True),
    "swift, cell metadata without bounds": dict(swift=True, cells=True, bounds=False),
}


@pytest.fixture(scope="module")
def snapshots(tmp_path_factory):
    folder = tmp_path_factory.mktemp("region")
    paths = {}
    for k, (kind, options) in enumerate(KINDS.items()):
        paths[kind] = folder / f"snap{k}.hdf5"
        write_snapshot(paths[kind], N, **options)
    return paths


def projection(field, lo, hi, size: int = 48, preset: str = "quality") -> np.ndarray:
    """The line integral of density through the box [lo, hi], along −z, the image covering the box's x-y face
    (orthographic), each ray clipped to the box."""
    lo, hi = np.asarray(lo), np.asarray(hi)
    camera = fs.Camera(projection="ortho", azimuth=0, elevation=0, target=tuple(0.5 * (lo + hi)),
                       ortho_height=float(hi[1] - lo[1]), distance=2.0)  # fmt: skip
    scene = fs.Scene(camera=camera, render=fs.RenderSettings(mode="projection", width=size, height=size, preset=preset))
    return fs.render(scene, field=field, clip=Clip(tuple(lo), tuple(hi)), device="cpu").raw


@pytest.mark.parametrize("kind", KINDS)
def test_the_region_image_equals_the_whole_files_image_of_the_box(snapshots, kind):
    """Every particle whose support meets the box contributes to rays clipped to the box, and no other does:
    so the box's projection, each ray restricted to the box's depth (the clip range), drawn from the region
    read equals the one drawn from the whole file — to the bit, as the same particles are drawn."""
    path = snapshots[kind]
    full, region = fs.load(path), fs.load(path, region=(*LO, *HI))
    assert full.periodic and not region.periodic and region.box is None
    whole, part = projection(full, LO, HI), projection(region, LO, HI)
    np.testing.assert_allclose(part, whole, rtol=1e-6, atol=1e-6 * whole.max())
    # The support margin matters: the particles with positions inside the box alone give another image.
    inside = np.all((full.positions >= LO) & (full.positions <= HI), axis=1)
    assert 0 < inside.sum() < len(region.positions) < 0.1 * N
    facts = region.meta["region"]
    assert facts["rows_kept"] == len(region.positions) and facts["periodic"]
    assert facts["method"] == ("cells" if "swift" in kind else "scan")
    np.testing.assert_array_equal(region.view_bounds(), [LO, HI])  # the automatic camera frames the box


def test_a_region_without_its_support_margin_draws_another_image(snapshots):
    """The control of the test above: a field of the particles whose positions lie in the box differs."""
    path = snapshots["gadget, sorted, scanned"]
    full = fs.load(path)
    inside = np.all((full.positions >= LO) & (full.positions <= HI), axis=1)
    bare = fs.fields.SphField(full.positions[inside], full.support[inside], full.masses[inside],
                              densities=full.densities[inside])  # fmt: skip
    whole, part = projection(full, LO, HI), projection(bare, LO, HI)
    assert np.max(np.abs(part - whole)) > 0.05 * whole.max()


def test_the_bytes_read_follow_the_region(snapshots):
    """With SWIFT's cell metadata only the cells near the box are read: a few times the box's share of the
    file (the cells it meets, grown by the particles' supports); a scan reads every position and smoothing
    length, then only the rows it keeps of the rest (in runs: a file sorted in space reads few rows more)."""
    every = fs.load(snapshots["swift, cell metadata with particle bounds"]).meta["bytes_read"]
    row = every / N  # bytes per particle, every dataset
    cells = fs.load(snapshots["swift, cell metadata with particle bounds"], region=(*LO, *HI))
    kept_bytes = len(cells.positions) * row
    assert kept_bytes < cells.meta["bytes_read"] < 3 * kept_bytes + 100_000  # + the cell tables (~60 kB)
    assert cells.meta["bytes_read"] < 0.05 * every  # 1/64 of the volume
    scan = fs.load(snapshots["gadget, sorted, scanned"], region=(*LO, *HI))
    scanned = N * (3 * 8 + 4)  # float64 positions and float32 smoothing lengths
    rest = scan.meta["bytes_read"] - scanned
    assert scan.meta["region"]["rows_scanned"] == N
    assert len(scan.positions) * (row - 28) <= rest < 0.1 * (every - scanned)
    small = fs.load(snapshots["swift, cell metadata with particle bounds"], region=(0.4, 0.4, 0.4, 0.45, 0.45, 0.45))
    assert small.meta["bytes_read"] < 0.3 * cells.meta["bytes_read"]  # 1/125 of the volume: fewer bytes


def test_a_region_crossing_a_periodic_face_wraps(snapshots):
    """A box across x = 0 holds the particles beyond the face at their images x − 1: its image equals the
    image of the same box in the whole file re-centred on the box's centre (wrapped into the box)."""
    lo, hi = np.array([-0.1, 0.3, 0.3]), np.array([0.15, 0.55, 0.55])
    centre = 0.5 * (lo + hi)
    path = snapshots["swift, cell metadata with particle bounds"]
    region = fs.load(path, region=(*lo, *hi))
    assert region.positions[:, 0].min() < 0 < region.positions[:, 0].max()
    moved = fs.load(path, centre=tuple(centre))  # the box's centre at 0.5
    shift = 0.5 - centre
    whole, part = projection(moved, lo + shift, hi + shift), projection(region, lo, hi)
    np.testing.assert_allclose(part, whole, rtol=1e-4, atol=1e-5 * whole.max())


def test_a_multi_file_snapshot_reads_its_region_from_every_piece(tmp_path, snapshots):
    """Split the file in two pieces (name.0.hdf5, name.1.hdf5): the region holds the same particles."""
    source = snapshots["gadget, shuffled, scanned"]
    with h5py.File(source) as h5:
        arrays = {k: v[...] for k, v in h5["PartType0"].items()}
        attrs = dict(h5["Header"].attrs)
    half = N // 2
    for k, rows in enumerate((slice(0, half), slice(half, N))):
        with h5py.File(tmp_path / f"snap.{k}.hdf5", "w") as f:
            f.create_group("Header").attrs.update({**attrs, "NumFilesPerSnapshot": 2})
            for name, values in arrays.items():
                f.create_dataset(f"PartType0/{name}", data=values[rows], chunks=True)
    pieces = fs.load(tmp_path / "snap.0.hdf5", region=(*LO, *HI))
    one = fs.load(source, region=(*LO, *HI))
    np.testing.assert_array_equal(pieces.positions, one.positions)
    np.testing.assert_array_equal(pieces.attributes["internal_energy"], one.attributes["internal_energy"])


def test_moving_mesh_cells_are_read_with_a_margin_of_cell_radii(tmp_path):
    """Arepo gas (Masses and Density, no smoothing length): every generator in the box is read, and the
    cells within CELL_MARGIN of their radii beyond it, as ghosts; the field frames the box."""
    rng = np.random.default_rng(3)
    pos = rng.random((40_000, 3))
    with h5py.File(tmp_path / "arepo.hdf5", "w") as f:
        f.create_group("Header").attrs.update({"BoxSize": 1.0, "MassTable": np.zeros(6)})
        f.create_dataset("PartType0/Coordinates", data=pos, chunks=(4096, 3))
        f.create_dataset("PartType0/Masses", data=np.full(len(pos), 1 / len(pos)), chunks=(4096,))
        f.create_dataset("PartType0/Density", data=np.ones(len(pos)), chunks=(4096,))
    cells = fs.load(tmp_path / "arepo.hdf5", region=(*LO, *HI))
    assert cells.kind == "voronoi" and cells.box is None
    radius = np.cbrt(3.0 / (4.0 * np.pi * len(pos)))
    gap = np.linalg.norm(np.maximum(np.maximum(np.subtract(LO, pos), pos - HI), 0), axis=1)
    assert len(cells.positions) == np.count_nonzero(gap <= 4.0 * radius)
    np.testing.assert_array_equal(cells.view_bounds(), [LO, HI])


def test_regions_parse_and_select():
    r = Region.parse("0,1,2,3,4,5")
    assert r == Region.parse([0, 1, 2, 3, 4, 5]) == Region.parse(((0, 1, 2), (3, 4, 5))) == Region.parse(r)
    assert Region.around((1, 1, 1), 0.5).numbers == [0.5, 0.5, 0.5, 1.5, 1.5, 1.5]
    assert runs(np.array([3, 4, 5, 9, 2000, 2001])) == [(3, 10), (2000, 2002)]
    assert runs(np.arange(0, 25, 2), longest=10) == [(0, 10), (10, 20), (20, 25)]
    # a sphere meets the box when its centre lies within its radius of the box (corners included)
    keep, moved = kept(np.array([[1.3, 1.3, 0.5], [1.2, 0.5, 0.5], [0.95, 0.5, 0.5]]), np.array([0.4, 0.09, 0.1]),
                       Region((0, 0, 0), (0.1, 1, 1)), np.ones(3))  # fmt: skip
    assert keep.tolist() == [0, 2] and moved[1, 0] == pytest.approx(-0.05)


@pytest.mark.parametrize(
    "value,words",
    [
        ("1,2,3", "expected six numbers"),
        ("0,0,0,1,1,x", "separated by ','"),
        ([0, 0, 0, 1, 1, float("nan")], "must be finite"),
        ([0, 0, 0, 1, 0, 1], "y: 0 is not below 0"),
        ([0.5, 0, 0, 0.4, 1, 1], "x: 0.5 is not below 0.4"),
    ],
)
def test_bad_regions_are_one_line_errors(value, words):
    with pytest.raises(InvalidParameterError, match=words):
        Region.parse(value)
    with pytest.raises(InvalidParameterError, match="data.region"):
        fs.DataSource(path="x.hdf5", region=value if not isinstance(value, str) else [1, 2, 3])


@pytest.mark.parametrize(
    "args,words",
    [
        (["--region", "1,2,3"], "--region: expected six numbers"),
        (["--region", "0,0,0,1,1,nan"], "must be finite"),
        (["--region", "0.5,0,0,0.5,1,1"], "x: 0.5 is not below 0.5"),
        (["--region", "5,5,5,6,6,6"], "lies outside the periodic box"),
        (["--region=-0.5,0,0,1,1,1"], "wider than the periodic box"),
        (["--radius", "0.1"], "--radius needs --centre"),
        (["--centre", "0.5,0.5,0.5", "--radius", "0"], "--radius must be a positive number"),
        (["--centre", "0.5,0.5", "--radius", "0.1"], "--centre: expected 3 numbers"),
        (["--region", "0,0,0,1,1,1", "--centre", "0.5,0.5,0.5", "--radius", "0.1"], "not both"),
    ],
)
def test_bad_regions_exit_2_with_one_line_from_every_command(tmp_path, capsys, snapshots, args, words):
    path = str(snapshots["swift, cell metadata with particle bounds"])
    commands = (
        ["render", path, "-o", str(tmp_path / "x.png"), "--width", "8", "--height", "8"],
        ["info", path],
        ["resample", path, "--grid", "8", "-o", str(tmp_path / "x.npy")],
    )
    for command in commands:
        assert main([*command, *args]) == 2, command
        err = capsys.readouterr().err
        assert err.startswith("fieldscope: error: ") and err.count("\n") == 1 and words in err, err
    assert not list(tmp_path.iterdir())


def test_regions_refused_where_they_do_not_apply(tmp_path, capsys, snapshots):
    np.save(tmp_path / "grid.npy", np.zeros((4, 4, 4), np.float32))
    cases = [
        (["info", str(snapshots["gadget, sorted, scanned"]), "--centre", "0.5,0.5,0.5"], "--centre needs --radius"),
        (["info", str(tmp_path / "grid.npy"), "--region", "0,0,0,1,1,1"], "region reads apply to SWIFT"),
        (["render", "--demo", "shells", "--region", "0,0,0,1,1,1", "-o", str(tmp_path / "x.png")], "demos"),
    ]
    with h5py.File(tmp_path / "isolated.hdf5", "w") as f:  # no BoxSize: a region beside the data is empty
        f.create_group("Header").attrs["MassTable"] = np.zeros(6)
        f.create_dataset("PartType0/Coordinates", data=np.random.default_rng(0).random((500, 3)))
        f.create_dataset("PartType0/Masses", data=np.ones(500))
        f.create_dataset("PartType0/SmoothingLength", data=np.full(500, 0.1))
    cases.append((["info", str(tmp_path / "isolated.hdf5"), "--region", "5,5,5,6,6,6"], "holds no PartType0"))
    with h5py.File(tmp_path / "nan.hdf5", "w") as f:  # refused as the whole-file read refuses it
        f.create_group("Header").attrs["MassTable"] = np.zeros(6)
        f["PartType0/Coordinates"] = np.array([[0.5, 0.5, 0.5], [np.nan, 0.5, 0.5]])
        f["PartType0/Masses"] = np.ones(2)
        f["PartType0/SmoothingLength"] = np.full(2, 0.1)
    cases.append((["info", str(tmp_path / "nan.hdf5"), "--region", "0,0,0,1,1,1"], "positions that are not finite"))
    for args, words in cases:
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err, err


def test_the_cli_reports_bytes_and_a_session_redraws_the_same_region(tmp_path, capsys, snapshots):
    path = str(snapshots["swift, cell metadata with particle bounds"])
    common = ["--mode", "projection", "--width", "32", "--height", "32", "--json"]
    out, raw, session = tmp_path / "r.png", tmp_path / "r.npy", tmp_path / "r.json"
    assert main(["render", path, "--centre", "0.425,0.425,0.425", "--radius", "0.125", *common, "-o", str(out),
                 "--save-raw", str(raw), "--save-session", str(session)]) == 0  # fmt: skip
    facts = json.loads(capsys.readouterr().out)
    assert facts["region"]["region"] == pytest.approx([*LO, *HI]) and 0 < facts["bytes_read"] < 0.05 * N * 64
    saved = fs.Scene.load(session)
    assert saved.data.region == pytest.approx([*LO, *HI]) and "centre" not in saved.data.options
    again = tmp_path / "again.npy"
    assert (
        main(["render", "--session", str(out), *common, "-o", str(tmp_path / "a.png"), "--save-raw", str(again)]) == 0
    )
    np.testing.assert_array_equal(np.load(again), np.load(raw))
    assert json.loads(capsys.readouterr().out)["bytes_read"] == facts["bytes_read"]


def test_resampling_a_region_covers_the_region(tmp_path, capsys, snapshots):
    path = str(snapshots["gadget, sorted, scanned"])
    out = tmp_path / "g.npy"
    assert (
        main(["resample", path, "--grid", "16", "--region", ",".join(map(str, [*LO, *HI])), "--json", "-o", str(out)])
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    assert summary["origin"] == pytest.approx(LO) and summary["dims"] == [16, 16, 16]
    assert summary["spacing"] == pytest.approx([(HI[0] - LO[0]) / 16] * 3) and summary["bytes_read"] > 0


def test_the_explorer_takes_a_region_and_checks_it(tmp_path, snapshots):
    from fieldscope.app.protocol import parse
    from fieldscope.app.server import starting_view

    path = snapshots["gadget, sorted, scanned"]
    scene, _ = starting_view(path, region=[*LO, *HI])
    assert scene.data.region == [*LO, *HI]
    assert parse(json.dumps({"type": "open", "path": "a.hdf5", "region": [*LO, *HI]})).region == [*LO, *HI]
    for region, words in (([0, 0, 0, 1, 1], "at least 6"), ([0, 0, 0, 1, 1, "x"], "valid number")):
        with pytest.raises(InvalidParameterError, match=words):
            parse(json.dumps({"type": "open", "path": "a.hdf5", "region": region}))
    with pytest.raises(InvalidParameterError, match="not JSON"):
        parse('{"type": "open", "path": "a.hdf5", "region": [0, 0, 0, 1, 1, NaN]}')
    with pytest.raises(InvalidParameterError, match="data.region"):
        fs.Scene.from_json(json.dumps({"data": {"path": str(path), "region": [1, 0, 0, 0, 1, 1]}}))
    with pytest.raises(InvalidParameterError, match="demos"):
        starting_view(demo="shells", region=[*LO, *HI])


def test_a_region_is_given_comoving_and_framed_physical(tmp_path):
    """The region is in the file's units as stored (comoving, per h); with ``physical`` the particles and
    the box the camera frames are both × a / h."""
    rng = np.random.default_rng(5)
    pos = rng.random((5000, 3))
    with h5py.File(tmp_path / "cosmo.hdf5", "w") as f:
        header = f.create_group("Header")
        header.attrs.update({"BoxSize": 1.0, "MassTable": np.zeros(6), "Redshift": 1.0, "Time": 0.5,
                             "HubbleParam": 0.7, "UnitLength_in_cm": 3.085678e21})  # fmt: skip
        f["PartType0/Coordinates"] = pos
        f["PartType0/Masses"] = np.ones(len(pos))
        f["PartType0/SmoothingLength"] = np.full(len(pos), 0.05)
    comoving = fs.load(tmp_path / "cosmo.hdf5", region=(*LO, *HI))
    physical = fs.load(tmp_path / "cosmo.hdf5", region=(*LO, *HI), physical=True)
    np.testing.assert_allclose(physical.positions, comoving.positions * 0.5 / 0.7)
    np.testing.assert_allclose(physical.view_bounds(), np.array([LO, HI]) * 0.5 / 0.7)
    assert physical.length_units == "kpc" and comoving.length_units == "ckpc/h"
    with pytest.raises(InvalidParameterError, match="re-centring"):
        fs.load(tmp_path / "cosmo.hdf5", region=(*LO, *HI), centre=(0.5, 0.5, 0.5))


@pytest.mark.parametrize("periodic", [True, False])
def test_the_coarse_pass_keeps_every_row_the_exact_test_keeps(periodic):
    """:func:`kept` prefilters in float32 against the box grown by the largest radius (and its periodic
    images): it keeps exactly the rows the plain float64 sphere-box test keeps, for boxes across faces too."""
    rng = np.random.default_rng(7)
    pos = rng.random((20_000, 3)).astype(np.float32)
    radii = rng.random(len(pos)) ** 4 * 0.2
    box = np.ones(3) if periodic else None
    for lo, hi in [((0.3, 0.3, 0.3), (0.55, 0.55, 0.55)), ((-0.1, 0.2, 0.9), (0.15, 0.45, 1.15)),
                   ((0.0, 0.0, 0.0), (0.05, 1.0, 0.01)), ((0.95, 0.6, -0.2), (1.3, 0.7, 0.1))]:  # fmt: skip
        rows, moved = kept(pos, radii, Region(lo, hi), box)
        p = pos.astype(np.float64)
        if periodic:
            p = p + np.round(0.5 * (np.add(lo, hi)) - p)
        gap = np.maximum(np.maximum(np.subtract(lo, p), p - hi), 0.0)
        expected = np.flatnonzero(np.sum(gap * gap, axis=1) <= radii * radii)
        np.testing.assert_array_equal(rows, expected)
        np.testing.assert_array_equal(moved, p[expected])

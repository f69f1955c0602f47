"""Phase-space sheet DVR (Kaehler 2018): k-buffer, log-depth slices, the exact reference, culling and LOD."""

from __future__ import annotations

import json

import numpy as np
import pytest
import warp as wp

import fieldscope as fs
from fieldscope.datasets import sheet as zeldovich
from fieldscope.fields.sheet import SheetField
from fieldscope.render.integrators import psea, psea_plan

from ..conftest import data_file


def smooth_sheet(n: int = 12, amp: float = 0.4) -> SheetField:
    """A periodic unit box displaced without shell crossing: one stream, densities in [1/1.4³, 1/0.6³]."""
    q = (np.arange(n) + 0.5) / n
    q = np.stack(np.meshgrid(q, q, q, indexing="ij"), axis=-1).reshape(-1, 3)
    x = q + amp / (2 * np.pi) * np.sin(2 * np.pi * q[:, [1, 2, 0]])
    return SheetField(np.mod(x, 1.0), particle_mass=1.0 / n**3, box=1.0)


def scene(size=48, tf=None, camera=None, **render) -> fs.Scene:
    camera = camera or fs.Camera(azimuth=30, elevation=20)
    return fs.Scene(camera=camera, transfer=tf or fs.TransferFunction(), render=fs.RenderSettings(
        width=size, height=size, **render))  # fmt: skip


#: Absorption only: constant colour, extinction linear in ρ (the densities stay below vmax).
ABSORPTION = fs.TransferFunction(
    colors=[(0, 1, 1, 1), (1, 1, 1, 1)], opacity=[(0, 0), (1, 1)], scale="linear", vmin=0.0, vmax=10.0,
    unit_distance=0.02,
)  # fmt: skip


def test_absorption_image_does_not_depend_on_k_or_the_slices(device):
    """The slices carry the optical depth of every evicted event exactly (ALGORITHMS.md, §2 and §5)."""
    field = smooth_sheet()
    exact = fs.render(scene(tf=ABSORPTION, renderer="psea-exact"), field=field, device=device)
    alpha = exact.raw[..., 3]
    assert 0.3 < alpha.max() < 0.999 and exact.extra["events"] > 60 * 48 * 48 * 0.3  # many events per pixel
    for k, slices in ((1, 1), (2, 7), (16, 128), (64, 3)):
        image = fs.render(scene(tf=ABSORPTION, renderer="psea", k=k, voxel_slices=slices), field=field, device=device)
        np.testing.assert_allclose(image.raw, exact.raw, atol=3e-5)


def test_a_slab_of_lattice_composites_to_the_analytic_transmittance(device):
    """Undeformed unit box seen along z: ρ = 1 over L = 1, so α = 1 − exp(−σ ρ L), σ = (ρ / vmax) / unit."""
    n = 8
    q = (np.arange(n) + 0.5) / n
    field = SheetField(np.stack(np.meshgrid(q, q, q, indexing="ij"), -1).reshape(-1, 3), 1.0 / n**3, box=1.0)
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, target=(0.5, 0.5, 0.5), ortho_height=1.0, distance=2)
    for renderer in ("psea", "psea-exact"):
        settings = scene(16, ABSORPTION, cam, renderer=renderer, k=3, voxel_slices=5)
        image = fs.render(settings, field=field, device=device)
        np.testing.assert_allclose(image.raw[..., 3], 1 - np.exp(-(1.0 / 10.0) / 0.02), rtol=1e-4)


def test_error_against_the_exact_image_falls_as_k_grows(device):
    field = zeldovich(n=16)
    base = dict(renderer="psea", voxel_slices=8)
    exact = fs.render(scene(renderer="psea-exact"), field=field, device=device).raw
    errors = [
        float(np.sqrt(np.mean((fs.render(scene(k=k, **base), field=field, device=device).raw - exact) ** 2)))
        for k in (1, 8, 32, 1024)
    ]
    assert errors[0] > errors[1] > errors[2] > errors[3] and errors[3] < 1e-6  # 1024 ≥ every pixel's events


def test_kbuffer_keeps_exactly_the_k_nearest_events_under_contention(device):
    """Many threads insert random keys into few pixels at once (real contention on CUDA)."""
    k, pixels, per_pixel = 8, 4, 500

    @wp.kernel
    def insert(keys: wp.array(dtype=wp.int64), slots: wp.array(dtype=wp.int64), evicted: wp.array(dtype=wp.int64)):
        i = wp.tid()
        pixel = i % 4
        out = psea.kbuffer_insert(slots, pixel * 8, 8, keys[i])
        evicted[i] = out

    rng = np.random.default_rng(3)
    depth = rng.uniform(0.5, 50.0, pixels * per_pixel).astype(np.float32)
    value = rng.uniform(-5, 5, depth.size).astype(np.float32)
    keys = (depth.view(np.int32).astype(np.int64) << 32) | (value.view(np.int32).astype(np.int64) & 0xFFFFFFFF)
    slots = wp.full(pixels * k, psea.EMPTY, dtype=wp.int64, device=device)
    evicted = wp.zeros(keys.size, dtype=wp.int64, device=device)
    wp.launch(insert, dim=keys.size, inputs=[wp.array(keys, dtype=wp.int64, device=device), slots, evicted],
              device=device)  # fmt: skip
    kept, out = slots.numpy().reshape(pixels, k), evicted.numpy()
    for p in range(pixels):
        mine = np.sort(keys[p::pixels])
        np.testing.assert_array_equal(kept[p], mine[:k])  # the k smallest, in order
        pushed = np.sort(out[p::pixels][out[p::pixels] != np.iinfo(np.int64).max])
        np.testing.assert_array_equal(pushed, mine[k:])  # and every other event pushed out exactly once


def test_log_slices_round_trip_and_have_a_constant_thickness_ratio(device):
    """A pixel's slices span its ray's part [z_in, z_out] in the data, logarithmic from a virtual eye
    SLICE_ORIGIN × (z_out − z_in) before z_in: each is thicker than the one before by one constant ratio."""

    @wp.kernel
    def slices(tg: psea.EventTargets, edges: wp.array(dtype=wp.float64), back: wp.array(dtype=int)):
        s = wp.tid()
        z = psea.slice_depth(tg, 0, float(s))
        edges[s] = z
        mid = wp.float64(0.5) * (z + psea.slice_depth(tg, 0, float(s + 1)))  # inside slice s
        back[s] = psea.slice_index(tg, psea.slice_coord(tg, 0, float(mid)))

    tg = psea_plan._targets(device, False)
    z_in, z_out = 3.0, 250.0
    tg.slices = 40
    tg.ranges = wp.array([wp.vec2(z_in, 1.0 / (psea.SLICE_ORIGIN * (z_out - z_in)))], dtype=wp.vec2, device=device)
    edges = wp.zeros(41, dtype=wp.float64, device=device)
    back = wp.zeros(41, dtype=int, device=device)
    wp.launch(slices, dim=41, inputs=[tg, edges, back], device=device)
    z = edges.numpy()
    assert z[0] == pytest.approx(z_in) and z[40] == pytest.approx(z_out, rel=1e-6)
    np.testing.assert_array_equal(back.numpy()[:40], np.arange(40))
    thickness = np.diff(z)
    np.testing.assert_allclose(thickness[1:] / thickness[:-1], (1 + 1 / psea.SLICE_ORIGIN) ** (1 / 40), rtol=1e-5)
    assert thickness[-1] > 5 * thickness[0]  # finest where the ray enters the data


def test_slice_marks_keep_each_slices_nearest_and_farthest_cell_under_contention(device):
    """Many threads mark cells of few slices at once; two slices share each word (real contention on CUDA)."""
    slices, pixels, per_slice = 5, 2, 300

    @wp.kernel
    def mark(tg: psea.EventTargets, near: wp.array(dtype=int), far: wp.array(dtype=int)):
        i = wp.tid()
        cell = i % (pixels * slices)
        psea.mark(tg, cell // slices, cell % slices, near[i], far[i])

    rng = np.random.default_rng(5)
    near = rng.integers(3, 250, pixels * slices * per_slice)
    far = np.minimum(near + rng.integers(0, 40, near.size), psea.CELLS - 1)
    tg = psea_plan._targets(device, False)
    tg.slices = slices
    tg.p_sum = wp.zeros(pixels * 3 * 4, dtype=wp.float32, device=device)  # three slice pairs a pixel
    tg.marks = tg.p_sum.view(wp.uint32)
    wp.launch(mark, dim=near.size, inputs=[tg, wp.array(near, dtype=int, device=device),
              wp.array(far, dtype=int, device=device)], device=device)  # fmt: skip

    @wp.kernel
    def read(tg: psea.EventTargets, out: wp.array(dtype=wp.vec2i)):
        i = wp.tid()
        out[i] = psea.marked(tg, i // (slices + 1), i % (slices + 1))

    out = wp.zeros(pixels * (slices + 1), dtype=wp.vec2i, device=device)
    wp.launch(read, dim=out.shape[0], inputs=[tg, out], device=device)
    got = out.numpy().reshape(pixels, slices + 1, 2)
    for cell in range(pixels * slices):
        mine = slice(cell, None, pixels * slices)
        assert tuple(got[cell // slices, cell % slices]) == (near[mine].min(), far[mine].max())
    assert np.all(got[:, slices, 0] > got[:, slices, 1])  # the sixth slice of the pair: never marked
    np.testing.assert_array_equal(tg.p_sum.numpy().reshape(pixels, 3, 4)[:, :, :3], 0.0)  # D and P left alone


def pancake(n: int = 32, amp: float = 1.3) -> SheetField:
    """A Zel'dovich pancake past shell crossing (x_z = q_z − A sin(2π (q_z − ½)) / 2π, A > 1): a three-stream
    layer about z = ½, bounded by two caustics thinner than a depth slice, with one stream in front and behind."""
    q = (np.arange(n) + 0.5) / n
    q = np.stack(np.meshgrid(q, q, q, indexing="ij"), axis=-1).reshape(-1, 3)
    x = q.copy()
    x[:, 2] -= amp / (2 * np.pi) * np.sin(2 * np.pi * (q[:, 2] - 0.5))
    return SheetField(np.mod(x, 1.0), particle_mass=1.0 / n**3, box=1.0)


def test_caustics_behind_the_kbuffer_are_drawn_at_their_depth_and_width(device):
    """Seen through the pancake, most of a ray's ~90 events lie behind the k = 16 nearest: the caustics are
    drawn from the depth slices. The slices draw each slice's events between its nearest and farthest
    event's depth: RMSE 0.68 (0–255) against psea-exact; spread over their slices (Kaehler's plain slices,
    before issue 19) the caustics measured 1.83."""
    field = pancake()
    cam = fs.Camera(projection="ortho", azimuth=20, elevation=10)
    exact = fs.render(scene(64, camera=cam, renderer="psea-exact"), field=field, device=device)
    assert exact.extra["events"] > 4 * 16 * 64 * 64
    settings = scene(64, camera=cam, tf=exact.scene.transfer, renderer={"name": "psea"})
    image = fs.render(settings, field=field, device=device)
    assert image.extra["k"] == 16 and fs.compare(image.rgb8(), exact.rgb8())["rmse_255"] < 0.85
    # The optical depth stays exact: under absorption only (extinction linear in ρ, to the caustics'
    # clamped density) no k or slice count changes the image.
    tf = ABSORPTION.model_copy(update=dict(vmax=2.0e6, unit_distance=1.0e-6))
    exact = fs.render(scene(64, camera=cam, tf=tf, renderer="psea-exact"), field=field, device=device).raw
    assert 0.3 < exact[..., 3].max() < 0.99
    for k, slices in ((1, 1), (16, 254), (4, 5)):
        image = fs.render(scene(64, camera=cam, tf=tf, renderer={"name": "psea", "k": k, "voxel_slices": slices}),
                          field=field, device=device)  # fmt: skip
        np.testing.assert_allclose(image.raw, exact, atol=1e-5)  # measured ≤ 1.3e-6


def test_the_default_slices_are_within_their_error_bound_on_the_64_sheet(device):
    """The Zel'dovich demo at 64³ particles, 128² pixels, the default k = 16 and 218 slices against
    psea-exact: RMSE 0.27 with the default transfer function, 0.98 with the gallery's opaque one (before
    issue 19, at 256 plain slices: 0.73 and 2.25)."""
    field = zeldovich(n=64)
    opaque = fs.TransferFunction(scale="log", opacity=[(0, 0), (0.5, 0.05), (1, 1)], unit_distance=field.box / 100)
    for tf, bound in ((None, 0.35), (opaque, 1.25)):
        exact = fs.render(fs.Scene(transfer=tf or fs.TransferFunction(), render=fs.RenderSettings(
            width=128, height=128, renderer="psea-exact")), field=field, device=device)  # fmt: skip
        settings = fs.Scene(transfer=exact.scene.transfer, render=fs.RenderSettings(width=128, height=128))
        image = fs.render(settings, field=field, device=device)
        assert image.renderer == "psea" and image.extra["voxel_slices"] == 254
        assert fs.compare(image.rgb8(), exact.rgb8())["rmse_255"] < bound


def test_the_kbuffer_memory_estimate_is_its_buffers_and_fits_800_mib_at_512():
    from fieldscope.render.renderers.psea import PseaOptions

    default = PseaOptions()
    assert psea_plan.kbuffer_bytes(512, 512, default.k, default.voxel_slices) <= 800 * 2**20
    for k, slices in ((16, 254), (3, 7)):
        arrays = psea_plan._kbuffer_arrays("cpu", k, slices, 24, 16)
        assert sum(a.capacity for a in arrays) == psea_plan.kbuffer_bytes(24, 16, k, slices)


@pytest.mark.parametrize("mode", ["dvr", "projection"])
def test_block_culling_and_lod_off_do_not_change_the_image(device, mode):
    field = zeldovich(n=16)
    close = fs.Camera(azimuth=30, elevation=20, zoom=2.5)  # part of the box out of view: culled blocks
    images = [
        fs.render(
            scene(160, camera=close, mode=mode, renderer="psea", lod=False, cull=cull), field=field, device=device
        )
        for cull in (True, False)
    ]
    assert images[0].extra["block_pairs"] < images[1].extra["block_pairs"]  # culling dropped (tile, block) pairs
    np.testing.assert_allclose(images[0].raw, images[1].raw, rtol=1e-5, atol=1e-7)


def test_lod_draws_far_blocks_coarser_and_keeps_the_mass(device):
    field = smooth_sheet(n=32)
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, target=(0.5, 0.5, 0.5), ortho_height=4.0, distance=3)
    results = {
        lod: fs.render(scene(32, camera=cam, mode="projection", renderer="psea", lod=lod), field=field, device=device)
        for lod in (True, False)
    }
    assert results[True].extra["coarse_blocks"] > 0 and results[False].extra["coarse_blocks"] == 0
    for r in results.values():  # Σ column × pixel area = the box's mass (1), at either level of detail
        assert r.raw.sum() * (4.0 / 32) ** 2 == pytest.approx(1.0, rel=2e-2)


def test_frames_average_each_pixel_over_its_area(device):
    """Frames at sub-pixel offsets average what a pixel covers: the unit cube's stream-count projection
    (Σ chord = 1 where a ray crosses it) times the pixel area sums to the cube's face, 1, which pixel
    centres alone miss by the edge pixels (8 % in this framing); the DVR's interior pixels keep their value."""
    g = np.linspace(0.0, 1.0, 8)
    q = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    field = SheetField(q, particle_mass=1.0).select("streams")
    size, height = 20, 1.3  # pixels of 0.065: the cube's edges fall inside pixels
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, target=(0.5, 0.5, 0.5), ortho_height=height,
                    distance=3)  # fmt: skip
    area = {}
    for frames in (1, 64):
        r = fs.render(scene(size, camera=cam, mode="projection", renderer="psea", frames=frames), field=field,
                      device=device)  # fmt: skip
        area[frames] = r.raw.sum() * (height / size) ** 2
    assert area[1] == pytest.approx(1.04**2, rel=1e-4)  # 16 × 16 pixel centres inside
    assert area[64] == pytest.approx(1.0, abs=4e-3)
    dvr = {
        frames: fs.render(scene(size, ABSORPTION, cam, renderer="psea", frames=frames), field=field, device=device)
        for frames in (1, 8)
    }
    inner = slice(4, 16)  # pixels wholly inside the cube's image
    np.testing.assert_allclose(dvr[8].raw[inner, inner], dvr[1].raw[inner, inner], rtol=1e-5, atol=1e-7)
    edge = dvr[8].raw[inner, 2, 3]  # the column straddling x = 0: a fraction of the inside's opacity
    assert np.all((edge > 0.1 * dvr[1].raw[inner, 5, 3]) & (edge < 0.9 * dvr[1].raw[inner, 5, 3]))


def test_stream_count_is_one_on_a_lattice_and_three_through_a_fold(device):
    def fold(q):
        x = q.copy()
        x[:, 0] = 0.5 - 0.8 * (q[:, 0] - 0.5) + 8.0 * (q[:, 0] - 0.5) ** 3  # three layers for |x − 0.5| < 0.097
        return x

    g = np.linspace(0.0, 1.0, 16)
    q = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    cam = fs.Camera(projection="ortho", azimuth=0, elevation=0, target=(0.5, 0.5, 0.5), ortho_height=1.2, distance=3)
    columns = {}
    for name, x in (("flat", q), ("fold", fold(q))):
        field = SheetField(x, particle_mass=1.0).select("streams")
        r = fs.render(scene(60, camera=cam, mode="projection", renderer="psea"), field=field, device=device)
        columns[name] = r.raw  # Σ chord = streams × the depth (1) along z
    row = 30  # y = 0.5
    xs = (np.arange(60) + 0.5) / 60 * 1.2 - 0.1
    np.testing.assert_allclose(columns["flat"][row, (xs > 0.05) & (xs < 0.95)], 1.0, rtol=1e-3)
    np.testing.assert_allclose(columns["fold"][row, np.abs(xs - 0.5) < 0.08], 3.0, rtol=1e-3)
    np.testing.assert_allclose(columns["fold"][row, (xs > 0.15) & (xs < 0.35)], 1.0, rtol=1e-3)


def test_cli_renders_the_z0_box_with_psea_by_default_as_dvr(tmp_path, capsys):
    from PIL import Image

    from fieldscope.cli import main

    path = data_file("darkmatter/arepo_dm_L50n32_snap_007.hdf5")
    out = tmp_path / "dm.png"
    args = ["render", str(path), "--renderer", "psea", "--width", "64", "--height", "64", "--json", "-o", str(out)]
    assert main([*args, "--k", "8", "--voxel-slices", "32", "--lod", "off"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["mode"] == "dvr" and info["renderer"] == "psea" and info["k"] == 8 and info["voxel_slices"] == 32
    image = np.asarray(Image.open(out).convert("L")).astype(float)
    assert image.max() > 100 and (image > 10).mean() > 0.2
    scene_back = fs.Scene.load(out)
    assert (
        scene_back.render.renderer.k == 8 and scene_back.render.renderer.lod is False and scene_back.data.part == "dm"
    )


def test_bad_psea_settings_are_one_line_errors(tmp_path, capsys):
    from fieldscope.cli import main

    assert main(["render", "--demo", "sheet", "--k", "0", "-o", str(tmp_path / "a.png")]) == 2
    assert "k" in capsys.readouterr().err
    assert main(["render", "--demo", "sheet", "--mode", "mip", "-o", str(tmp_path / "b.png")]) == 2
    err = capsys.readouterr().err
    assert "no renderer draws 'mip' images of sheet fields" in err and "dvr or projection" in err
    assert not (tmp_path / "a.png").exists() and not (tmp_path / "b.png").exists()


def test_the_cuda_work_layout_draws_the_same_image(device):
    """CUDA spreads each (tile, block) pair over CUDA_SPLIT threads; run that layout on one CPU thread (no
    races) and compare with the per-tile layout."""
    field = zeldovich(n=16)
    result = fs.render(scene(96, mode="projection", renderer="psea", lod=False), field=field, device=device)
    cam = result.scene.camera.params(96, 96)
    p = psea_plan.plan(field, cam, 96, 96, device, lod=False)
    work, units = p.work(device, per_pair=True)
    assert work.split == psea_plan.CUDA_SPLIT and units == len(p.pair_tile)
    tg = psea_plan._targets(device, False)
    tg.column = wp.zeros(96 * 96, dtype=wp.float32, device=device)
    wp.launch(psea.sheet_raster_kernel("column"), dim=units * work.split, inputs=[0, cam, field.device_arg(device),
              work, tg], device=device)  # fmt: skip
    np.testing.assert_allclose(tg.column.numpy().reshape(96, 96), result.raw, rtol=1e-5, atol=1e-6)


def test_a_sheet_too_large_for_memory_or_without_a_lattice_is_refused_in_one_line(tmp_path, capsys):
    from fieldscope.cli import main

    out = tmp_path / "c.png"
    assert main(["render", "--demo", "sheet", "--voxel-slices", "4096", "--width", "2048", "--height", "2048",
                 "-o", str(out)]) == 2  # fmt: skip
    assert "4096 depth slices needs" in capsys.readouterr().err and not out.exists()
    galaxy = data_file("sph/swift_MW_galaxy.hdf5")  # dark matter of a zoom galaxy: no initial lattice
    assert main(["render", str(galaxy), "--renderer", "psea", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "dm particles as a phase-space sheet" in err and "do not map to a Lagrangian grid" in err
    assert len(err.splitlines()) == 1 and not out.exists()


def test_concurrent_sheet_renders_do_not_share_buffers():
    """The explorer renders its clients' frames in threads at once: each keeps its own k-buffer."""
    from concurrent.futures import ThreadPoolExecutor

    field = zeldovich(n=16)
    views = [scene(64, camera=fs.Camera(azimuth=a, elevation=10), renderer="psea") for a in (0, 40, 80, 120)]
    alone = [fs.render(v, field=field, device="cpu").raw for v in views]
    with ThreadPoolExecutor(4) as pool:
        together = list(pool.map(lambda v: fs.render(v, field=field, device="cpu").raw, views * 2))
    for k, image in enumerate(together):
        np.testing.assert_array_equal(image, alone[k % 4])


def test_tetrahedra_just_in_front_of_a_perspective_eye_are_drawn(device):
    """An eye inside the sheet, a hair (1e-12) behind a lattice plane: that plane's vertices project ~1e11 pixels
    off the image. Their bounds are clamped as floats before becoming ints (x86 turned them into INT_MIN and
    dropped the layer in front of the eye; CUDA saturates and drew it): the stream count's column is the ray's
    length through the lattice in front of the eye, 0.5 / cos θ, at every pixel."""
    g = np.linspace(-0.5, 0.5, 9)
    field = SheetField(np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3), 1.0).select("streams")
    eye_inside = fs.Camera(
        projection="perspective", azimuth=0, elevation=0, target=(0, 0, -0.25), distance=0.25 + 1e-12
    )
    images = {}
    for renderer in ("psea", "psea-exact"):
        settings = scene(32, camera=eye_inside, mode="projection", renderer=renderer, lod=False)
        images[renderer] = fs.render(settings, field=field, device=device).raw
    u = (np.arange(32) + 0.5) / 16 - 1.0
    tan = np.tan(np.radians(15.0)) * np.hypot(*np.meshgrid(u, u))
    np.testing.assert_allclose(images["psea"], 0.5 * np.sqrt(1 + tan**2), rtol=1e-4)
    np.testing.assert_allclose(images["psea-exact"], images["psea"], rtol=1e-6)


def test_an_eye_inside_the_zeldovich_sheet_draws_what_is_in_front_of_it(device):
    """psea with k holding every event is psea-exact, and the tetrahedra in front of the eye are drawn."""
    field = zeldovich(n=16)
    centre = tuple(float(c) for c in 0.5 * (field.bounds[0] + field.bounds[1]))
    inside = fs.Camera(azimuth=30, elevation=20, target=centre, distance=0.02 * float(field.box))
    exact = fs.render(scene(48, camera=inside, renderer="psea-exact"), field=field, device=device)
    kbuf = fs.render(scene(48, camera=inside, renderer="psea", k=1024, voxel_slices=8), field=field, device=device)
    assert (exact.raw[..., 3] > 1e-3).mean() > 0.9  # every ray meets the sheet in front of the eye
    np.testing.assert_allclose(kbuf.raw, exact.raw, atol=1e-5)


def test_a_slice_buffer_warp_cannot_index_is_refused_before_allocating(tmp_path, capsys):
    """2048² pixels × 512 slices = 2³¹ slice cells: fits an 80 GB GPU, but Warp refuses a dimension ≥ 2³¹. The
    largest array is the slices' D, P and marks, four words a pair of slices: 254 slices is the most at 2048²."""
    from fieldscope import device as devices
    from fieldscope.errors import ResourceError

    kept = devices.BUFFERS.cached_bytes()
    for slices, needs in ((512, "2,147,483,648 elements (2048x2048 pixels x 512 slices)"),
                          (255, "2,147,483,648 elements (2048x2048 pixels x 128 slice pairs x 4 words)")):  # fmt: skip
        with pytest.raises(ResourceError) as e:  # not Warp's ValueError: refused before any allocation
            psea_plan._kbuffer_arrays("cpu", 16, slices, 2048, 2048)
        message = str(e.value)
        assert f"{slices} depth slices needs {needs}" in message
        assert "\n" not in message and devices.BUFFERS.cached_bytes() == kept
    devices.check_elements(2048 * 2048 * 127 * 4, "254 slices")  # one slice pair fewer Warp can index

    from fieldscope.cli import main

    out = tmp_path / "big.png"
    args = ["render", "--demo", "sheet"]
    assert main([*args, "--width", "2048", "--height", "2048", "--voxel-slices", "512", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "2,147,483,648 elements" in err and not out.exists()


def test_kbuffers_kept_per_thread_are_bounded_and_released_when_the_thread_ends(monkeypatch):
    """The explorer gives each client a render thread: its k-buffer and slices go when the thread does, and
    all threads together keep at most the budget."""
    import gc
    import threading

    from fieldscope import device as devices

    field = zeldovich(n=16)
    settings = scene(64, renderer="psea", k=4, voxel_slices=16)
    one = psea_plan.kbuffer_bytes(64, 64, 4, 16)
    devices.release_thread_buffers()
    gc.collect()  # earlier tests' ended threads
    before = devices.BUFFERS.cached_bytes()
    monkeypatch.setattr(devices.BUFFERS, "budget", before + one)  # room for one client's set more
    alive, finish = [], threading.Event()

    def client():
        fs.render(settings, field=field, device="cpu")
        alive.append(devices.BUFFERS.cached_bytes(this_thread=True))
        finish.wait(30)

    threads = [threading.Thread(target=client) for _ in range(2)]
    for t in threads:
        t.start()
        while len(alive) < threads.index(t) + 1:
            t.join(0.05)
    assert alive == [one, one] and devices.BUFFERS.cached_bytes() == before + one  # the second evicted the first
    finish.set()
    for t in threads:
        t.join()
    gc.collect()
    assert devices.BUFFERS.cached_bytes() == before
    fs.render(settings, field=field, device="cpu")
    assert devices.BUFFERS.cached_bytes(this_thread=True) == one
    devices.release_thread_buffers()  # what a server calls when a client's thread is done
    assert devices.BUFFERS.cached_bytes(this_thread=True) == 0


def test_an_explorer_clients_render_thread_leaving_releases_its_kbuffer():
    """The explorer renders a client's frames on its own one-thread executor, shut down when the client
    leaves: the thread ends and its buffers go with it (no call from the server needed)."""
    import gc
    import time
    from concurrent.futures import ThreadPoolExecutor

    from fieldscope import device as devices

    field = zeldovich(n=16)

    def frame() -> int:
        fs.render(scene(64, renderer="psea", k=4, voxel_slices=16), field=field, device="cpu")
        return devices.BUFFERS.cached_bytes(this_thread=True)

    render = ThreadPoolExecutor(1, thread_name_prefix="client-render")
    kept = render.submit(frame)
    assert kept.result() == psea_plan.kbuffer_bytes(64, 64, 4, 16)
    before = devices.BUFFERS.cached_bytes()
    render.shutdown(wait=True)
    for _ in range(50):
        gc.collect()
        if devices.BUFFERS.cached_bytes() == before - kept.result():
            break
        time.sleep(0.02)
    assert devices.BUFFERS.cached_bytes() == before - kept.result()


@wp.kernel
def _bounds(cam: psea.CameraParams, verts: wp.array(dtype=wp.vec3), tet: wp.array(dtype=wp.vec4),
            ball: wp.array(dtype=wp.vec4), box: wp.array(dtype=wp.vec4)):  # fmt: skip
    i = wp.tid()
    a, b, c, d = verts[4 * i], verts[4 * i + 1], verts[4 * i + 2], verts[4 * i + 3]
    centre = (a + b + c + d) * 0.25
    radius = wp.max(wp.max(wp.length(a - centre), wp.length(b - centre)), wp.max(wp.length(c - centre),
                    wp.length(d - centre)))  # fmt: skip
    g0 = psea.world_plane(a, b, c, d)
    g1 = psea.world_plane(a, b, d, c)
    g2 = psea.world_plane(a, c, d, b)
    g3 = psea.world_plane(b, c, d, a)
    tet[i] = psea.tet_pixels(cam, a, b, c, d, g0, g1, g2, g3, radius)
    ball[i] = psea.sphere_pixels(cam, centre, radius)
    box[i] = psea.box_pixels(cam, wp.min(wp.min(a, b), wp.min(c, d)), wp.max(wp.max(a, b), wp.max(c, d)))


@pytest.mark.parametrize("projection", ["fisheye", "equirect", "perspective"])
def test_hull_rectangles_hold_every_pixel_whose_ray_meets_the_tetrahedron(projection):
    """The sphere rasteriser's bounds (:func:`psea.tet_pixels`, and :func:`psea.box_pixels` for the blocks'
    culling): every pixel whose ray meets a tetrahedron (or its bounding box) lies in its rectangle — needles,
    slivers and fat ones, near the eye and far, across the poles, the seam and behind a perspective eye — and
    the needles' rectangles are far smaller than their bounding balls'."""
    from .test_cameras import pixel_grid, rays

    rng = np.random.default_rng(7)
    n = 400
    base = rng.normal(size=(n, 1, 3)) * rng.choice([0.3, 1.0, 3.0], size=(n, 1, 1))
    shape = rng.normal(size=(n, 4, 3)) * rng.choice([0.02, 0.2, 1.0], size=(n, 1, 3))  # needles and slivers
    verts = (base + shape).reshape(-1, 3)
    w, h = (96, 48) if projection == "equirect" else (64, 64)
    camera = fs.Camera(projection=projection, eye=(0.1, -0.2, 0.05), azimuth=30, elevation=50, fov=120)
    cam = camera.framed(np.array([[-3.0] * 3, [3.0] * 3]), w / h)
    p = cam.params(w, h)
    out = [wp.zeros(n, dtype=wp.vec4) for _ in range(3)]
    wp.launch(_bounds, n, [p, wp.array(verts.astype(np.float32), dtype=wp.vec3), *out])
    tet, ball, box = (a.numpy().astype(np.float64) for a in out)
    xs = pixel_grid(w, h)
    d, o, _ = rays(cam, w, h, xs)
    px, py = np.floor(xs[:, 0]), np.floor(xs[:, 1])

    def inside(rect, k):  # the rasteriser's pixels of a rectangle: floor(x0 − ½) … ceil(x1 − ½)
        return (px >= np.floor(rect[k, 0] - 0.5)) & (px <= np.ceil(rect[k, 1] - 0.5)) & (
            py >= np.floor(rect[k, 2] - 0.5)) & (py <= np.ceil(rect[k, 3] - 0.5))  # fmt: skip

    def area(rect):
        return np.clip(rect[:, 1] - rect[:, 0], 0, w) * np.clip(rect[:, 3] - rect[:, 2], 0, h)

    tested = 0
    for k in range(n):
        a, b, c, e = verts[4 * k : 4 * k + 4]
        t_in, t_out = np.zeros(len(d)), np.full(len(d), np.inf)
        for f in ((a, b, c, e), (a, b, e, c), (a, c, e, b), (b, c, e, a)):
            normal = np.cross(f[1] - f[0], f[2] - f[0])
            normal = -normal if normal @ (f[3] - f[0]) > 0 else normal
            den, num = d @ normal, normal @ f[0] - o @ normal
            with np.errstate(divide="ignore", invalid="ignore"):
                t = num / den
            t_in = np.where(den < 0, np.maximum(t_in, t), t_in)
            t_out = np.where(den > 0, np.minimum(t_out, t), np.where((den == 0) & (num < 0), -np.inf, t_out))
        hit = (t_out > t_in * (1 + 1e-4) + 1e-6) & (np.linalg.norm(d, axis=1) > 0)
        tested += hit.any()
        assert not (hit & ~inside(tet, k)).any(), k
        assert not (hit & ~inside(box, k)).any(), k
    assert tested > n // 4
    small = (area(ball) > 0) & (area(ball) < w * h / 4)  # not spanning the image either way
    assert small.sum() > 20 and np.median(area(tet)[small] / area(ball)[small]) < 0.5

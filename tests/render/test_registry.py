"""Every registered renderer, on every field kind and in every mode it claims, on every device, against a
reference: a new renderer module is tested here by registering, with no list to extend.

References: for kinds with a point sampler (grid, SPH, Voronoi), the plain numpy integrator of
:mod:`._reference` over the field's own sampler (so this checks each renderer's ray set-up, lattice and
compositing; the samplers have their own oracle tests); for phase-space sheets, whose projection is exact,
the column density integrates to the mass in view, and the k-buffer DVR is measured against the exact
reference that sorts every event.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

import fieldscope as fs
from fieldscope import datasets
from fieldscope.fields import DeviceRequest, SphField, convert
from fieldscope.fields.points import sample_points
from fieldscope.fields.sheet import SheetField
from fieldscope.render import renderers

from ._reference import reference_image

SIZE = 12

#: Relative L1 error (mean |image − reference| / max |reference|) each renderer must reach; the default is
#: float32 against float64 on the same samples. Renderers that draw another representation than the
#: reference samples get what that representation differs by at these sizes.
TOLERANCE = {
    "resampled": 0.08,  # the field resampled onto 256³ voxels, then marched
    "sph-proxy": 0.08,  # its MIP and slice go through the resampled grid
    "voronoi-walk": 0.03,  # exact chords, where the reference samples segment midpoints
    ("exact", "projection"): 0.02,  # each particle's exact pixel average against point samples of the line
    ("psea", "dvr"): 0.05,  # 16 events per pixel, the rest in log-depth slices
}
DEFAULT_TOLERANCE = 2e-5


@functools.cache
def tiny(kind: str):
    """A tiny field of ``kind`` whose images take a moment."""
    if kind == "grid":
        return datasets.load_demo("marschner_lobb", n=12)
    if kind == "sph":
        rng = np.random.default_rng(5)
        pos = np.concatenate([rng.normal(0.5, 0.08, (60, 3)), rng.uniform(0, 1, (60, 3))])
        h = np.concatenate([rng.uniform(0.1, 0.2, 60), rng.uniform(0.2, 0.5, 60)])
        return SphField(pos, h, rng.uniform(0.5, 1.5, 120), kernel="cubic")
    if kind == "voronoi":
        return datasets.load_demo("voronoi_cloud", n=300)
    if kind == "sheet":
        # A periodic unit box displaced without shell crossing (one stream): its mass stays inside the box.
        q = (np.arange(8) + 0.5) / 8
        q = np.stack(np.meshgrid(q, q, q, indexing="ij"), axis=-1).reshape(-1, 3)
        x = q + 0.3 / (2 * np.pi) * np.sin(2 * np.pi * q[:, [1, 2, 0]])
        return SheetField(np.mod(x, 1.0), particle_mass=1.0 / 8**3, box=1.0)
    if kind == "neural":
        # An untrained network whose tables vary (no brick is skipped: the macrocells span every value).
        from fieldscope.fields import NeuralField
        from fieldscope.neural.hashgrid import Layout

        layout = Layout(table=64, coarsest=2, finest=8)
        params = layout.initial(7)
        params[: layout.tables] = np.random.default_rng(7).uniform(-0.5, 0.5, layout.tables)
        wide = (np.full((1, 1, 1), -1e9, np.float32), np.full((1, 1, 1), 1e9, np.float32))
        return NeuralField(params, layout, (8, 8, 8), (0.125,) * 3, (0.0,) * 3, (0.0, 1.0), wide)
    raise AssertionError(f"no tiny {kind} field: add one for the new kind")


def cases():
    out = []
    for name in renderers.names():
        r = renderers.get(name)
        for kind in r.kinds:
            for mode in r.modes:
                out.append(pytest.param(name, kind, mode, id=f"{name}-{kind}-{mode}"))
    return out


def scene_for(name: str, mode: str, **options) -> fs.Scene:
    opts = {"name": name, **options}
    if name == "stochastic":
        opts.update(p_min=1.0, p_max=1.0)  # every particle: the exact sum (unbiasedness is tested on its own)
    return fs.Scene(
        transfer=fs.TransferFunction(colormap="viridis", opacity=[(0.0, 0.0), (1.0, 0.8)]),
        camera=fs.Camera(projection="ortho", azimuth=30, elevation=20),
        render=fs.RenderSettings(mode=mode, renderer=opts, width=SIZE, height=SIZE, min_transmittance=0.0),
    )


def sampled(field, scene, device: str, name: str):
    """The reference's point sampler: the drawn field's own device sampler, as the kernels call it."""
    request = DeviceRequest(interpolation=scene.render.interpolation, linear=name == "voronoi-linear")
    data, key = field.device_arg(device, request), field.sampler_key(request)
    return lambda points: sample_points(key, data, points, device)


def relative_l1(image: np.ndarray, reference: np.ndarray) -> float:
    finite = np.isfinite(reference)
    assert np.array_equal(finite, np.isfinite(image)), "misses differ from the reference's"
    scale = np.abs(reference[finite]).max()
    assert scale > 0, "the reference is blank: the tiny field is not in view"
    return float(np.abs(image[finite] - reference[finite]).mean() / scale)


def test_every_registered_renderer_is_tested():
    assert len(cases()) >= 30 and {"grid_march", "exact", "psea"} <= set(renderers.names())


@pytest.mark.parametrize(("name", "kind", "mode"), cases())
def test_a_renderer_draws_what_it_claims_like_its_reference(name, kind, mode, device):
    field = tiny(kind)
    result = fs.render(scene_for(name, mode), field=field, device=device)
    assert result.renderer == name
    r = renderers.get(name)
    drawn = convert.convert(field, r.kinds)
    drawn = r.adapt(drawn) if r.adapt else drawn
    tolerance = TOLERANCE.get((name, mode), TOLERANCE.get(name, DEFAULT_TOLERANCE))
    if kind == "sheet":
        _against_the_sheet_reference(result, drawn, name, mode, device, tolerance)
        return
    reference = reference_image(result.scene, drawn.bounds, sampled(drawn, result.scene, device, name))
    assert relative_l1(result.raw, reference) < tolerance


def _against_the_sheet_reference(result, sheet, name, mode, device, tolerance):
    if mode == "projection":
        extent = result.info()["extent"]
        pixel_area = (extent[1] - extent[0]) * (extent[3] - extent[2]) / (SIZE * SIZE)
        in_view = result.raw.sum(dtype=np.float64) * pixel_area
        cubes = (sheet.n if sheet.box is not None else sheet.n - 1) ** 3
        assert in_view == pytest.approx(sheet.particle_mass * cubes, rel=2e-2)  # the framed box holds it all
        return
    if name == "psea-exact":  # the exact reference against a k-buffer deep enough to hold every event
        deep = fs.render(scene_for("psea", mode, k=1024, lod=False), field=sheet, device=device)
        assert relative_l1(deep.raw, result.raw) < DEFAULT_TOLERANCE
        return
    exact = fs.render(scene_for("psea-exact", mode), field=sheet, device=device)
    assert relative_l1(result.raw, exact.raw) < tolerance


@pytest.mark.parametrize(("name", "kind", "mode"), cases())
def test_the_same_seed_draws_the_same_image_on_the_cpu_and_on_cuda(name, kind, mode):
    """Counter-based random streams and one kernel source: jittered frames of every renderer agree across
    devices (to float32 rounding: the devices may contract and order float operations differently)."""
    from fieldscope import device as devices

    if not devices.cuda_available():
        pytest.skip("no CUDA device")
    scene = scene_for(name, mode)
    scene = fs.Scene.checked({**scene.model_dump(), "render": {**scene.render.model_dump(), "frames": 2, "seed": 7}})
    cpu = fs.render(scene, field=tiny(kind), device="cpu")
    cuda = fs.render(scene, field=tiny(kind), device="cuda:0")
    assert relative_l1(cuda.raw, cpu.raw) < max(DEFAULT_TOLERANCE, 1e-4 if name == "stochastic" else 0.0)

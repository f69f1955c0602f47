"""Automatic framing: a view along a world axis fits the data's box to the image; any other view frames the
bounding sphere; a resolved (saved) camera is kept as it is."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fieldscope as fs
from fieldscope.fields import SphField

#: Orbit angles looking along each world axis (−z, −x, −y).
AXIS_VIEWS = [(0.0, 0.0), (90.0, 0.0), (0.0, 90.0)]


def projected(box, camera) -> list[float]:
    """``[x0, x1, y0, y1]``: the extent of ``box``'s corners along the camera's right and up vectors."""
    corners = np.array([[x, y, z] for x in box[:, 0] for y in box[:, 1] for z in box[:, 2]])
    _, right, up, _ = camera.frame()
    u, v = corners @ np.round(right), corners @ np.round(up)
    return [u.min(), u.max(), v.min(), v.max()]


def periodic_box(side: float = 100.0, n: int = 4000) -> SphField:
    """Particles filling the periodic box [0, side]³ (supports crossing its faces, as a snapshot's do)."""
    rng = np.random.default_rng(3)
    positions = rng.uniform(0.0, side, (n, 3))
    return SphField(positions, np.full(n, 0.06 * side), np.ones(n), box=side)


def cloud() -> SphField:
    """An open, elongated cloud (no box): wider along x than along y and z."""
    rng = np.random.default_rng(4)
    positions = rng.normal(0.0, 1.0, (3000, 3)) * [4.0, 1.5, 2.0] + [10.0, -3.0, 1.0]
    return SphField(positions, np.full(len(positions), 0.3), np.ones(len(positions)))


def resolved(field, width=64, height=64, mode="projection", **camera) -> fs.Scene:
    scene = fs.Scene(camera=fs.Camera(**camera), render=fs.RenderSettings(mode=mode, width=width, height=height))
    return scene.resolved(field)


@pytest.mark.parametrize("az, el", AXIS_VIEWS)
def test_a_periodic_box_fills_the_image_for_every_axis(az, el):
    sc = resolved(periodic_box(), 1024, 1024, azimuth=az, elevation=el)
    box = np.array([[0.0] * 3, [100.0] * 3])
    # The image is the box face, edge to edge (its axes are ±x, ±y or ±z, as the view has them).
    np.testing.assert_allclose(sc.camera.extent(1024, 1024), projected(box, sc.camera), rtol=0, atol=1e-12)
    assert sc.camera.ortho_height == 100.0  # a pixel is 100/1024 of a unit, exactly
    right, up, forward = sc.camera.frame()[1:]
    assert np.allclose(np.abs(np.stack([right, up, forward])).sum(axis=0), 1.0, atol=1e-15)  # along the axes


def test_the_defaults_of_projections_mip_and_slices_fill_the_image():
    field = periodic_box()
    for mode in ("projection", "mip", "slice"):
        assert resolved(field, mode=mode).camera.ortho_height == 100.0, mode
    x0, x1, y0, y1 = fs.render(resolved(field, 32, 32), field=field, device="cpu").info()["extent"]
    np.testing.assert_allclose([x0, x1, y0, y1], [0, 100, 0, 100], atol=1e-12)


def test_the_image_fits_the_box_with_the_larger_side_centred():
    """A 2:1 image of a square face: the height spans the box, the box centred across the width."""
    x0, x1, y0, y1 = resolved(periodic_box(), 200, 100).camera.extent(200, 100)
    np.testing.assert_allclose([x0, x1, y0, y1], [-50.0, 150.0, 0.0, 100.0], atol=1e-12)
    x0, x1, y0, y1 = resolved(periodic_box(), 100, 400).camera.extent(100, 400)
    np.testing.assert_allclose([x0, x1, y0, y1], [0.0, 100.0, -150.0, 250.0], atol=1e-12)


@pytest.mark.parametrize("az, el", AXIS_VIEWS)
def test_an_open_cloud_fills_the_image_with_its_view_bounds(az, el):
    field = cloud()
    sc = resolved(field, 80, 60, azimuth=az, elevation=el)
    x0, x1, y0, y1 = sc.camera.extent(80, 60)
    u0, u1, v0, v1 = projected(field.view_bounds(), sc.camera)
    # The larger side, relative to the image's, spans the image; the other is centred.
    half_w = max(u1 - u0, (v1 - v0) * 80 / 60) / 2
    half_h = half_w * 60 / 80
    uc, vc = (u0 + u1) / 2, (v0 + v1) / 2
    assert [x0, x1, y0, y1] == pytest.approx([uc - half_w, uc + half_w, vc - half_h, vc + half_h], abs=1e-12)
    assert min(abs(x1 - x0 - (u1 - u0)), abs(y1 - y0 - (v1 - v0))) < 1e-12  # one side exactly


@pytest.mark.parametrize("projection, az, el", [("ortho", 30.0, 20.0), ("ortho", 0.0, 45.0), ("perspective", 0.0, 0.0)])
def test_oblique_and_perspective_views_frame_the_bounding_sphere(projection, az, el):
    """The framing these views had before: the sphere round the view bounds, plus 8 %."""
    field = periodic_box()
    lo, hi = field.view_bounds()
    radius = 0.54 * float(np.linalg.norm(hi - lo))
    cam = resolved(field, 150, 100, mode="dvr", projection=projection, azimuth=az, elevation=el).camera
    np.testing.assert_allclose(cam.target, 0.5 * (lo + hi), rtol=0, atol=0)
    if projection == "ortho":
        assert cam.ortho_height == 2.0 * radius and cam.distance == 2.0 * radius
    else:
        assert cam.distance == pytest.approx(radius / np.sin(np.radians(15.0)), rel=1e-15)


def test_zoom_narrows_the_fitted_view_about_the_box_centre():
    x0, x1, y0, y1 = resolved(periodic_box(), zoom=4.0).camera.extent(64, 64)
    np.testing.assert_allclose([x0, x1, y0, y1], [37.5, 62.5, 37.5, 62.5], atol=1e-12)


def test_a_saved_session_keeps_its_resolved_camera():
    """A session saved with the bounding sphere's framing (before views along an axis filled the image)
    redraws that view, and a resolved scene's camera survives the JSON round trip."""
    field = periodic_box()
    old = fs.Camera(projection="ortho", azimuth=0.0, elevation=0.0, target=(50.0, 50.0, 50.0), distance=200.0,
                    ortho_height=187.0, fov=30.0)  # fmt: skip
    scene = fs.Scene(camera=old, render=fs.RenderSettings(mode="projection", width=32, height=32))
    assert scene.resolved(field).camera == old
    now = resolved(field)
    again = fs.Scene.from_json(now.to_json())
    assert again.camera == now.camera and again.resolved(field).camera == now.camera
    assert json.loads(now.to_json())["camera"]["ortho_height"] == 100.0


def test_the_command_line_zoom_is_relative_to_the_fitted_view(tmp_path, capsys):
    from fieldscope.cli import main

    code = main(["render", "--demo", "voronoi_cloud", "--mode", "projection", "--width", "16", "--height", "16",
                 "--zoom", "2", "--json", "-o", str(tmp_path / "z.png")])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0
    np.testing.assert_allclose(json.loads(out)["extent"], [0.25, 0.75, 0.25, 0.75], atol=1e-12)

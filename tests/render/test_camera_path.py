"""Camera paths (issue 20): keyframes interpolated through every keyframe with continuous first derivatives,
quaternion slerp of the orientation, and the built-in orbit, flythrough and zoom."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import TypeAdapter

import fieldscope as fs
from fieldscope.errors import InvalidParameterError
from fieldscope.render import camera_path
from fieldscope.render.camera import look_at
from fieldscope.render.camera_path import CameraPath, Keyframe

BOUNDS = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
KEYS = [
    Keyframe(eye=(3.0, 0.5, 0.5), target=(0.5, 0.5, 0.5), fov=30, vmin=1.0, time=0.0),
    Keyframe(eye=(0.5, 3.0, 0.6), target=(0.5, 0.4, 0.5), up=(0, 0, 1), fov=45, vmin=2.0, time=1.0),
    Keyframe(eye=(-2.0, 0.2, 0.5), target=(0.6, 0.5, 0.5), fov=20, vmin=4.0, time=3.0),
    Keyframe(eye=(0.5, 0.5, -3.0), target=(0.5, 0.5, 0.4), fov=35, vmin=3.0, time=4.0),
]


def test_the_spline_passes_through_every_keyframe_with_continuous_first_derivatives():
    points = np.array([k.eye for k in KEYS])
    np.testing.assert_allclose(camera_path.catmull_rom(points, np.arange(4.0)), points, atol=1e-12)
    h = 1e-6
    for k in (1.0, 2.0):  # the tangent from either side of an inner keyframe
        left = (camera_path.catmull_rom(points, [k]) - camera_path.catmull_rom(points, [k - h])) / h
        right = (camera_path.catmull_rom(points, [k + h]) - camera_path.catmull_rom(points, [k])) / h
        np.testing.assert_allclose(left, right, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(right[0], (points[int(k) + 1] - points[int(k) - 1]) / 2, rtol=1e-4, atol=1e-4)


def test_keyframe_views_are_reached_exactly_and_orientations_slerp_between():
    frames = 3 * 8 + 1  # keyframe k at frame 8k
    views = camera_path.interpolate(KEYS, frames)
    for k, key in enumerate(KEYS):
        view = views[8 * k]
        np.testing.assert_allclose(view["eye"], key.eye, atol=1e-12)
        right, up, forward = look_at(np.subtract(key.target, key.eye), key.up)
        d = np.subtract(view["target"], view["eye"])
        np.testing.assert_allclose(d / np.linalg.norm(d), forward, atol=1e-9)
        np.testing.assert_allclose(view["up"], up, atol=1e-9)
        assert view["fov"] == pytest.approx(key.fov) and view["vmin"] == pytest.approx(key.vmin)
        assert view["time"] == pytest.approx(key.time)
        assert "vmax" not in view  # no keyframe sets it: the movie's fixed range
    # Between two keyframes the view turns at a constant rate (slerp): equal angles per frame.
    q0 = camera_path.quaternion(*look_at(np.subtract(KEYS[0].target, KEYS[0].eye), KEYS[0].up))
    angles = []
    for view in views[:9]:
        d = np.subtract(view["target"], view["eye"])
        q = camera_path.quaternion(*look_at(d, view["up"]))
        angles.append(2 * np.arccos(min(1.0, abs(float(q @ q0)))))
    np.testing.assert_allclose(np.diff(angles), angles[8] / 8, rtol=1e-6)


def test_an_orbit_circles_the_target_at_a_constant_distance_and_elevation():
    path = TypeAdapter(CameraPath).validate_python({"kind": "orbit", "frames": 12, "elevation": 30})
    cams = camera_path.cameras(path, fs.Camera(), BOUNDS, 1.0)
    assert len(cams) == 12
    eyes = np.array([c.frame()[0] for c, _ in cams])
    centre = np.full(3, 0.5)
    dist = np.linalg.norm(eyes - centre, axis=1)
    np.testing.assert_allclose(dist, dist[0], rtol=1e-12)
    np.testing.assert_allclose((eyes[:, 1] - 0.5) / dist, np.sin(np.radians(30)), atol=1e-12)
    np.testing.assert_allclose([c.azimuth for c, _ in cams], np.arange(12) * 30.0)


def test_a_flythrough_passes_through_its_points_looking_ahead():
    points = [(0.1, 0.1, 0.1), (0.5, 0.5, 0.9), (0.9, 0.2, 0.5)]
    path = TypeAdapter(CameraPath).validate_python({"kind": "flythrough", "frames": 9, "points": points})
    cams = camera_path.cameras(path, fs.Camera(projection="fisheye"), BOUNDS, 1.0)
    eyes = np.array([c.frame()[0] for c, _ in cams])
    np.testing.assert_allclose(eyes[[0, 4, 8]], points, atol=1e-9)
    forward = np.array([c.frame()[3] for c, _ in cams])
    step = np.diff(eyes, axis=0)
    assert np.all(np.einsum("ij,ij->i", forward[:-1], step) > 0)  # looking where it goes
    assert all(c.projection == "fisheye" for c, _ in cams)


def test_a_zoom_magnifies_geometrically():
    path = TypeAdapter(CameraPath).validate_python({"kind": "zoom", "frames": 5, "start": 1.0, "end": 16.0})
    cams = camera_path.cameras(path, fs.Camera(), BOUNDS, 1.0)
    np.testing.assert_allclose([c.zoom for c, _ in cams], [1, 2, 4, 8, 16])
    d = [c.distance for c, _ in cams]
    np.testing.assert_allclose(np.array(d[:-1]) / np.array(d[1:]), 2.0)


def test_a_path_is_saved_in_the_session_and_bad_paths_are_one_line():
    scene = fs.Scene(path={"kind": "keyframes", "frames": 30, "keyframes": [k.model_dump() for k in KEYS[:2]]})
    again = fs.Scene.from_json(scene.to_json())
    assert again.path == scene.path and again.path.keyframes[1].up == (0, 0, 1)
    for bad, words in (
        ({"kind": "flythrough", "points": [(0, 0, 0)]}, "at least 2 points"),
        ({"kind": "orbit", "frames": 0}, "path.frames"),
        ({"kind": "spiral"}, "path"),
        ({"kind": "keyframes", "keyframes": [dict(eye=(1, 1, 1), target=(1, 1, 1)), KEYS[0].model_dump()]}, "differ"),
    ):
        with pytest.raises(InvalidParameterError, match=words) as e:
            fs.Scene(path=bad)
        assert "\n" not in str(e.value)
    one = fs.Scene(path={"kind": "keyframes", "keyframes": [KEYS[0].model_dump()]})  # kept while being built
    with pytest.raises(InvalidParameterError, match="at least 2 keyframes"):
        camera_path.cameras(one.path, fs.Camera(), BOUNDS, 1.0)

"""Explorer protocol over a real WebSocket (FastAPI's TestClient): frames, changes, errors that keep serving."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from PIL import Image

pytest.importorskip("fastapi")
from fastapi.testclient import TestClient  # noqa: E402

from fieldscope import DataSource, RenderSettings, Scene  # noqa: E402
from fieldscope.app.protocol import parse, unpack_frame  # noqa: E402
from fieldscope.app.server import create_app  # noqa: E402
from fieldscope.app.viewer import Viewer  # noqa: E402
from fieldscope.errors import InvalidParameterError  # noqa: E402

SCENE = Scene(data=DataSource(demo="shells", options={"n": 32}), render=RenderSettings(width=64, height=48))
#: The Host TestClient sends.
TEST_HOSTS = ("testserver",)


def make_client(scene: Scene, root, **access) -> TestClient:
    """A TestClient on the explorer (its requests name the Host ``testserver``)."""
    return TestClient(create_app(scene, root, device="cpu", hosts=TEST_HOSTS, **access))


def next_frame(ws, converged=False):
    """The next binary frame (header, RGB pixels), skipping text messages; the converged one if asked."""
    while True:
        message = ws.receive()
        if message.get("bytes") is None:
            continue
        header, image = unpack_frame(message["bytes"])
        if converged and not header["converged"]:
            continue
        return header, np.asarray(Image.open(io.BytesIO(image)).convert("RGB"))


def next_text(ws) -> dict:
    """The next JSON text message (frames skipped: they may come between a message and its reply)."""
    while (message := ws.receive()).get("text") is None:
        pass
    return json.loads(message["text"])


def next_error(ws):
    while True:
        message = ws.receive()
        if message.get("text") is not None:
            reply = json.loads(message["text"])
            if reply["type"] == "error":
                return reply["message"]


@pytest.fixture
def client(tmp_path):
    return make_client(SCENE, tmp_path)


def test_frames_follow_camera_and_transfer_changes(client):
    with client.websocket_connect("/ws") as ws:
        header, first = next_frame(ws, converged=True)
        assert header["format"] == "png" and header["frames"] == 16 and first.shape == (48, 64, 3)
        assert first.max() > 50
        ws.send_text(json.dumps({"type": "camera", "camera": {"azimuth": 60.0}}))
        header, turned = next_frame(ws, converged=True)
        assert header["version"] >= 1 and np.abs(turned.astype(int) - first).max() > 30
        ws.send_text(json.dumps({"type": "transfer", "transfer": {"colormap": "gray"}}))
        _, gray = next_frame(ws, converged=True)
        assert np.abs(gray[..., 0].astype(int) - gray[..., 2]).max() < 3  # a grey image now
        assert np.abs(gray.astype(int) - turned).max() > 30


def test_info_describes_the_field_and_open_switches_files(client, tmp_path):
    np.save(tmp_path / "cube.npy", np.arange(4 * 5 * 6, dtype=np.float32).reshape(4, 5, 6))
    with client.websocket_connect("/ws") as ws:
        info = json.loads(ws.receive_text())
        assert info["type"] == "info" and info["field"]["kind"] == "grid"
        tf = info["scene"]["transfer"]  # resolved: the histogram spans the TF's range on its axis
        assert info["histogram"]["lo"] == pytest.approx(tf["vmin"]) and info["histogram"]["hi"] == pytest.approx(
            tf["vmax"]
        )
        assert len(info["histogram"]["counts"]) == 128 and 0.9 * 32**3 < sum(info["histogram"]["counts"]) <= 32**3
        assert "grid_march" in info["renderers"] and len(info["colormaps"]["viridis"]) == 32
        ws.send_text(json.dumps({"type": "open", "path": "cube.npy"}))
        while True:
            message = ws.receive()
            if message.get("text") and json.loads(message["text"])["type"] == "info":
                assert json.loads(message["text"])["field"]["dims"] == [4, 5, 6]
                break
        header, image = next_frame(ws, converged=True)
        assert image.shape == (48, 64, 3)


def test_status_messages_name_the_stages_of_reading_and_preparing(tmp_path, monkeypatch):
    """The stages the command line draws as bars come to the page as status lines (here with no delay; the
    explorer names a stage once it has run half a second)."""
    from fieldscope import progress

    monkeypatch.setattr(progress, "STATUS_DELAY", 0.0)
    np.save(tmp_path / "cube.npy", np.ones((4, 5, 6), np.float32))
    scene = Scene(data=DataSource(demo="voronoi_cloud", options={"n": 200}), render=RenderSettings(
        mode="projection", width=32, height=24))  # fmt: skip
    statuses = []

    def until_converged(ws) -> None:
        while (message := ws.receive()).get("text") is not None or not unpack_frame(message["bytes"])[0]["converged"]:
            if message.get("text") is not None and json.loads(message["text"])["type"] == "status":
                statuses.append(json.loads(message["text"]))

    with make_client(scene, tmp_path).websocket_connect("/ws") as ws:
        until_converged(ws)  # the first frame draws the cells: their mesh is built for it
        ws.send_text(json.dumps({"type": "open", "path": "cube.npy"}))
        until_converged(ws)
    messages = [s["message"] for s in statuses]
    assert "mesh…" in messages and "read cube.npy…" in messages, messages
    assert all(set(s) == {"type", "message", "done", "total"} for s in statuses if s["message"] != "loading (open)")


def test_bad_messages_get_errors_and_the_server_keeps_serving(client, tmp_path):
    (tmp_path.parent / "secret.npy").write_bytes(b"")
    with client.websocket_connect("/ws") as ws:
        next_frame(ws)
        for text, expected in (
            ("{not json", "not JSON"),
            (json.dumps({"type": "resize", "width": 100000, "height": 10}), "width"),
            (json.dumps({"type": "open", "path": "../secret.npy"}), "outside the data root"),
            (json.dumps({"type": "render", "render": {"mode": "holography"}}), "render.mode"),
            (json.dumps({"type": "render", "render": {"renderer": "stochastic"}}), "cannot draw 'dvr' images of grid"),
            (json.dumps({"type": "explode"}), "type"),
            (json.dumps({"type": "interaction", "event": {"type": "Teleport"}}), "unknown interaction"),
        ):
            ws.send_text(text)
            assert expected in next_error(ws)
        ws.send_text(json.dumps({"type": "camera", "camera": {"elevation": 30.0}}))
        header, image = next_frame(ws, converged=True)  # still serving
        assert image.max() > 50


def test_orbit_by_drag_changes_the_camera(tmp_path):
    viewer = Viewer(SCENE, tmp_path, device="cpu")
    viewer.next_frame()
    viewer.process_interaction_event({"type": "LeftButtonPress", "x": 0.5, "y": 0.5})
    viewer.process_interaction_event({"type": "MouseMove", "x": 0.25, "y": 0.6})
    viewer.process_interaction_event({"type": "LeftButtonRelease", "x": 0.25, "y": 0.6})
    assert viewer.scene.camera.azimuth == pytest.approx(45.0) and viewer.scene.camera.elevation == pytest.approx(18.0)
    distance = viewer.scene.camera.distance
    viewer.process_interaction_event({"type": "MouseWheel", "delta": -1})
    assert viewer.scene.camera.zoom == pytest.approx(1.1)
    assert viewer.scene.camera.distance == pytest.approx(distance / 1.1)  # the eye moves in


def test_pan_moves_the_target_in_the_image_plane(tmp_path):
    viewer = Viewer(SCENE, tmp_path, device="cpu")
    cam = viewer._camera()
    viewer.process_interaction_event({"type": "RightButtonPress", "x": 0.5, "y": 0.5})
    viewer.process_interaction_event({"type": "MouseMove", "x": 0.6, "y": 0.5})
    viewer.process_interaction_event({"type": "RightButtonRelease", "x": 0.6, "y": 0.5})
    moved = np.subtract(viewer.scene.camera.target, cam.target)
    view_height = 2 * cam.distance * np.tan(np.radians(cam.fov) / 2)
    # Azimuth 0 looks along -z with +x right: dragging right by 0.1 widths moves the target 0.1 widths to -x.
    np.testing.assert_allclose(moved, [-0.1 * view_height * 64 / 48, 0, 0], atol=1e-9)
    assert viewer.scene.camera.azimuth == cam.azimuth


def test_rescale_to_data_and_to_visible(tmp_path):
    viewer = Viewer(SCENE, tmp_path, device="cpu")
    values = viewer.field.sample_values()
    viewer.rescale("data", clip=0.0)
    tf = viewer._resolved().transfer
    assert (tf.vmin, tf.vmax) == (pytest.approx(values.min()), pytest.approx(values.max()))
    viewer.update_camera({"projection": "ortho", "zoom": 8.0})  # a column through the centre in view
    viewer.rescale("visible", clip=0.0)
    tf, cam = viewer._resolved().transfer, viewer._resolved().camera
    x, y, _ = (viewer.field.sample_positions() - cam.target).T
    half_h = cam.ortho_height / 2  # azimuth 0: +x right, +y up
    seen = values[(np.abs(x) <= half_h * 64 / 48) & (np.abs(y) <= half_h)]
    assert 0 < seen.size < values.size / 10
    assert (tf.vmin, tf.vmax) == (pytest.approx(seen.min()), pytest.approx(seen.max()))


def test_session_round_trip_gives_the_same_image(client):
    with client.websocket_connect("/ws") as ws:
        ws.send_text(json.dumps({"type": "camera", "camera": {"azimuth": 35.0, "elevation": -20.0}}))
        ws.send_text(
            json.dumps({"type": "transfer", "transfer": {"colormap": "viridis", "gaussians": [[0.5, 0.1, 2.0]]}})
        )
        _, before = next_frame(ws, converged=True)
        ws.send_text(json.dumps({"type": "session"}))
        while (reply := next_text(ws)).get("type") != "session":
            pass
        session = reply["scene"]
        assert session["camera"]["azimuth"] == 35.0 and session["transfer"]["colormap"] == "viridis"
    with client.websocket_connect("/ws") as ws:  # a new page: load the saved session
        ws.send_text(json.dumps({"type": "scene", "scene": session}))
        header, after = next_frame(ws, converged=True)
        assert header["camera"]["azimuth"] == 35.0
        np.testing.assert_array_equal(after, before)


def test_data_message_switches_field_and_bad_field_is_an_error(tmp_path):
    scene = Scene(data=DataSource(demo="bubble", options={"n": 4000}), render=RenderSettings(width=40, height=40))
    with make_client(scene, tmp_path).websocket_connect("/ws") as ws:
        info = json.loads(ws.receive_text())
        assert info["field"]["kind"] == "sph" and "density" in info["fields"]
        other = next(f for f in info["fields"] if f not in (info["selected"], "density"))
        ws.send_text(json.dumps({"type": "data", "field": other}))
        while (reply := next_text(ws))["type"] != "info":
            assert reply["type"] == "status"
        assert reply["scene"]["data"]["field"] == other
        ws.send_text(json.dumps({"type": "data", "field": "no_such_field"}))
        assert "no_such_field" in next_error(ws)
        assert next_frame(ws)[0]["width"] > 0


def test_a_changed_view_cancels_the_progressive_frame(tmp_path):
    big = SCENE.model_copy(update=dict(render=RenderSettings(width=512, height=512)))
    viewer = Viewer(big, tmp_path, "cpu")
    viewer._progressive(viewer.version)  # compiled and warm
    calls = []

    def change_after_first_round():
        calls.append(1)
        if len(calls) == 2:
            viewer.update_camera({"azimuth": 5.0})
        return False

    real = viewer.frames
    viewer.frames = lambda *a, **k: real(*a, **{**k, "cancel": lambda: change_after_first_round() or k["cancel"]()})
    header, image = viewer._progressive(viewer.version)
    from fieldscope.device import CANCEL_ROUNDS

    assert header.get("cancelled") and image == b"" and 2 <= len(calls) < CANCEL_ROUNDS


def test_stale_frames_are_dropped_and_interaction_is_fast_and_small(tmp_path):
    viewer = Viewer(SCENE.model_copy(update=dict(render=RenderSettings(width=600, height=400))), tmp_path, "cpu")
    viewer.update_camera({"azimuth": 10.0})
    header, image = viewer.next_frame()  # just changed: the interactive tier
    assert header["format"] == "jpeg" and header["width"] * header["height"] <= 256 * 256
    header, image = viewer._progressive(viewer.version - 1)  # rendered for a view that has changed since
    assert image == b"" and header["frames"] == 0
    png = viewer.screenshot()
    from fieldscope.render.film import SCENE_KEY

    with Image.open(io.BytesIO(png)) as im:
        assert im.size == (600, 400) and SCENE_KEY in im.text


def test_protocol_parse_errors_are_one_line():
    with pytest.raises(InvalidParameterError, match="exceeds"):
        parse("x" * (2 << 20))
    assert parse(json.dumps({"type": "resize", "width": 10, "height": 20})).width == 10


def test_eight_concurrent_clients_all_get_frames(client):
    """Eight sockets at once, each orbiting for a few frames: every one gets frames, the server survives."""
    from concurrent.futures import ThreadPoolExecutor

    def session(k):
        with client.websocket_connect("/ws") as ws:
            headers = [next_frame(ws)[0]]
            ws.send_text(json.dumps({"type": "camera", "camera": {"azimuth": 20.0 * k}}))
            headers.append(next_frame(ws)[0])
            return headers

    with ThreadPoolExecutor(8) as pool:
        results = list(pool.map(session, range(8)))
    assert len(results) == 8 and all(len(h) == 2 for h in results)
    with client.websocket_connect("/ws") as ws:  # still serving
        assert next_frame(ws)[0]["width"] > 0


@pytest.mark.parametrize(
    "args,message",
    [
        (["explore", "MISSING.hdf5"], "no such file"),
        (["explore", "--demo", "nope"], "unknown demo 'nope'"),
        (["explore", "--demo", "shells", "--data-root", "/no/such/dir"], "not a directory"),
    ],
)
def test_explore_bad_input_is_one_line_and_exit_2(capsys, args, message):
    from fieldscope.cli import main

    assert main([*args, "--no-browser"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_explore_cli_serves_a_real_file_over_websocket(tmp_path):
    """`fieldscope explore FILE` as a user runs it: a subprocess, the page, and a frame over a WebSocket."""
    import asyncio
    import urllib.request

    import websockets

    from ..conftest import data_file
    from .live import explorer

    swift = data_file("sph/swift_MW_galaxy.hdf5")
    with explorer([str(swift)]) as server:
        assert server.url.startswith(f"http://127.0.0.1:{server.port}/?token=")
        page = urllib.request.urlopen(server.url, timeout=5).read().decode()
        assert "transfer function" in page.lower() and 'src="/static/main.js"' in page

        async def client():
            async with websockets.connect(server.ws_url, max_size=None) as ws:
                info = json.loads(await ws.recv())
                await ws.send(json.dumps({"type": "resize", "width": 96, "height": 96}))
                while isinstance(message := await ws.recv(), str):
                    pass
                return info, unpack_frame(message)

        info, (header, image) = asyncio.run(asyncio.wait_for(client(), 120))
        assert info["field"]["kind"] == "sph" and info["field"]["count"] == 391 and "density" in info["fields"]
        assert info["parts"] == ["gas", "dm", "stars"] and header["width"] == 96
        assert info["scene"]["data"]["path"] == swift.name  # relative to the data root: no server path shown
        assert Image.open(io.BytesIO(image)).size == (96, 96)


def test_particle_dvr_previews_stochastically_then_converges_to_the_exact_image(tmp_path):
    from fieldscope import render

    scene = Scene(data=DataSource(demo="bubble", options={"n": 4000}), render=RenderSettings(width=48, height=40))
    viewer = Viewer(scene, tmp_path, "cpu")
    viewer.changed -= 1.0  # idle: straight to the full-size tier
    preview, _ = viewer.next_frame()
    assert preview["renderer"] == "stochastic" and preview["frames"] == 1 and not preview["converged"]
    final, png = viewer.next_frame()
    assert final["renderer"] == "stochastic" and final["frames"] == final["target"] == 2 and final["converged"]
    assert (viewer.resolved.render.preset, viewer.resolved.render.renderer.p_min) == ("exact", 1.0)  # every particle
    assert viewer.next_frame() is None  # converged: nothing more to send
    exact = render(viewer.resolved, device="cpu").rgb8()
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")), exact)


def test_the_explorer_opens_arepo_cells_and_draws_them_as_cells(tmp_path):
    from ..conftest import data_file

    path = data_file("voronoi/arepo_sfbox_L8n32_z15.hdf5")
    scene = Scene(data=DataSource(demo="shells", options={"n": 16}), render=RenderSettings(width=48, height=48))
    viewer = Viewer(scene, path.parent, "cpu")
    viewer.open(path.name, field="temperature")
    info = viewer.info("open")
    assert (
        info["field"]["kind"] == "voronoi" and "voronoi-walk" in info["renderers"] and info["selected"] == "temperature"
    )
    viewer.changed -= 1.0
    header, image = viewer.next_frame()
    assert header["renderer"] == "voronoi-walk" and header["converged"] is False  # 16 jittered frames follow
    while (frame := viewer.next_frame()) is not None:
        header, image = frame
    assert header["converged"] and np.asarray(Image.open(io.BytesIO(image))).max() > 50


def test_the_explorer_opens_dark_matter_and_draws_its_phase_space_sheet(tmp_path):
    from fieldscope import render

    from ..conftest import data_file

    path = data_file("darkmatter/arepo_dm_L50n32_snap_007.hdf5")
    scene = Scene(data=DataSource(demo="shells", options={"n": 16}), render=RenderSettings(width=48, height=48))
    viewer = Viewer(scene, path.parent, "cpu")
    viewer.open(path.name)  # no gas in the file: its dark matter
    info = viewer.info("open")
    assert info["field"]["part"] == "dm" and {"psea", "psea-exact"} <= set(info["renderers"])
    viewer.update_render({"renderer": "psea", "k": 8})
    viewer.changed -= 1.0
    header, png = viewer.next_frame()
    assert header["renderer"] == "psea" and header["converged"] and header["target"] == 1  # exact per pixel
    assert viewer.next_frame() is None
    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    np.testing.assert_array_equal(image, render(viewer.resolved, device="cpu").rgb8())
    assert image.max() > 100 and viewer.resolved.render.renderer.k == 8


@pytest.mark.parametrize("interacting", [True, False])
def test_a_change_arriving_as_a_frame_finishes_is_kept(tmp_path, monkeypatch, interacting):
    """The control thread applies messages while the render thread renders: a camera change that lands just as
    a frame of the old view is being kept must win (the saved session then held the view before the change)."""
    import threading
    import time

    from fieldscope.app.server import apply

    scene = Scene(data=DataSource(demo="shells", options={"n": 16}), render=RenderSettings(width=24, height=24))
    viewer = Viewer(scene, tmp_path, "cpu")
    keep = Viewer._full_size  # called as the render thread keeps a finished frame's scene
    control = []

    def change_meanwhile(self, resolved):
        if not control:
            message = parse(json.dumps({"type": "camera", "camera": {"azimuth": 77.0}}))
            control.append(threading.Thread(target=apply, args=(viewer, message)))
            control[0].start()
            control[0].join(0.5)  # with the viewer's lock held, the change waits for the frame's bookkeeping
        return keep(self, resolved)

    monkeypatch.setattr(Viewer, "_full_size", change_meanwhile)
    viewer.changed = time.monotonic() if interacting else 0.0
    viewer.next_frame()
    control[0].join()
    assert viewer.session()["scene"]["camera"]["azimuth"] == 77.0

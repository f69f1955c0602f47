"""The explorer against hostile input (FastAPI's TestClient): the data root, who may connect, bad messages,
and a fair share of the machine for every client."""

from __future__ import annotations

import io
import json
import os
import threading
import time

import numpy as np
import pytest
from PIL import Image

pytest.importorskip("fastapi")
from starlette.testclient import WebSocketDenialResponse  # noqa: E402

from fieldscope import DataSource, RenderSettings, Scene  # noqa: E402
from fieldscope.app.server import create_app, served_hosts, starting_view  # noqa: E402
from fieldscope.errors import FieldscopeError  # noqa: E402
from fieldscope.render.film import SCENE_KEY  # noqa: E402

from .test_server import SCENE, make_client, next_error, next_frame  # noqa: E402


def send(ws, message) -> None:
    ws.send_text(json.dumps(message))


def next_reply(ws, kind: str) -> dict:
    """The next text message of type ``kind`` (frames and other messages skipped)."""
    while True:
        message = ws.receive()
        if message.get("text") is not None and (reply := json.loads(message["text"]))["type"] == kind:
            return reply


def next_info(ws, cause: str) -> dict:
    """The next ``info`` message caused by a message of type ``cause``."""
    while (info := next_reply(ws, "info"))["cause"] != cause:
        pass
    return info


def still_serving(ws) -> None:
    """The socket is open and its view still renders: a change gives a new frame."""
    send(ws, {"type": "camera", "camera": {"azimuth": 17.0}})
    while True:
        header, image = next_frame(ws)
        if header["camera"]["azimuth"] == 17.0:
            assert image.shape[2] == 3
            return


@pytest.fixture
def root(tmp_path):
    """A data root with a grid file in a sub-folder, beside a folder outside the root with a secret."""
    (tmp_path / "root" / "sub").mkdir(parents=True)
    (tmp_path / "outside").mkdir()
    np.save(tmp_path / "root" / "sub" / "cube.npy", np.arange(4 * 5 * 6, dtype=np.float32).reshape(4, 5, 6))
    np.save(tmp_path / "outside" / "secret.npy", np.ones((3, 3, 3), dtype=np.float32))
    return tmp_path / "root"


# ---------------------------------------------------------------------------------------- the data root
def test_scene_message_paths_are_taken_from_the_data_root_not_the_working_directory(root, monkeypatch):
    monkeypatch.chdir(root.parent / "outside")  # secret.npy lies in the working directory
    with make_client(SCENE, root).websocket_connect("/ws") as ws:
        next_reply(ws, "info")
        send(ws, {"type": "scene", "scene": {"data": {"path": "secret.npy"}}})
        assert "secret.npy: no such file under the data root" == next_error(ws)
        send(ws, {"type": "scene", "scene": {"data": {"path": "sub/cube.npy"}, "render": {"width": 32, "height": 32}}})
        info = next_info(ws, "scene")
        assert info["field"]["dims"] == [4, 5, 6] and info["scene"]["data"]["path"] == "sub/cube.npy"
        assert next_frame(ws)[1].shape == (32, 32, 3)


@pytest.mark.parametrize(
    "message",
    [
        {"type": "open", "path": "../outside/secret.npy"},
        {"type": "open", "path": "sub/../../outside/secret.npy"},
        {"type": "open", "path": "ABSOLUTE"},
        {"type": "open", "path": "link.npy"},  # a symlink under the root to the file outside
        {"type": "scene", "scene": {"data": {"path": "../outside/secret.npy"}}},
        {"type": "scene", "scene": {"data": {"path": "ABSOLUTE"}}},
        {"type": "scene", "scene": {"data": {"path": "link.npy"}}},
    ],
)
def test_paths_outside_the_root_are_refused_and_the_socket_keeps_serving(root, message):
    (root / "link.npy").symlink_to(root.parent / "outside" / "secret.npy")
    text = json.dumps(message).replace("ABSOLUTE", str(root.parent / "outside" / "secret.npy"))
    with make_client(SCENE, root).websocket_connect("/ws") as ws:
        next_frame(ws)
        ws.send_text(text)
        error = next_error(ws)
        assert error.endswith(": outside the data root") and str(root) not in error
        still_serving(ws)


def test_errors_name_files_relative_to_the_root(root):
    (root / "sub" / "bad.npy").write_bytes(b"garbage")
    with make_client(SCENE, root).websocket_connect("/ws") as ws:
        send(ws, {"type": "open", "path": "sub/bad.npy"})
        error = next_error(ws)
        assert error.startswith("sub/bad.npy: not a readable .npy file") and str(root) not in error


def test_a_forged_compressed_field_gets_a_one_line_error_and_the_socket_keeps_serving(root):
    """Files that claim to be a compressed field but are not one whole: refused by name, relative to the root."""
    import h5py

    with h5py.File(root / "sub" / "forged.h5", "w") as h5:
        h5.attrs.update(fieldscope_format="fieldscope-compressed", format_version=1, codec="neural",
                        codec_params="{}", quality="{}", field="value", dims=[8, 8, 8])  # fmt: skip
        h5["payload"] = np.zeros(16, np.uint8)
        h5["macrocells/lo"] = h5["macrocells/hi"] = np.zeros((1, 1, 1), np.float32)
    with h5py.File(root / "sub" / "forged.h5", "r+") as h5:
        h5.attrs.update(spacing=[1.0] * 3, origin=[0.0] * 3, units="", length_units="", source="", dtype="float32",
                        value_range=[0.0, 1.0], original_bytes=2048, payload_bytes=16, ratio_float32=128.0,
                        ratio_stored=128.0)  # fmt: skip
    with h5py.File(root / "sub" / "bare.h5", "w") as h5:
        h5.attrs.update(fieldscope_format="fieldscope-compressed", codec="neural")
    with make_client(SCENE, root).websocket_connect("/ws") as ws:
        next_frame(ws)
        for name, message in (("forged", "the neural payload does not decode"), ("bare", "a compressed field without")):
            send(ws, {"type": "open", "path": f"sub/{name}.h5"})
            error = next_error(ws)
            assert error.startswith(f"sub/{name}.h5: {message}") and str(root) not in error, error
            assert len(error.splitlines()) == 1
            still_serving(ws)


def test_an_absolute_path_under_the_root_opens(root):
    with make_client(SCENE, root).websocket_connect("/ws") as ws:
        send(ws, {"type": "open", "path": str(root / "sub" / "cube.npy")})
        assert next_info(ws, "open")["scene"]["data"]["path"] == "sub/cube.npy"


def test_clients_see_paths_relative_to_the_root_only(root):
    scene = Scene(data=DataSource(path=str(root / "sub" / "cube.npy")), render=RenderSettings(width=24, height=24))
    client = make_client(scene, root)
    assert client.get("/api/scene").json()["data"]["path"] == "sub/cube.npy"
    assert client.get("/api/files").json() == ["sub/cube.npy"]
    with client.websocket_connect("/ws") as ws:
        assert next_reply(ws, "info")["scene"]["data"]["path"] == "sub/cube.npy"
        while True:  # the converged PNG carries the session: with the relative path
            message = ws.receive()
            if message.get("bytes") is not None:
                from fieldscope.app.protocol import unpack_frame

                header, png = unpack_frame(message["bytes"])
                if header["converged"]:
                    break
        embedded = json.loads(Image.open(io.BytesIO(png)).text[SCENE_KEY])
        assert embedded["data"]["path"] == "sub/cube.npy"
        send(ws, {"type": "session"})
        session = next_reply(ws, "session")["scene"]
        assert session["data"]["path"] == "sub/cube.npy"
        send(ws, {"type": "scene", "scene": session})  # the page's own session loads back
        assert next_info(ws, "scene")["scene"]["data"]["path"] == "sub/cube.npy"


def test_a_starting_file_outside_the_root_is_refused(root):
    with pytest.raises(FieldscopeError, match="outside the data root"):
        create_app(Scene(data=DataSource(path=str(root.parent / "outside" / "secret.npy"))), root)
    with pytest.raises(FieldscopeError, match="outside the data root"):
        starting_view(root.parent / "outside" / "secret.npy", data_root=root)


def test_a_session_uses_its_data_folder_as_the_root(root, tmp_path, monkeypatch):
    """`fieldscope explore --session S` serves the session's data folder: the page can load its own session
    back and lists the files beside the data."""
    monkeypatch.chdir(tmp_path)
    session = Scene(data=DataSource(path="sub/cube.npy"), render=RenderSettings(width=24, height=24))
    session.save(root / "view.json")  # the data path is relative to the session file
    scene, data_root = starting_view(session=root / "view.json")
    assert data_root == (root / "sub").resolve() and scene.data.path == str((root / "sub" / "cube.npy").resolve())
    client = make_client(scene, data_root)
    assert client.get("/api/files").json() == ["cube.npy"]
    with client.websocket_connect("/ws") as ws:
        info = next_reply(ws, "info")
        send(ws, {"type": "scene", "scene": info["scene"]})
        assert next_info(ws, "scene")["field"]["dims"] == [4, 5, 6]


# ---------------------------------------------------------------------------------------- who may connect
TOKEN = "s3cret-token"


def refused_socket(client, url, **kwargs) -> None:
    """Open a socket that should be refused (the handshake runs on entering the block)."""
    with client.websocket_connect(url, **kwargs):
        pass


@pytest.fixture
def guarded(tmp_path):
    return make_client(SCENE, tmp_path, token=TOKEN)


def test_the_page_and_the_api_need_the_token(guarded):
    assert guarded.get("/").status_code == 403
    assert guarded.get("/api/files").status_code == 403
    assert guarded.get("/api/files?token=wrong").status_code == 403
    refused = guarded.get("/api/scene")
    assert refused.status_code == 403 and "token" in refused.text and refused.text.count("\n") == 1
    assert guarded.get("/static/main.js").status_code == 200  # the page's code is no secret
    page = guarded.get(f"/?token={TOKEN}")
    assert page.status_code == 200 and "transfer function" in page.text.lower()
    cookie = page.headers["set-cookie"]
    assert "fieldscope-token-80=" in cookie and "httponly" in cookie.lower() and "samesite=strict" in cookie.lower()
    assert guarded.get("/api/files").status_code == 200  # the cookie the page set carries the token


def test_the_socket_needs_the_token(guarded):
    for url in ("/ws", "/ws?token=wrong"):
        with pytest.raises(WebSocketDenialResponse) as refused:
            refused_socket(guarded, url)
        assert refused.value.status_code == 403 and "token" in refused.value.text
    with guarded.websocket_connect(f"/ws?token={TOKEN}") as ws:
        assert next_reply(ws, "info")["field"]["kind"] == "grid"


@pytest.mark.parametrize(
    "headers,reason",
    [
        ({"origin": "http://evil.example"}, "cross-origin"),
        ({"origin": "null"}, "cross-origin"),
        ({"origin": "http://testserver:8080"}, "cross-origin"),
        ({"host": "evil.example"}, "Host 'evil.example'"),
        ({"host": "rebound.example", "origin": "http://rebound.example"}, "Host"),
    ],
)
def test_foreign_origins_and_hosts_are_refused_even_with_the_token(guarded, headers, reason):
    with pytest.raises(WebSocketDenialResponse) as refused:
        refused_socket(guarded, f"/ws?token={TOKEN}", headers=dict(headers))
    assert refused.value.status_code == 403 and reason in refused.value.text
    answer = guarded.get(f"/api/files?token={TOKEN}", headers=headers)
    assert answer.status_code == 403 and reason in answer.text


def test_the_page_own_origin_is_accepted_and_cross_site_fetches_are_not(guarded):
    with guarded.websocket_connect(f"/ws?token={TOKEN}", headers={"origin": "http://testserver"}) as ws:
        assert next_reply(ws, "info")["type"] == "info"
    answer = guarded.get(f"/api/files?token={TOKEN}", headers={"sec-fetch-site": "cross-site"})
    assert answer.status_code == 403
    assert guarded.get(f"/api/files?token={TOKEN}", headers={"sec-fetch-site": "same-origin"}).status_code == 200


def test_docs_and_the_openapi_schema_are_off(guarded):
    for path in ("/docs", "/redoc", "/openapi.json"):
        assert guarded.get(f"{path}?token={TOKEN}").status_code == 404


def test_the_host_must_name_the_port_served(tmp_path):
    client = make_client(SCENE, tmp_path, port=8000)
    assert client.get("/api/files", headers={"host": "testserver:8000"}).status_code == 200
    assert client.get("/api/files", headers={"host": "testserver:9000"}).status_code == 403


def test_served_hosts_allow_loopback_aliases_only_when_bound_to_loopback():
    assert served_hosts("127.0.0.1") == {"127.0.0.1", "localhost", "::1"}
    assert served_hosts("localhost") == {"127.0.0.1", "localhost", "::1"}
    assert served_hosts("192.0.2.7") == {"192.0.2.7"}
    assert {"127.0.0.1", "localhost"} <= served_hosts("0.0.0.0")


# ---------------------------------------------------------------------------------------- bad messages
BAD_MESSAGES = [
    ({"type": "camera", "camera": {"zoom": "abc"}}, "camera.zoom"),
    ({"type": "camera", "camera": {"zoom": None}}, "camera.zoom"),
    ({"type": "camera", "camera": {"zoom": 0}}, "camera.zoom"),
    ({"type": "camera", "camera": {"target": [1, "x", 3]}}, "camera.target"),
    ({"type": "interaction", "event": {"type": "MouseMove", "x": "abc"}}, "event.x"),
    ({"type": "interaction", "event": {"type": "MouseWheel", "delta": "up"}}, "event.delta"),
    ({"type": "interaction", "event": "LeftButtonPress"}, "event"),
    ({"type": "range", "phase": 5}, "phase 5: the image has 0 phase transfer functions"),
    ({"type": "range", "clip": "all"}, "clip"),
    ({"type": "transfer", "transfer": {"vmin": "low"}, "phase": 3}, "phase 3"),
    ({"type": "transfer", "transfer": {"opacity": [[0, "a"]]}}, "transfer.opacity"),
    ({"type": "render", "render": {"frames": 5000}}, "render.frames: 5000 exceeds 1024"),
    ({"type": "render", "render": {"width": "wide"}}, "render.width"),
    ({"type": "scene", "scene": {"render": {"frames": 5000}}}, "render.frames: 5000 exceeds 1024"),
    ({"type": "scene", "scene": {"data": {"demo": "shells", "options": {"n": 1e6}}}}, "option n"),
    ({"type": "scene", "scene": {"data": {"demo": "shells", "options": {"size": 8}}}}, "option size"),
    ({"type": "scene", "scene": {"data": {"demo": "shells", "options": [1, 2]}}}, "options"),
    ({"type": "open", "path": 7}, "path"),
    ({"type": "open", "path": "a\u0000b"}, "NUL"),
    ({"type": "open", "path": "x" * 5000}, "path"),
    ({"type": "data", "field": ["density"]}, "field"),
    ({"type": "resize", "width": 10.5, "height": 10}, "width"),
]


@pytest.mark.parametrize("message,expected", BAD_MESSAGES, ids=[m[1] for m in BAD_MESSAGES])
def test_each_bad_message_gets_an_error_and_the_socket_keeps_serving(client, message, expected):
    with client.websocket_connect("/ws") as ws:
        next_frame(ws)
        send(ws, message)
        error = next_error(ws)
        assert expected in error and "\n" not in error
        still_serving(ws)


@pytest.mark.parametrize(
    "text,expected",
    [
        ('{"type": "camera", "camera": {"zoom": NaN}}', "NaN is not a JSON number"),
        ('{"type": "camera", "camera": {"azimuth": Infinity}}', "Infinity is not a JSON number"),
        ("[1, 2, 3]", "not an object"),
        ('"session"', "not an object"),
        ("[" * 100000 + "]" * 100000, "nested too deeply"),
        ("{not json", "not JSON"),
    ],
)
def test_malformed_text_gets_an_error(client, text, expected):
    with client.websocket_connect("/ws") as ws:
        next_frame(ws)
        ws.send_text(text)
        assert expected in next_error(ws)
        still_serving(ws)


def test_a_binary_message_gets_an_error(client):
    with client.websocket_connect("/ws") as ws:
        next_frame(ws)
        ws.send_bytes(b"\x00\x01 not text")
        assert "binary message" in next_error(ws)
        still_serving(ws)


@pytest.fixture
def client(tmp_path):
    return make_client(SCENE, tmp_path)


# ---------------------------------------------------------------------------------------- a fair share
def test_clients_beyond_the_cap_are_refused_with_a_reason(tmp_path):
    from starlette.websockets import WebSocketDisconnect

    with make_client(SCENE, tmp_path, max_clients=2) as client:
        with client.websocket_connect("/ws") as a, client.websocket_connect("/ws") as b:
            next_reply(a, "info"), next_reply(b, "info")
            with client.websocket_connect("/ws") as c:
                assert "at most 2 clients" in next_error(c)
                with pytest.raises(WebSocketDisconnect) as closed:
                    c.receive_text()
                assert closed.value.code == 1013
        with client.websocket_connect("/ws") as d:  # the others left: room again
            assert next_reply(d, "info")["type"] == "info"


def _render_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("fieldscope-render")]


def test_a_client_that_leaves_cancels_its_frame_at_once(tmp_path, caplog):
    """A 2048² view takes seconds a frame here; its render thread ends within a round of the client leaving,
    and the log stays quiet."""
    with make_client(SCENE, tmp_path) as client:
        with client.websocket_connect("/ws") as ws:
            next_reply(ws, "info")
            send(ws, {"type": "resize", "width": 2048, "height": 2048})
            deadline = time.monotonic() + 10
            while not _render_threads():
                assert time.monotonic() < deadline
                time.sleep(0.01)
            time.sleep(1.2)  # past the interactive tier: a full-size frame is rendering
        left = time.monotonic()
        while _render_threads():
            assert time.monotonic() - left < 1.5, "the frame went on after its client left"
            time.sleep(0.02)
    assert not [r for r in caplog.records if r.levelname in ("ERROR", "CRITICAL") or r.exc_info]


def full_size_frame(ws) -> dict:
    while (header := next_frame(ws)[0])["tier"] != "progressive":
        pass
    return header


def test_control_messages_are_answered_while_every_other_client_renders(tmp_path):
    """More clients render big frames than the default thread pool has threads; a new client still gets its
    info and its session reply at once, not after the frames queued before it."""
    busy = min(32, (os.cpu_count() or 1) + 4) + 1  # asyncio's default executor, and one more
    big = SCENE.model_copy(update=dict(render=RenderSettings(width=1024, height=1024, frames=64)))
    with make_client(big, tmp_path, max_clients=busy + 1) as client:
        sockets = [client.websocket_connect("/ws").__enter__() for _ in range(busy)]
        try:
            for ws in sockets:
                next_frame(ws)  # every one is rendering now
            time.sleep(0.3)
            with client.websocket_connect("/ws") as ws:
                t0 = time.perf_counter()
                next_reply(ws, "info")
                send(ws, {"type": "session"})
                next_reply(ws, "session")
                waited = time.perf_counter() - t0
            frame_ms = [full_size_frame(ws)["ms"] for ws in sockets]
        finally:
            for ws in sockets:
                ws.__exit__(None, None, None)
    typical = float(np.median(frame_ms)) / 1000
    assert waited < max(0.25 * typical, 0.5), f"waited {waited:.2f} s while frames took {typical:.2f} s"


def test_explore_refuses_a_starting_file_outside_its_data_root(root, capsys):
    from fieldscope.cli import main

    secret = root.parent / "outside" / "secret.npy"
    assert main(["explore", str(secret), "--data-root", str(root), "--no-browser"]) == 2
    err = capsys.readouterr().err
    assert "outside the data root" in err and err.count("\n") == 1


@pytest.mark.parametrize("path", ["\n", "a\rb.npy", "../x\n.npy"])
def test_a_path_with_a_line_break_is_named_on_one_line(tmp_path, path):
    """Found by the protocol fuzzer: a client's path is quoted when it holds a control character."""
    from fieldscope.app.viewer import under_root
    from fieldscope.errors import DataError

    with pytest.raises(DataError) as e:
        under_root(tmp_path.resolve(), path)
    assert "\n" not in str(e.value) and "\r" not in str(e.value) and repr(path) in str(e.value)


# ---------------------------------------------------------------------------------------- movies
def test_movies_are_served_by_their_random_names_only_and_bad_movie_requests_are_one_line(root):
    client = make_client(SCENE, root)
    with client.websocket_connect("/ws") as ws:
        next_frame(ws)
        send(ws, {"type": "movie", "frames": 4})
        assert "no camera path" in next_error(ws)
        send(ws, {"type": "keyframe", "action": "add"})
        assert len(next_reply(ws, "path")["path"]["keyframes"]) == 1
        send(ws, {"type": "movie", "frames": 4, "preview": True})
        assert "at least 2 keyframes" in next_error(ws)
        for bad, words in (
            ({"type": "keyframe", "action": "delete", "index": 5}, "the path has 1 keyframes"),
            ({"type": "keyframe", "action": "rename"}, "action"),
            ({"type": "movie", "frames": 100_000}, "frames"),
            ({"type": "movie", "fps": 0}, "fps"),
        ):
            send(ws, bad)
            error = next_error(ws)
            assert words in error and "\n" not in error
        send(ws, {"type": "camera", "camera": {"azimuth": 90.0}})
        send(ws, {"type": "keyframe", "action": "add"})
        assert len(next_reply(ws, "path")["path"]["keyframes"]) == 2
        send(ws, {"type": "movie", "frames": 3, "fps": 10, "preview": True})
        movie = next_reply(ws, "movie")
        assert movie["frames"] == 3 and movie["width"] <= 160 and movie["url"].startswith("/movies/")
        still_serving(ws)
    got = client.get(movie["url"])
    assert got.status_code == 200 and got.headers["content-type"] == "video/mp4" and got.content[4:8] == b"ftyp"
    assert "attachment" in client.get(movie["url"] + "?download=1").headers["content-disposition"]
    for guess in ("/movies/" + "0" * 32 + ".mp4", "/movies/..%2f..%2fetc%2fpasswd", "/movies/%2e%2e/secret.npy"):
        assert client.get(guess).status_code == 404

"""A real ``fieldscope explore`` process, met as a stranger and as a careless client would meet it: the
``websockets`` client package over a real socket."""

from __future__ import annotations

import asyncio
import json
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

websockets = pytest.importorskip("websockets")

from fieldscope import DataSource, RenderSettings, Scene  # noqa: E402
from fieldscope.app.protocol import unpack_frame  # noqa: E402

from .live import explorer  # noqa: E402


def status(url: str) -> int:
    try:
        return urllib.request.urlopen(url, timeout=10).status
    except urllib.error.HTTPError as e:
        return e.code


async def refused(url: str, **kwargs) -> int:
    """The HTTP status a refused WebSocket handshake gets."""
    with pytest.raises(websockets.InvalidStatus) as e:
        async with websockets.connect(url, proxy=None, **kwargs):
            pass
    return e.value.response.status_code


async def next_error(ws) -> str:
    while True:
        message = await ws.recv()
        if isinstance(message, str) and (reply := json.loads(message))["type"] == "error":
            return reply["message"]


@pytest.fixture
def root(tmp_path):
    """A data root with a session and a grid file, beside a secret outside it (and a symlink to it)."""
    root = tmp_path / "root"
    root.mkdir()
    np.save(root / "cube.npy", np.arange(4 * 5 * 6, dtype=np.float32).reshape(4, 5, 6))
    np.save(tmp_path / "secret.npy", np.ones((3, 3, 3), dtype=np.float32))
    (root / "link.npy").symlink_to(tmp_path / "secret.npy")
    Scene(data=DataSource(demo="shells", options={"n": 24}), render=RenderSettings(width=48, height=48)).save(
        root / "demo.json"
    )
    return root


def test_a_live_explorer_refuses_strangers_and_answers_bad_messages_while_serving_others(root):
    secret = root.parent / "secret.npy"
    with explorer(["--session", str(root / "demo.json"), "--data-root", str(root)]) as server:
        base, token, port = f"http://127.0.0.1:{server.port}", server.token, server.port
        assert token and len(token) >= 24
        assert status(f"{base}/") == 403 and status(f"{base}/api/files") == 403
        assert status(f"{base}/docs?token={token}") == 404 and status(f"{base}/openapi.json?token={token}") == 404
        files = json.loads(urllib.request.urlopen(f"{base}/api/files?token={token}", timeout=10).read())
        assert files == ["cube.npy", "link.npy"]

        async def scenario():
            ws_url = server.ws_url
            assert await refused(f"ws://127.0.0.1:{port}/ws") == 403  # no token
            assert await refused(f"ws://127.0.0.1:{port}/ws?token=not-{token}") == 403
            assert await refused(ws_url, origin="http://evil.example") == 403  # cross-site WebSocket hijacking
            # DNS rebinding: a foreign name that resolves to this machine.
            rebound = f"ws://rebound.example:{port}/ws?token={token}"
            assert await refused(rebound, host="127.0.0.1", port=port, origin=f"http://rebound.example:{port}") == 403

            page = f"http://127.0.0.1:{port}"
            async with (
                websockets.connect(ws_url, origin=page, proxy=None, max_size=None) as other,
                websockets.connect(ws_url, origin=page, proxy=None, max_size=None) as ws,
            ):
                # The other client refines a 1024-frame image: frames keep coming while the bad messages go in.
                await other.send(json.dumps({"type": "render", "render": {"frames": 1024}}))
                frames = []

                async def watch():
                    while True:
                        if isinstance(message := await other.recv(), bytes):
                            frames.append(unpack_frame(message)[0])

                watcher = asyncio.create_task(watch())
                bad = [
                    ({"type": "open", "path": "../secret.npy"}, "outside the data root"),
                    ({"type": "open", "path": str(secret)}, "outside the data root"),
                    ({"type": "open", "path": "link.npy"}, "outside the data root"),
                    ({"type": "scene", "scene": {"data": {"path": "../secret.npy"}}}, "outside the data root"),
                    ({"type": "scene", "scene": {"data": {"path": str(secret)}}}, "outside the data root"),
                    ({"type": "camera", "camera": {"zoom": "abc"}}, "camera.zoom"),
                    ({"type": "camera", "camera": {"zoom": None}}, "camera.zoom"),
                    ({"type": "interaction", "event": {"type": "MouseMove", "x": "abc"}}, "event.x"),
                    ({"type": "range", "phase": 5}, "phase 5"),
                    ({"type": "scene", "scene": {"data": {"demo": "shells", "options": {"n": 1e6}}}}, "option n"),
                    ({"type": "render", "render": {"frames": 5000}}, "exceeds 1024"),
                    (b"\x00binary", "binary message"),
                ]
                for message, expected in bad:
                    seen = len(frames)
                    await ws.send(message if isinstance(message, bytes) else json.dumps(message))
                    error = await asyncio.wait_for(next_error(ws), 30)
                    assert expected in error and str(root) not in error, error
                    deadline = time.monotonic() + 30
                    while len(frames) == seen:  # the other client is still being served
                        assert time.monotonic() < deadline, "the other client got no frame"
                        await asyncio.sleep(0.02)
                await ws.send(json.dumps({"type": "open", "path": "cube.npy"}))  # the socket still works
                while not isinstance(message := await ws.recv(), bytes) or unpack_frame(message)[0]["version"] < 1:
                    pass
                watcher.cancel()
            assert all(h["width"] == 48 for h in frames) and len({h["version"] for h in frames}) >= 1
            # A client that leaves in the middle of a frame, abruptly.
            async with websockets.connect(ws_url, proxy=None, max_size=None) as gone:
                await gone.send(json.dumps({"type": "resize", "width": 1024, "height": 1024}))
                await gone.recv()
                await asyncio.sleep(0.5)
                gone.transport.abort()

        asyncio.run(asyncio.wait_for(scenario(), 240))
        time.sleep(1.0)  # whatever the server would log about the clients that left
        log = server.log()
        assert "Traceback" not in log and "ERROR" not in log, log


def test_a_live_explorer_serves_the_folder_of_its_session_file(root):
    """`fieldscope explore --session S` (no --data-root): the page lists the files beside the session's data
    and may load its own session back."""
    Scene(data=DataSource(path="cube.npy"), render=RenderSettings(width=32, height=32)).save(root / "cube.json")
    with explorer(["--session", str(root / "cube.json")]) as server:
        files = json.loads(
            urllib.request.urlopen(f"http://127.0.0.1:{server.port}/api/files?token={server.token}").read()
        )
        assert "cube.npy" in files

        async def reload_own_session():
            async with websockets.connect(server.ws_url, proxy=None, max_size=None) as ws:
                info = json.loads(await ws.recv())
                assert info["scene"]["data"]["path"] == "cube.npy"
                await ws.send(json.dumps({"type": "scene", "scene": info["scene"]}))
                while True:
                    message = await ws.recv()
                    if isinstance(message, bytes):  # a frame of the first view, sent while it loads
                        continue
                    reply = json.loads(message)
                    if reply["type"] == "info":
                        return reply
                    assert reply["type"] == "status", reply

        assert asyncio.run(asyncio.wait_for(reload_own_session(), 120))["field"]["dims"] == [4, 5, 6]


def test_no_token_serves_without_one_but_still_refuses_other_pages(root):
    with explorer(["--session", str(root / "demo.json"), "--data-root", str(root), "--no-token"]) as server:
        assert server.token is None and server.url == f"http://127.0.0.1:{server.port}/"
        assert status(server.url) == 200

        async def connect():
            async with websockets.connect(server.ws_url, proxy=None, max_size=None) as ws:
                assert json.loads(await ws.recv())["type"] == "info"
            return await refused(server.ws_url, origin="http://evil.example")

        assert asyncio.run(asyncio.wait_for(connect(), 60)) == 403

"""The explorer page in a real Chromium (Debian's, driven by playwright) against a real uvicorn server.

Skipped where Chromium or playwright is absent, except under ``FIELDSCOPE_REQUIRE_BROWSER=1`` (CI), where
that is a failure. Screenshots of the page are kept under ``build/test-artifacts/``.
"""

from __future__ import annotations

import base64
import io
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fieldscope import DataSource, Scene
from fieldscope.render.film import SCENE_KEY

CHROMIUM = Path("/usr/bin/chromium")
ARTIFACTS = Path(__file__).resolve().parents[2] / "build" / "test-artifacts"
REQUIRE = os.environ.get("FIELDSCOPE_REQUIRE_BROWSER") == "1"


def _need(condition: bool, message: str) -> None:
    if not condition:
        pytest.fail(message) if REQUIRE else pytest.skip(message)


try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - the skip below says why
    sync_playwright = None


#: The token the test servers ask for, as ``fieldscope explore`` prints it with its address.
TOKEN = "browser-test-token"


def live_server(scene: Scene, root: Path):
    """A live explorer on a free loopback port that needs :data:`TOKEN`: ``(url with the token, server,
    thread)``."""
    import uvicorn

    from fieldscope.app.server import create_app

    app = create_app(scene, root, device="cpu", token=TOKEN)
    srv = uvicorn.Server(uvicorn.Config(app, port=0, log_level="warning"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not srv.started and time.monotonic() < deadline:
        time.sleep(0.05)
    return f"http://127.0.0.1:{srv.servers[0].sockets[0].getsockname()[1]}/?token={TOKEN}", srv, thread


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """The explorer serving a small grid demo."""
    scene = Scene(data=DataSource(demo="shells", options={"n": 48}))
    url, srv, thread = live_server(scene, tmp_path_factory.mktemp("root"))
    yield url
    srv.should_exit = True
    thread.join(10)


@pytest.fixture(scope="module")
def browser():
    _need(sync_playwright is not None, "the playwright package is not installed")
    _need(CHROMIUM.exists(), f"{CHROMIUM} is missing (apt-get install chromium)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=["--headless", "--no-sandbox"])
        yield b
        b.close()


@pytest.fixture
def page(browser, server, request):
    context = browser.new_context(viewport={"width": 1000, "height": 720}, accept_downloads=True)
    pg = context.new_page()
    pg.goto(server)
    pg.select_option("#size", "256")  # small frames keep the tests quick
    yield pg
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    pg.screenshot(path=ARTIFACTS / f"{request.node.name}.png")
    context.close()


def wait_for(page, condition: str, timeout: float = 60.0):
    """Poll the JavaScript expression ``condition`` until it is truthy; its value."""
    deadline = time.monotonic() + timeout
    while not (value := page.evaluate(f"() => {{ try {{ return {condition}; }} catch (e) {{ return null; }} }}")):
        if time.monotonic() > deadline:
            raise AssertionError(f"page never reached: {condition}")
        time.sleep(0.1)
    return value


def converged(page, after: int = 0) -> dict:
    """Wait for a converged frame newer than frame ``after`` at the page's current size; its header."""
    return wait_for(
        page,
        f"(h => h && h.converged && h.id > {after} && h.width === document.getElementById('view').width"
        " && h.height === document.getElementById('view').height && h)(window.fieldscope.header)",
    )


def pixels(page) -> np.ndarray:
    url = page.evaluate("document.getElementById('view').toDataURL('image/png')")
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(url.split(",")[1]))).convert("RGB")).astype(int)


def test_page_loads_and_shows_a_converged_frame(page):
    header = converged(page)
    assert (header["width"], header["height"]) == (256, 256) and header["frames"] == header["target"] == 16
    image = pixels(page)
    assert image.shape == (256, 256, 3) and image.max() > 100 and image.mean() > 5
    assert "converged" in page.inner_text("#status") and "grid_march on cpu" in page.inner_text("#status")
    assert page.input_value("#field") == "density" and page.input_value("#mode") == "dvr"


def test_dragging_a_tf_control_point_changes_the_image(page):
    header = converged(page)
    before = pixels(page)
    box = page.locator("#tf").bounding_box()
    # The default opacity ramp ends at (1, 1): the top-right handle (8 px padding inside a 300x150 canvas).
    x, y = box["x"] + box["width"] - 8, box["y"] + 8
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x, y + 60, steps=6)
    page.mouse.up()
    opacity = page.evaluate("window.fieldscope.scene.transfer.opacity")
    assert opacity[-1][1] < 0.7  # the edit reached the page's scene...
    converged(page, header["id"])
    after = pixels(page)
    assert np.abs(after - before).max() > 40 and np.abs(after - before).mean() > 0.5  # ...and the server's image


def test_orbit_by_mouse_drag_changes_the_camera(page):
    header = converged(page)
    box = page.locator("#view").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx - 64, cy + 32, steps=8)  # a quarter of the view left, an eighth down
    page.mouse.up()
    moved = converged(page, header["id"])
    assert moved["camera"]["azimuth"] == pytest.approx(45.0, abs=1.0)
    assert moved["camera"]["elevation"] == pytest.approx(22.5, abs=1.0)
    assert float(page.input_value("#cam-azimuth")) == pytest.approx(moved["camera"]["azimuth"], abs=0.01)


def test_renderer_options_are_controls_generated_from_the_registry(page):
    """The grid renderer's one option (empty-space skipping) is a control; changing it names the renderer and
    its option in the session, and the image stays the same (skipping never changes it)."""
    header = converged(page)
    before = pixels(page)
    assert page.input_value("#renderer") == "auto"
    assert page.input_value("#renderer-option-skip_empty") == "on"  # auto: the drawing renderer's defaults
    page.select_option("#renderer-option-skip_empty", "off")
    wait_for(page, "window.fieldscope.scene.render.renderer.skip_empty === false")
    after = converged(page, header["id"])
    assert page.input_value("#renderer") == "grid_march"
    assert page.evaluate("window.fieldscope.scene.render.renderer") == {"name": "grid_march", "skip_empty": False}
    assert np.abs(pixels(page) - before).max() <= 1 and after["renderer"] == "grid_march"


def test_saved_session_reloads_to_the_same_image(page, tmp_path):
    converged(page)  # the page has its scene: an edit made before would be overwritten when it arrives
    page.fill("#cam-azimuth", "30")
    page.dispatch_event("#cam-azimuth", "change")
    page.select_option("#colormap", "viridis")
    header = converged(page)
    while header["camera"]["azimuth"] != 30.0:  # the colormap change may come with a newer frame
        header = converged(page, header["id"])
    before = pixels(page)
    with page.expect_download() as download:
        page.click("#save-session")
    saved = tmp_path / "session.json"
    download.value.save_as(saved)
    scene = Scene.from_json(saved.read_text())  # the schema of `fieldscope render --session`
    assert scene.camera.azimuth == 30.0 and scene.transfer.colormap == "viridis"

    page.reload()
    page.select_option("#size", "512")  # another size first: the session must bring back its own
    converged(page)
    page.set_input_files("#load-session", saved)
    wait_for(page, "document.getElementById('view').width === 256")
    header = converged(page, page.evaluate("window.fieldscope.header.id"))
    assert header["camera"]["azimuth"] == 30.0
    np.testing.assert_array_equal(pixels(page), before)


def test_screenshot_downloads_the_png_with_the_session(page, tmp_path):
    converged(page)
    with page.expect_download() as download:
        page.click("#screenshot")
    path = tmp_path / "shot.png"
    download.value.save_as(path)
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size == (256, 256)
        assert '"demo":"shells"' in im.text[SCENE_KEY].replace(" ", "")
        assert np.asarray(im.convert("RGB")).max() > 100


def test_a_shared_link_opens_the_same_view(page, browser):
    converged(page)  # the page has its scene: an edit made before would be overwritten when it arrives
    page.fill("#cam-elevation", "40")
    page.dispatch_event("#cam-elevation", "change")
    header = converged(page)
    while header["camera"]["elevation"] != 40.0:
        header = converged(page, header["id"])
    before = pixels(page)
    page.click("#share")
    wait_for(page, "location.hash.startsWith('#session=')")
    url = page.url
    assert f"?token={TOKEN}#session=" in url  # the link carries the token: it opens for whoever may use the server
    other = browser.new_context(viewport={"width": 1000, "height": 720}).new_page()
    other.goto(url)
    wait_for(other, "window.fieldscope?.header?.camera.elevation === 40")
    converged(other, other.evaluate("window.fieldscope.header.id") - 1)
    np.testing.assert_array_equal(pixels(other), before)
    other.context.close()


def test_multiphase_particles_edit_each_phase_transfer_function(browser, tmp_path):
    url, srv, thread = live_server(Scene(data=DataSource(demo="bubble", options={"n": 4000})), tmp_path)
    page = browser.new_context(viewport={"width": 1000, "height": 720}).new_page()
    try:
        page.goto(url)
        page.select_option("#size", "256")
        header = converged(page)
        assert header["renderer"] == "stochastic" and header["frames"] == header["target"] == 2  # preview, exact
        assert page.input_value("#tf-target") == "0" and page.is_visible("#tf-target")
        assert not page.is_visible("#part")  # a demo has no particle types to choose
        before = pixels(page)
        page.select_option("#tf-target", "1")
        page.select_option("#colormap", "gray")
        wait_for(page, "window.fieldscope.scene.phases[1].colormap === 'gray'")
        header = converged(page, header["id"])
        after = pixels(page)
        assert np.abs(after - before).max() > 40
        assert page.evaluate("window.fieldscope.scene.phases[0].colormap") != "gray"  # phase 0 untouched
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=ARTIFACTS / "multiphase_bubble.png")
    finally:
        page.context.close()
        srv.should_exit = True
        thread.join(10)


def test_a_page_without_the_token_is_refused_and_the_token_reaches_every_request(browser, server):
    context = browser.new_context()
    try:
        stranger = context.new_page()
        bare = server.split("?")[0]
        assert stranger.goto(bare).status == 403
        assert "token" in stranger.inner_text("body")
        page = context.new_page()
        requests, sockets = [], []
        page.on("request", lambda r: requests.append(r.url))
        page.on("websocket", lambda ws: sockets.append(ws.url))
        page.goto(server)
        wait_for(page, "window.fieldscope.header")
        api = [u for u in requests if "/api/" in u]
        assert api and all(f"token={TOKEN}" in u for u in api), requests
        assert sockets and all(u.endswith(f"/ws?token={TOKEN}") for u in sockets), sockets
        assert stranger.goto(bare).status == 200  # the cookie the page set with the token now opens it
    finally:
        context.close()


@pytest.mark.parametrize("codec", ["sz3", "neural"])
def test_a_compressed_field_opens_and_shows_its_codec_and_ratio(browser, tmp_path, codec):
    """SZ3 decoded on load, and a neural field drawn from its network."""
    from fieldscope import datasets
    from fieldscope.neural.compress import compress

    path = tmp_path / "shells.h5"
    quick = {"steps": 60, "batch": 2048} if codec == "neural" else {}
    header = compress(datasets.load_demo("shells", n=32), path, codec, ratio=20.0, device="cpu", **quick)
    url, srv, thread = live_server(Scene(data=DataSource(path=str(path))), tmp_path)
    page = browser.new_context(viewport={"width": 1000, "height": 720}).new_page()
    try:
        page.goto(url)
        converged(page)
        source = page.text_content("#source")
        assert f"{codec}, ratio {header['ratio_float32']:.1f}" in source, source
        assert pixels(page).max() > 40  # drawn
    finally:
        page.context.close()
        srv.should_exit = True
        thread.join(10)


def test_keyframes_preview_and_a_movie_download(page, tmp_path):
    """Add two keyframes (the view orbited between them), preview the path, and download the movie: an MP4
    of the frames asked for at the view's size; the keyframes are in the session."""
    import imageio.v2 as imageio

    converged(page)
    assert page.is_disabled("#preview-movie")  # fewer than two keyframes: no path to draw
    page.click("#add-keyframe")
    wait_for(page, "document.querySelectorAll('#keyframes li').length === 1")
    page.fill("#cam-azimuth", "60")
    page.press("#cam-azimuth", "Enter")
    page.click("#add-keyframe")
    wait_for(page, "document.querySelectorAll('#keyframes li').length === 2")
    page.fill("#movie-frames", "6")
    page.fill("#movie-fps", "12")
    page.click("#preview-movie")
    src = wait_for(page, "document.getElementById('movie-preview').src", timeout=120)
    assert "/movies/" in src and not page.is_hidden("#movie-preview")
    with page.expect_download(timeout=120_000) as download:
        page.click("#render-movie")
    path = tmp_path / "movie.mp4"
    download.value.save_as(path)
    reader = imageio.get_reader(path, format="FFMPEG")
    frames = [f for f in reader]
    assert len(frames) == 6 and frames[0].shape[:2] == (256, 256)
    assert reader.get_meta_data()["fps"] == 12
    reader.close()
    assert not np.array_equal(frames[0], frames[-1])  # the camera moved between the keyframes
    keys = page.evaluate("window.fieldscope.scene.path.keyframes")
    assert len(keys) == 2

"""Serve the explorer on a file or a demo, open it in Chromium, and save a screenshot of the page.

    python examples/explorer_screenshot.py ../shared/data/sph/swift_MW_galaxy.hdf5 --part dm -o explorer.png
    python examples/explorer_screenshot.py --demo bubble -o bubble.png

This is how the README's explorer screenshot is made. It drives Debian's Chromium (``/usr/bin/chromium``)
through playwright, as the browser tests do: the page connects, the view converges, and the page is
captured with its transfer-function editor, histogram and status bar.
"""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"


def start_server(scene, root: Path, device: str = "auto"):
    """A live explorer on a free loopback port: ``(url, server)``; set ``server.should_exit`` to stop it."""
    import uvicorn

    from fieldscope.app.server import create_app

    server = uvicorn.Server(uvicorn.Config(create_app(scene, root, device), port=0, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    return f"http://127.0.0.1:{server.servers[0].sockets[0].getsockname()[1]}/", server


def main(argv=None) -> Path:
    from playwright.sync_api import sync_playwright

    from fieldscope import DataSource, Scene

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("file", nargs="?", help="data file (default: --demo)")
    p.add_argument("--demo", default="bubble", help="built-in demo when no file is given (default bubble)")
    p.add_argument("--part", help="particle type")
    p.add_argument("--field", help="field to draw")
    p.add_argument("--size", default="512", help="view size: 256, 512, 768, 1024 or fit (default 512)")
    p.add_argument("--colormap", help="colormap to pick in the page")
    p.add_argument("--bump", type=float, metavar="S", help="add a Gaussian opacity bump at s")
    p.add_argument("--viewport", default="1280x760", help="browser window WxH (default 1280x760)")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds to wait for convergence")
    p.add_argument("--device", default="auto", help="auto (default: cuda:0 if present), cpu or cuda:N")
    p.add_argument("-o", "--output", default="explorer.png")
    a = p.parse_args(argv)

    if a.file:
        path = Path(a.file).resolve()
        scene, root = Scene(data=DataSource(path=str(path), part=a.part, field=a.field)), path.parent
    else:
        scene, root = Scene(data=DataSource(demo=a.demo, part=a.part, field=a.field)), Path.cwd()
    url, server = start_server(scene, root, a.device)
    width, height = (int(v) for v in a.viewport.split("x"))
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--headless", "--no-sandbox"])
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(url)
            page.wait_for_function("window.fieldscope && window.fieldscope.info !== null", polling=100)
            page.select_option("#size", a.size)
            if a.colormap:
                page.select_option("#colormap", a.colormap)
            if a.bump is not None:
                page.click("#add-gaussian")
                page.wait_for_selector("#gaussians input")
                page.evaluate(f"document.querySelector('#gaussians input').value = {a.bump}")
                page.dispatch_event("#gaussians input", "change")
            time.sleep(0.5)  # the last edit has reached the server: a converged frame after this one shows it
            before = page.evaluate("window.fieldscope.header") or {"id": 0, "converged": False}
            after = before["id"] if before["converged"] else 0
            deadline = time.monotonic() + a.timeout
            ready = (
                f"(h => h && h.converged && h.id > {after} && h.width === document.getElementById('view').width)"
                "(window.fieldscope.header)"
            )
            while not page.evaluate(ready):
                if time.monotonic() > deadline:
                    raise TimeoutError(f"the view did not converge in {a.timeout:.0f} s")
                time.sleep(0.2)
            out = Path(a.output)
            page.screenshot(path=out)
            browser.close()
    finally:
        server.should_exit = True
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    main()

"""The explorer's server: FastAPI + uvicorn, the page, and one WebSocket per client.

Each client gets a :class:`~fieldscope.app.viewer.Viewer`. Its socket carries JSON control messages in
(:mod:`fieldscope.app.protocol`) and binary frames out. Messages are applied as they arrive, so the
newest request wins; the render loop runs in a worker thread, always starting from the newest view. A
full-size frame is sent only if no change came while it was rendered (stale frames are dropped, and a
change cancels the frame in progress); a small interactive frame is sent as soon as it is done, so a drag
shows motion. The loop idles once the image has converged. A bad message is
answered with an ``error`` message and the socket keeps serving.
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

from fastapi import FastAPI, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, Response
from fastapi.staticfiles import StaticFiles

from ..errors import FieldscopeError
from ..scene import Scene
from . import protocol
from .viewer import Viewer

STATIC = Path(__file__).resolve().parent / "static"


def create_app(scene: Scene, data_root: Path | str, device: str = "auto"):
    """The FastAPI application serving ``scene`` (the starting view of every client)."""
    app = FastAPI(title="fieldscope explorer")
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/")
    def index():
        return FileResponse(STATIC / "index.html")

    @app.get("/api/scene")
    def initial_scene():
        return Response(scene.to_json(), media_type="application/json")

    @app.get("/api/files")
    def files():
        return data_files(Path(data_root))

    @app.websocket("/ws")
    async def socket(ws: WebSocket):
        await ws.accept()
        try:
            viewer = await asyncio.to_thread(Viewer, scene, data_root, device)
        except FieldscopeError as e:
            await ws.send_text(json.dumps({"type": "error", "message": str(e)}))
            await ws.close()
            return
        await ws.send_text(json.dumps(await asyncio.to_thread(viewer.info, "connect")))
        wake = asyncio.Event()
        wake.set()

        async def receive():
            while True:
                text = await ws.receive_text()
                try:
                    message = protocol.parse(text)
                    if message.type in protocol.LOADING:
                        await ws.send_text(json.dumps({"type": "status", "message": f"loading ({message.type})"}))
                    reply = await asyncio.to_thread(apply, viewer, message)
                except FieldscopeError as e:
                    await ws.send_text(json.dumps({"type": "error", "message": str(e)}))
                    continue
                if reply is not None:
                    await ws.send_bytes(reply) if isinstance(reply, bytes) else await ws.send_text(reply)
                wake.set()

        async def frames():
            while True:
                await wake.wait()
                try:
                    frame = await asyncio.to_thread(viewer.next_frame)
                except FieldscopeError as e:
                    await ws.send_text(json.dumps({"type": "error", "message": str(e)}))
                    wake.clear()
                    continue
                if frame is None:
                    wake.clear()  # converged: wait for the next change
                    continue
                header, image = frame
                # A full-size frame of an old view is dropped; an interactive one is sent even if the pointer
                # has moved on since (the next one starts from the newest view), so a drag shows motion.
                if image and (header["version"] == viewer.version or header["tier"] == "interactive"):
                    await ws.send_bytes(protocol.pack_frame(header, image))
                if viewer.interacting():
                    await asyncio.sleep(0.01)  # let a pending message in before the next interactive frame

        tasks = [asyncio.create_task(receive()), asyncio.create_task(frames())]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_EXCEPTION)
            for t in done:
                if t.exception() is not None and not isinstance(t.exception(), WebSocketDisconnect):
                    raise t.exception()
        except WebSocketDisconnect:
            pass
        finally:
            for t in tasks:
                t.cancel()

    return app


def apply(viewer: Viewer, message) -> str | bytes | None:
    """Apply one parsed control message; the reply to send back, if any (an ``info`` reply names the
    message type that caused it as ``cause``)."""
    kind = message.type
    if kind == "camera":
        viewer.update_camera(message.camera)
    elif kind == "transfer":
        viewer.update_transfer(message.transfer, message.phase)
        if {"vmin", "vmax", "scale"} & set(message.transfer):  # a new axis: the histogram follows
            return json.dumps(viewer.info(kind))
    elif kind == "render":
        viewer.update_render(message.render)
        return json.dumps(viewer.info(kind))
    elif kind == "resize":
        viewer.process_resize_event(message.width, message.height)
    elif kind == "interaction":
        viewer.process_interaction_event(message.event)
    elif kind == "scene":
        viewer.set_scene(Scene.from_json(json.dumps(message.scene), origin="scene message"))
        return json.dumps(viewer.info(kind))
    elif kind == "open":
        viewer.open(message.path, message.field, message.part)
        return json.dumps(viewer.info(kind))
    elif kind == "data":
        viewer.select(message.field, message.part)
        return json.dumps(viewer.info(kind))
    elif kind == "range":
        viewer.rescale(message.to, message.clip, message.phase)
        return json.dumps(viewer.info(kind))
    elif kind == "session":
        return json.dumps(viewer.session())
    return None


#: File names the page offers to open (formats fieldscope reads).
DATA_SUFFIXES = (".hdf5", ".h5", ".npy", ".raw", ".nhdr", ".nrrd", ".nii", ".vti", ".bin", ".dat", ".tipsy", ".std")


def data_files(root: Path, limit: int = 500) -> list[str]:
    """Data files under ``root`` (paths relative to it, at most ``limit``, hidden directories skipped)."""
    out = []
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if any(part.startswith(".") for part in rel.parts) or not path.is_file():
            continue
        if path.suffix.lower() in DATA_SUFFIXES or path.name.lower().endswith(".nii.gz"):
            out.append(rel.as_posix())
            if len(out) >= limit:
                break
    return out


def serve(scene: Scene, data_root: Path | str, host: str = "127.0.0.1", port: int = 8000, device: str = "auto"):
    """Run the explorer until interrupted (binds ``host``: loopback only unless told otherwise)."""
    import uvicorn

    uvicorn.run(create_app(scene, data_root, device), host=host, port=port, log_level="warning")


def explore(
    path: str | Path | None = None,
    *,
    demo: str | None = None,
    field: str | None = None,
    part: str | None = None,
    session: str | Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8000,
    data_root: str | Path | None = None,
    device: str = "auto",
    open_browser: bool = True,
) -> None:
    """Serve the explorer for a file, a demo or a saved session until interrupted.

    Parameters
    ----------
    path
        Data file to start with (``file.h5:dataset`` picks a dataset).
    demo
        Built-in demo instead of a file (``shells`` when neither is given).
    field, part
        Field and particle type to draw.
    session
        A saved scene (``.json`` or a fieldscope PNG) to start from.
    host, port
        Address to bind: ``127.0.0.1`` (this machine only) unless told otherwise.
    data_root
        Directory the page may open files under (default: the file's directory, else the working one).
    device
        ``auto``, ``cpu`` or ``cuda:N``.
    open_browser
        Open the page in the default browser once the server is up.
    """
    from ..errors import InvalidParameterError
    from ..io import split_dataset_path
    from ..render.renderer import load_field
    from ..scene import DataSource

    if path is not None and demo is not None:
        raise InvalidParameterError("give a file or a demo, not both")
    scene = Scene.load(session) if session is not None else Scene()
    if path is not None:
        file, dataset = split_dataset_path(path)
        if not file.exists():
            raise InvalidParameterError(f"{file}: no such file")
        file = file.expanduser().resolve()
        scene = scene.model_copy(
            update=dict(data=DataSource(path=str(file) + (f":{dataset}" if dataset else ""), field=field, part=part))
        )
        root = Path(data_root or file.parent)
    else:
        if demo is not None or session is None:
            scene = scene.model_copy(update=dict(data=DataSource(demo=demo or "shells", field=field, part=part)))
        root = Path(data_root or Path.cwd())
    if not root.is_dir():
        raise InvalidParameterError(f"data root {root}: not a directory")
    load_field(scene.data)  # a bad file fails here, with its one-line message, before the server starts
    # One small frame builds what every view reuses (kernel modules, particle cell tables), so the first
    # frame a page asks for comes quickly.
    warm = Viewer(
        scene.model_copy(update=dict(render=scene.render.model_copy(update=dict(width=64, height=64)))), root, device
    )
    warm.next_frame()
    url = f"http://{host}:{port}/"
    print(f"fieldscope explorer: {url}  (data root {root.resolve()}; Ctrl-C stops)", flush=True)
    if open_browser:
        import threading
        import webbrowser

        threading.Timer(1.0, webbrowser.open, args=(url,)).start()
    serve(scene, root, host=host, port=port, device=device)

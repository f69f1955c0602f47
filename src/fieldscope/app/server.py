"""The explorer's server: FastAPI + uvicorn, the page, and one WebSocket per client.

Each client gets a :class:`~fieldscope.app.viewer.Viewer`. Its socket carries JSON control messages in
(:mod:`fieldscope.app.protocol`) and binary frames out. Messages are applied as they arrive, so the
newest request wins; the render loop runs in the client's own render thread, always starting from the
newest view, while its messages are applied on another thread of its own, so a session request or a
transfer-function edit is answered while a frame renders (and no client's frames wait for another's). A
full-size frame is sent only if no change came while it was rendered (stale frames are dropped, and a
change cancels the frame in progress); a small interactive frame is sent as soon as it is done, so a drag
shows motion. The loop idles once the image has converged. A bad message is answered with an ``error``
message and the socket keeps serving; a client that leaves cancels its frame.

Who may connect (:class:`Access`):

* **Host**: the ``Host`` header must name the address served (``serve`` allows the bound host, and
  ``127.0.0.1``, ``localhost`` and ``::1`` when bound to loopback), so a DNS-rebound name is refused.
* **Origin**: a request that carries an ``Origin`` (every browser WebSocket does) must come from the
  page's own origin, ``http://`` (or ``https://``) + the ``Host`` it asked; ``Sec-Fetch-Site:
  cross-site`` or ``same-site`` is refused on ``/api`` and ``/ws``. A request without ``Origin`` comes
  from no web page (a script, a benchmark) and is let through to the token check.
* **Token**: unless it is off (``--no-token``), every request but the page's static files needs the token
  printed with the address: the ``token`` query parameter, or the cookie the page sets when it is
  loaded with the token.

The ``/docs``, ``/redoc`` and ``/openapi.json`` routes are off; at most ``max_clients`` sockets are served
at once (one more is told so and closed).
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import logging
import os
import secrets
import socket as sockets
import tempfile
from collections.abc import Collection
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, PlainTextResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.datastructures import Headers
from starlette.requests import cookie_parser

from .. import progress
from ..errors import FieldscopeError, InvalidParameterError
from ..scene import Scene
from . import protocol
from .viewer import Viewer, public, rooted

STATIC = Path(__file__).resolve().parent / "static"
LOG = logging.getLogger("fieldscope.explorer")
#: Sockets served at once unless told otherwise.
MAX_CLIENTS = 16
#: Host names of this machine's loopback interface.
LOOPBACK = ("127.0.0.1", "localhost", "::1")


class Access:
    """Who may use the explorer: the ``Host`` names served, the page's own ``Origin``, and the token.

    Parameters
    ----------
    token
        The secret every request (but the static files) must carry; ``None``: none needed.
    hosts
        Host names (or addresses) the ``Host`` header may name; ``None``: any (for an app behind a proxy
        that checks it).
    port
        The port the ``Host`` header must name (``None``: any, as for a server on an ephemeral port).
    """

    def __init__(self, token: str | None = None, hosts: Collection[str] | None = LOOPBACK, port: int | None = None):
        self.token = token
        self.hosts = None if hosts is None else {h.lower().strip("[]") for h in hosts}
        self.port = port

    def refusal(self, scope) -> str | None:
        """Why the HTTP or WebSocket request ``scope`` is refused, or ``None`` when it may go on."""
        headers = Headers(scope=scope)
        host = headers.get("host", "")
        name, port = _host_port(host)
        if self.hosts is not None and (name not in self.hosts or (self.port is not None and port != self.port)):
            return f"Host '{host[:100]}' is not an address this explorer serves"
        path = scope.get("path", "")
        if path.startswith("/static/"):
            return None  # the page's own code, the same for everyone
        origin = headers.get("origin")
        if origin is not None and _origin_host_port(origin) != (name, port):
            return f"cross-origin request refused (Origin '{origin[:100]}' is not this page's)"
        if path != "/" and headers.get("sec-fetch-site") in ("cross-site", "same-site"):
            return "cross-site request refused"
        if self.token is not None and not self.has_token(scope, headers):
            return "missing or wrong token: open the address fieldscope explore printed, with its ?token=..."
        return None

    def has_token(self, scope, headers: Headers) -> bool:
        query = parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token", [])
        cookie = cookie_parser(headers.get("cookie", "")).get(self.cookie_name(headers))
        offered = [*query, cookie] if cookie else query
        return any(secrets.compare_digest(t.encode(), self.token.encode()) for t in offered)

    def cookie_name(self, headers: Headers) -> str:
        """The token cookie's name: one per port, since cookies do not tell ports apart."""
        return f"fieldscope-token-{_host_port(headers.get('host', ''))[1] or 80}"


def _host_port(host: str) -> tuple[str, int | None]:
    """Name and port of a ``Host`` header (``[::1]:8000`` → ``('::1', 8000)``); port ``None`` if absent."""
    parts = urlsplit(f"//{host}")
    try:
        port = parts.port
    except ValueError:
        return "", None
    return (parts.hostname or ""), port


def _origin_host_port(origin: str) -> tuple[str, int | None] | None:
    parts = urlsplit(origin)
    if parts.scheme not in ("http", "https"):
        return None  # "null" (a sandboxed frame, a file: page) is no page of ours
    return _host_port(parts.netloc)


class _Guard:
    """ASGI middleware: a request :class:`Access` refuses gets 403 and one line saying why."""

    def __init__(self, app, access: Access):
        self.app, self.access = app, access

    async def __call__(self, scope, receive, send):
        problem = self.access.refusal(scope) if scope["type"] in ("http", "websocket") else None
        if problem is None:
            return await self.app(scope, receive, send)
        LOG.warning("explorer: refused %s %s: %s", scope["type"], scope.get("path", ""), problem)
        response = PlainTextResponse(problem + "\n", status_code=403)
        if scope["type"] == "websocket" and "websocket.http.response" not in scope.get("extensions", {}):
            await send({"type": "websocket.close", "code": 1008, "reason": problem[:120]})
            return
        await response(scope, receive, send)


class MovieStore:
    """The movies this server rendered for its clients, in a folder of its own, under names it chose (a
    client names one only by its 128-bit random name: no path of theirs is ever joined); the oldest beyond
    :data:`KEPT_MOVIES` are deleted."""

    def __init__(self):
        self.folder = Path(tempfile.mkdtemp(prefix="fieldscope-movies-"))
        self.files: dict[str, Path] = {}

    def new(self) -> tuple[str, Path]:
        name = secrets.token_hex(16) + ".mp4"
        self.files[name] = self.folder / name
        while len(self.files) > KEPT_MOVIES:
            self.files.pop(next(iter(self.files))).unlink(missing_ok=True)
        return name, self.files[name]

    def get(self, name: str) -> Path | None:
        path = self.files.get(name)
        return path if path is not None and path.is_file() else None


#: Movies a server keeps for download at once.
KEPT_MOVIES = 16


def create_app(
    scene: Scene,
    data_root: Path | str,
    device: str = "auto",
    *,
    token: str | None = None,
    hosts: Collection[str] | None = LOOPBACK,
    port: int | None = None,
    max_clients: int = MAX_CLIENTS,
    frames=None,
):
    """The FastAPI application serving ``scene`` (the starting view of every client).

    Parameters
    ----------
    scene
        The starting view; a file it names must lie under ``data_root``.
    data_root
        Directory every file a client names is taken relative to, and must lie under.
    device
        Warp device for the renders.
    token, hosts, port
        Who may connect (see :class:`Access`): the token (``None``: none needed), the ``Host`` names and
        port served (``None``: any).
    max_clients
        Sockets served at once.
    frames
        What draws the viewers' frames (:class:`~fieldscope.app.viewer.Viewer`; default :func:`fieldscope.render`).
    """
    access = Access(token, hosts, port)
    root = Path(data_root).resolve()
    shown = public(root, rooted(root, scene)).to_json()  # a file outside the root fails here
    app = FastAPI(title="fieldscope explorer", docs_url=None, redoc_url=None, openapi_url=None)
    app.add_middleware(_Guard, access=access)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    clients: set[_Client] = set()
    movies = MovieStore()

    @app.get("/")
    def index(request: Request):
        page = FileResponse(STATIC / "index.html")
        if access.token is not None and request.query_params.get("token"):
            # The page was opened with the token: its own requests carry it from now on.
            page.set_cookie(
                access.cookie_name(request.headers), access.token, httponly=True, samesite="strict", path="/"
            )
        return page

    @app.get("/api/scene")
    def initial_scene():
        return Response(shown, media_type="application/json")

    @app.get("/api/files")
    def files():
        return data_files(root)

    @app.get("/movies/{name}")
    def movie(name: str, download: int = 0):
        path = movies.get(name)
        if path is None:
            return PlainTextResponse("no such movie", status_code=404)
        return FileResponse(path, media_type="video/mp4", filename="fieldscope.mp4" if download else None)

    @app.websocket("/ws")
    async def socket(ws: WebSocket):
        await ws.accept()
        if len(clients) >= max_clients:
            await ws.send_text(
                _error(f"the explorer serves at most {max_clients} clients at once: close one and reload")
            )
            await ws.close(code=1013)  # try again later
            return
        client = _Client(ws, root, movies)
        clients.add(client)
        try:
            await client.run(scene, device, frames)
        finally:
            clients.discard(client)

    return app


class _Client:
    """One socket: its viewer, a thread that renders its frames and a thread that applies its messages.

    The threads are the client's own, so its messages are answered while a frame renders, and a busy
    client takes no thread from another; they end when the client leaves.
    """

    def __init__(self, ws: WebSocket, root: Path, movies: MovieStore | None = None):
        self.ws, self.root, self.movies = ws, root, movies or MovieStore()
        self.viewer: Viewer | None = None
        self.wake = asyncio.Event()
        self.control = ThreadPoolExecutor(1, thread_name_prefix="fieldscope-control")
        self.renderer = ThreadPoolExecutor(1, thread_name_prefix="fieldscope-render")
        self.stages: progress.Status | None = None  # set once the loop runs

    def _stage_status(self, loop: asyncio.AbstractEventLoop) -> progress.Status:
        """A sink sending the stages of this client's work (reading, mesh, tables, preparation) as ``status``
        messages, from whichever thread does the work."""

        def send(message: str, done: int, total: int | None) -> None:
            text = json.dumps({"type": "status", "message": message, "done": done, "total": total})
            asyncio.run_coroutine_threadsafe(self.ws.send_text(text), loop)

        return progress.Status(send)

    async def _on(self, pool: ThreadPoolExecutor, fn, *args):
        """``fn(*args)`` on ``pool``: ``(result, None)``, or ``(None, the error to send)``; an error names
        files relative to the data root, as the client names them (where the root lies is not its business)."""
        loop = asyncio.get_running_loop()
        self.stages = self.stages or self._stage_status(loop)
        result, problem = await loop.run_in_executor(pool, _attempt, self.stages, fn, *args)
        if problem is not None:
            problem = problem.replace(f"{self.root}{os.sep}", "").replace(str(self.root), "the data root")
        return result, problem

    async def run(self, scene: Scene, device: str, frames=None) -> None:
        """Serve the socket until the client leaves; its frame in progress stops, its threads end."""
        try:
            self.viewer, problem = await self._on(self.control, Viewer, scene, self.root, device, frames)
            if problem is not None:
                await self.ws.send_text(_error(problem))
                await self.ws.close()
                return
            info, problem = await self._on(self.control, self.viewer.info, "connect")
            await self.ws.send_text(json.dumps(info) if problem is None else _error(problem))
            self.wake.set()
            tasks = [asyncio.create_task(self._receive()), asyncio.create_task(self._frames())]
            done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in pending:
                task.cancel()
            for task in done:
                if task.exception() is not None and not isinstance(task.exception(), WebSocketDisconnect):
                    LOG.error("explorer: a client's socket failed", exc_info=task.exception())
        except WebSocketDisconnect:
            pass  # the client left: nothing to report
        finally:
            if self.viewer is not None:
                self.viewer.close()  # the frame in progress stops at its next round
            self.control.shutdown(wait=False, cancel_futures=True)
            self.renderer.shutdown(wait=False, cancel_futures=True)

    async def _receive(self) -> None:
        """Apply the client's messages until it leaves."""
        while True:
            message = await self.ws.receive()
            if message["type"] == "websocket.disconnect":
                return
            if message.get("text") is None:
                await self.ws.send_text(_error("a binary message: the explorer's messages are JSON text"))
                continue
            await self._apply(message["text"])

    async def _apply(self, text: str) -> None:
        try:
            message = protocol.parse(text)
        except FieldscopeError as e:
            await self.ws.send_text(_error(str(e)))
            return
        if message.type == "movie":
            # Drawn on the client's render thread: its view's frames wait, and no two renders share the field.
            reply, problem = await self._on(self.renderer, self._movie, message)
            await self.ws.send_text(_error(problem) if problem is not None else reply)
            self.wake.set()
            return
        if message.type in protocol.LOADING:
            await self.ws.send_text(json.dumps({"type": "status", "message": f"loading ({message.type})"}))
        reply, problem = await self._on(self.control, apply, self.viewer, message)
        if problem is not None:
            await self.ws.send_text(_error(problem))
            return
        if reply is not None:
            await self.ws.send_bytes(reply) if isinstance(reply, bytes) else await self.ws.send_text(reply)
        self.wake.set()

    def _movie(self, message) -> str:
        """Render the view's camera path as an MP4 in the server's movie folder; the ``movie`` reply."""
        from ..movie import make_movie

        viewer = self.viewer
        with viewer.lock:
            path = viewer.scene.path
            if path is None:
                raise InvalidParameterError("no camera path: add two keyframes first")
            scene = viewer.movie_scene(message.preview)
            frames = min(message.frames, 48) if message.preview else message.frames
            path = path.model_copy(update=dict(frames=frames, fps=message.fps))
            field, device = viewer.field, viewer.device
        name, out = self.movies.new()
        result = make_movie(scene, path, out, device=device, field=field)
        r = scene.render
        facts = dict(url=f"/movies/{name}", frames=result.frames, seconds=result.seconds, preview=message.preview)
        return json.dumps({"type": "movie", **facts, "width": r.width, "height": r.height})

    async def _frames(self) -> None:
        """Render and send frames while the view changes or refines; idle once it has converged."""
        viewer = self.viewer
        while True:
            await self.wake.wait()
            self.wake.clear()  # a change while this frame renders sets it again
            frame, problem = await self._on(self.renderer, viewer.next_frame)
            if problem is not None:
                await self.ws.send_text(_error(problem))
                continue
            if frame is None:
                continue  # converged: wait for the next change
            self.wake.set()
            header, image = frame
            # A full-size frame of an old view is dropped; an interactive one is sent even if the pointer
            # has moved on since (the next one starts from the newest view), so a drag shows motion.
            if image and (header["version"] == viewer.version or header["tier"] == "interactive"):
                await self.ws.send_bytes(protocol.pack_frame(header, image))
            if viewer.interacting():
                await asyncio.sleep(0.01)  # let a pending message in before the next interactive frame


def _error(message: str) -> str:
    """The ``error`` message saying ``message``."""
    return json.dumps({"type": "error", "message": message})


def _attempt(stages: progress.Sink, fn, *args):
    """``(fn(*args), None)``, its stages reported to ``stages``, or ``(None, a one-line error)``: a
    :class:`FieldscopeError` (the client's input) says what was wrong; anything else is a bug, logged with
    its traceback, and the client is told so in one line."""
    try:
        with progress.reporting(stages):
            return fn(*args), None
    except FieldscopeError as e:
        return None, " ".join(str(e).split())
    except MemoryError:
        return None, "out of memory (try a smaller view or a smaller dataset)"
    except Exception as e:
        LOG.exception("explorer: %s failed", getattr(fn, "__qualname__", fn))
        return None, f"internal error ({type(e).__name__}); the server's log has the details"


def apply(viewer: Viewer, message) -> str | bytes | None:
    """Apply one parsed control message; the reply to send back, if any (an ``info`` reply names the
    message type that caused it as ``cause``); under the viewer's lock, so a frame finishing meanwhile keeps
    its result only if it was rendered for the view as it is now."""
    with viewer.lock:
        return _apply(viewer, message)


def _apply(viewer: Viewer, message) -> str | bytes | None:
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
        viewer.open(message.path, message.field, message.part, message.region)
        return json.dumps(viewer.info(kind))
    elif kind == "data":
        viewer.select(message.field, message.part)
        return json.dumps(viewer.info(kind))
    elif kind == "range":
        viewer.rescale(message.to, message.clip, message.phase)
        return json.dumps(viewer.info(kind))
    elif kind == "session":
        return json.dumps(viewer.session())
    elif kind == "keyframe":
        return json.dumps(viewer.keyframe(message.action, message.index))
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


def serve(
    scene: Scene,
    data_root: Path | str,
    host: str = "127.0.0.1",
    port: int = 8000,
    device: str = "auto",
    token: str | None = None,
    max_clients: int = MAX_CLIENTS,
    frames=None,
):
    """Run the explorer until interrupted (binds ``host``: loopback only unless told otherwise); requests
    must name ``host`` (:func:`served_hosts`) and ``port``, and carry ``token`` unless it is ``None``;
    ``frames`` draws the frames (:func:`create_app`)."""
    import uvicorn

    hosts = served_hosts(host)
    app = create_app(
        scene, data_root, device, token=token, hosts=hosts, port=port or None, max_clients=max_clients, frames=frames
    )
    uvicorn.run(app, host=host, port=port, log_level="warning")


def served_hosts(host: str) -> set[str]:
    """Names a ``Host`` header may give for a server bound to ``host``: the host itself and, bound to
    loopback, ``127.0.0.1``, ``localhost`` and ``::1``; bound to every interface (``0.0.0.0``, ``::``),
    also this machine's name, its fully qualified name and their addresses."""
    names = {host.lower().strip("[]")}
    if host in ("", "0.0.0.0", "::"):
        machine = {sockets.gethostname().lower(), sockets.getfqdn().lower()}
        addresses = set()
        for name in machine:
            try:
                addresses |= {info[4][0] for info in sockets.getaddrinfo(name, None)}
            except OSError:
                pass  # a name that does not resolve: clients can only use the others
        names |= machine | addresses | set(LOOPBACK)
    elif host.lower() == "localhost" or _is_loopback(host):
        names |= set(LOOPBACK)
    return names


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def starting_view(
    path: str | Path | None = None,
    *,
    demo: str | None = None,
    field: str | None = None,
    part: str | None = None,
    region=None,
    session: str | Path | None = None,
    data_root: str | Path | None = None,
) -> tuple[Scene, Path]:
    """The scene every client starts from and the data root (resolved), from :func:`explore`'s arguments.

    The root is ``data_root``, else the folder of the file (a session's file is relative to the session),
    else the working directory; the starting file must lie under it.
    """
    from ..errors import InvalidParameterError
    from ..io import split_dataset_path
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
            update=dict(
                data=DataSource(
                    path=str(file) + (f":{dataset}" if dataset else ""), field=field, part=part, region=region
                )
            )
        )
    elif demo is not None or session is None:
        if region is not None:
            raise InvalidParameterError("a region applies to snapshot files, not to the built-in demos")
        scene = scene.model_copy(update=dict(data=DataSource(demo=demo or "shells", field=field, part=part)))
    elif region is not None:  # a session's file, read for this region
        scene = scene.model_copy(update=dict(data=DataSource(**{**scene.data.model_dump(), "region": region})))
    file = split_dataset_path(scene.data.path)[0].resolve() if scene.data.path is not None else None
    root = Path(data_root) if data_root is not None else file.parent if file is not None else Path.cwd()
    if not root.is_dir():
        raise InvalidParameterError(f"data root {root}: not a directory")
    root = root.resolve()
    if file is not None and not file.is_relative_to(root):
        raise InvalidParameterError(f"{file} is outside the data root {root}")
    return scene, root


def explore(
    path: str | Path | None = None,
    *,
    demo: str | None = None,
    field: str | None = None,
    part: str | None = None,
    region=None,
    session: str | Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8000,
    data_root: str | Path | None = None,
    device: str = "auto",
    open_browser: bool = True,
    token: bool = True,
    max_clients: int = MAX_CLIENTS,
    comm=None,
) -> None:
    """Serve the explorer for a file, a demo or a saved session until interrupted.

    Prints the page's address (with its token) and blocks; Ctrl-C stops the server.

    Parameters
    ----------
    path : str or pathlib.Path, optional
        Data file to start with (``file.h5:dataset`` picks a dataset), read as by :func:`fieldscope.load`.
    demo : str, optional
        Built-in demo instead of a file (``shells`` when neither is given).
    field, part : str, optional
        Field and particle type (``gas``, ``dm``, ``stars``) to draw.
    region : optional
        Read only this box of a snapshot (six numbers x0, y0, z0, x1, y1, z1 in the file's length units, as
        :func:`fieldscope.load` takes it).
    session : str or pathlib.Path, optional
        A saved scene (``.json`` or a fieldscope PNG) to start from.
    host : str
        Address to bind: ``127.0.0.1`` (this machine only) unless told otherwise.
    port : int
        TCP port to listen on.
    data_root : str or pathlib.Path, optional
        Directory the page may open files under (default: the directory of the file, or of the file the
        session names, else the working one); the starting file must lie under it.
    device : str
        ``auto``, ``cpu`` or ``cuda:N``.
    open_browser : bool
        Open the page in the default browser once the server is up.
    token : bool
        Require a random token, printed with the address (``False``: anyone who can reach the address may
        connect).
    max_clients : int
        Pages served at once.
    comm : optional
        An ``mpi4py`` communicator of several ranks, on rank 0 (the others run
        :func:`fieldscope.distributed.service.serve`): every frame is drawn by all of them, each its box.

    Raises
    ------
    fieldscope.FieldscopeError
        The starting data or session cannot be read (the server does not start).
    """
    frames = None
    if comm is not None and comm.size > 1:
        from ..distributed.service import Frames

        frames = Frames(comm)
    try:
        _explore(path, demo, field, part, region, session, host, port, data_root, device, open_browser, token,
                 max_clients, frames)  # fmt: skip
    finally:
        if frames is not None:  # the other ranks stop too, whatever stopped this one
            frames.close()


def _explore(path, demo, field, part, region, session, host, port, data_root, device, open_browser, token,
             max_clients, frames) -> None:  # fmt: skip
    from ..render.renderer import load_field

    scene, root = starting_view(
        path, demo=demo, field=field, part=part, region=region, session=session, data_root=data_root
    )
    load_field(scene.data)  # a bad file fails here, with its one-line message, before the server starts
    # One small frame builds what every view reuses (kernel modules, particle cell tables), so the first
    # frame a page asks for comes quickly.
    draw = None if frames is None else frames.render
    small = scene.model_copy(update=dict(render=scene.render.model_copy(update=dict(width=64, height=64))))
    Viewer(small, root, device, draw).next_frame()
    secret = secrets.token_urlsafe(24) if token else None
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{port}/" + (f"?token={secret}" if secret else "")
    print(f"fieldscope explorer: {url}  (data root {root}; Ctrl-C stops)", flush=True)
    if open_browser:
        import threading
        import webbrowser

        threading.Timer(1.0, webbrowser.open, args=(url,)).start()
    serve(scene, root, host=host, port=port, device=device, token=secret, max_clients=max_clients, frames=draw)

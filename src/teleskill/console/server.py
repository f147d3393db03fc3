"""The operator's web console: a Starlette app over a :class:`~teleskill.console.hub.ConsoleHub`, served by
uvicorn in a background thread.

Routes (all under the token check when a token is set):

* ``GET /``: the page (``static/index.html``, carrying the token for its own requests);
* ``GET /static/...``: its script, style sheet and plotter (shipped in the package, nothing remote);
* ``GET /api/stream``: server-sent events: ``hello`` (snapshot), then ``tick`` and ``event`` messages;
* ``GET /api/state``, ``GET /api/events``: the snapshot / the event list as JSON;
* ``GET /api/frame.jpg``: the latest camera frame, JPEG-encoded on request (once per frame), 204 before one;
* ``POST /api/pause``, ``POST /api/resume``: pause / resume motion (recorded as events).

Security: the server listens on loopback by default. A non-loopback address needs ``allow_remote=True``
*and* a token, which every request must carry (header ``X-Teleskill-Token`` or query ``token=``).
POSTs also need the header ``X-Teleskill-Console: 1`` (a plain cross-site form cannot send it), and on a
loopback bind the ``Host`` header must name the loopback host (guards against DNS rebinding).
"""

from __future__ import annotations

import asyncio
import hmac
import io
import ipaddress
import json
import logging
import os
import secrets
import socket
import threading
import time
from dataclasses import dataclass, field
from html import escape as html_escape
from importlib import resources
from urllib.parse import parse_qs, quote

import uvicorn
from PIL import Image
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles
from starlette.types import ASGIApp, Receive, Scope, Send

from teleskill.console.hub import ConsoleHub, Frame
from teleskill.errors import ConfigError, TeleskillError

log = logging.getLogger(__name__)

TOKEN_HEADER = "x-teleskill-token"
CSRF_HEADER = "x-teleskill-console"
_LOOPBACK_NAMES = {"localhost", "127.0.0.1", "::1", "[::1]"}


def generate_token() -> str:
    """A fresh random access token (URL-safe, 128 bits)."""
    return secrets.token_urlsafe(16)


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an IP literal or ``localhost``) only accepts connections from this machine."""
    if host in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _host_name(host_header: str) -> str:
    """The host part of a ``Host`` header (``[::1]:8765`` -> ``[::1]``, ``localhost:8765`` -> ``localhost``)."""
    if host_header.startswith("["):
        return host_header.split("]", 1)[0] + "]"
    return host_header.rsplit(":", 1)[0]


class _Guard:
    """ASGI middleware: token on every request, CSRF header on POST, loopback ``Host`` on loopback binds."""

    def __init__(self, app: ASGIApp, token: str | None, loopback_only: bool) -> None:
        self.app = app
        self.token = token
        self.loopback_only = loopback_only

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        problem = None
        if self.loopback_only:
            if _host_name(headers.get("host", "")) not in _LOOPBACK_NAMES:
                problem = (421, "this console only answers requests addressed to the loopback host")
        if problem is None and self.token is not None:
            given = headers.get(TOKEN_HEADER) or parse_qs(scope.get("query_string", b"").decode()).get("token", [""])[0]
            if not hmac.compare_digest(given.encode(), self.token.encode()):
                problem = (401, "missing or wrong console token: open the URL printed at start (it has ?token=...)")
        if problem is None and scope["method"] == "POST" and headers.get(CSRF_HEADER) != "1":
            problem = (403, f"POST requests need the header {CSRF_HEADER}: 1 (the console page sends it)")
        if problem is not None:
            await JSONResponse({"error": problem[1]}, status_code=problem[0])(scope, receive, send)
            return
        await self.app(scope, receive, send)


@dataclass
class _JpegCache:
    """Encodes each frame at most once, whatever the number of viewers."""

    quality: int = 80
    _seq: int = -1
    _data: bytes = b""
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def encode(self, frame: Frame) -> bytes:
        with self._lock:
            if frame.seq != self._seq:
                buf = io.BytesIO()
                Image.fromarray(frame.image).save(buf, format="JPEG", quality=self.quality)
                self._seq, self._data = frame.seq, buf.getvalue()
            return self._data


def _sse(channel: str, payload: dict) -> str:
    return f"event: {channel}\ndata: {json.dumps(payload, separators=(',', ':'))}\n\n"


class _StaticFiles(StaticFiles):
    """The package's static files; a path no file can have (a NUL byte, e.g. ``/static/%00``) is a 404,
    not an exception (``os.stat`` raises ValueError on it)."""

    def lookup_path(self, path: str) -> tuple[str, os.stat_result | None]:
        if "\x00" in path:
            return "", None
        return super().lookup_path(path)


def build_app(
    hub: ConsoleHub,
    token: str | None = None,
    loopback_only: bool = True,
    jpeg_quality: int = 80,
    stopping: threading.Event | None = None,
) -> ASGIApp:
    """The console's ASGI app over ``hub`` (see the module docstring for routes and checks).

    Args:
        hub: the hub the control loop publishes to.
        token: access token every request must carry; None for none (loopback only).
        loopback_only: reject requests whose ``Host`` is not a loopback name.
        jpeg_quality: JPEG quality of the camera frames (1..95).
        stopping: set by the server handle on shutdown; ends open event streams.
    """
    stopping = stopping or threading.Event()
    static_dir = resources.files("teleskill.console") / "static"
    page = (static_dir / "index.html").read_text(encoding="utf-8")
    jpeg = _JpegCache(quality=jpeg_quality)
    query = html_escape(f"?token={quote(token)}") if token else ""

    async def index(request: Request) -> HTMLResponse:
        html = page.replace("__TELESKILL_TOKEN__", html_escape(token or "")).replace("__TELESKILL_QUERY__", query)
        return HTMLResponse(html, headers={"Cache-Control": "no-store"})

    async def state(request: Request) -> JSONResponse:
        return JSONResponse(hub.snapshot())

    async def events(request: Request) -> JSONResponse:
        return JSONResponse(hub.events())

    def frame(request: Request) -> Response:  # sync: Starlette runs it in its thread pool
        f = hub.latest_frame()
        if f is None:
            return Response(status_code=204, headers={"Cache-Control": "no-store"})
        headers = {"Cache-Control": "no-store", "X-Frame-Seq": str(f.seq), "X-Frame-T": f"{f.t:.3f}"}
        return Response(jpeg.encode(f), media_type="image/jpeg", headers=headers)

    async def pause(request: Request) -> JSONResponse:
        hub.request_pause("console")
        return JSONResponse({"paused": hub.paused})

    async def resume(request: Request) -> JSONResponse:
        hub.request_resume("console")
        return JSONResponse({"paused": hub.paused})

    async def stream(request: Request) -> StreamingResponse:
        sub = hub.subscribe()

        async def gen():
            try:
                yield _sse("hello", hub.snapshot())
                quiet_since = time.monotonic()
                while not stopping.is_set():
                    msgs = sub.drain()
                    if msgs:
                        quiet_since = time.monotonic()
                        yield "".join(_sse(ch, p) for ch, p in msgs)
                    elif time.monotonic() - quiet_since > 10.0:
                        quiet_since = time.monotonic()
                        yield ": keep-alive\n\n"
                    await asyncio.sleep(0.02)
            finally:
                hub.unsubscribe(sub)

        headers = {"Cache-Control": "no-store", "X-Accel-Buffering": "no"}
        return StreamingResponse(gen(), media_type="text/event-stream", headers=headers)

    routes = [
        Route("/", index),
        Route("/api/state", state),
        Route("/api/events", events),
        Route("/api/frame.jpg", frame),
        Route("/api/stream", stream),
        Route("/api/pause", pause, methods=["POST"]),
        Route("/api/resume", resume, methods=["POST"]),
        Mount("/static", app=_StaticFiles(directory=str(static_dir)), name="static"),
    ]
    return _Guard(Starlette(routes=routes), token=token, loopback_only=loopback_only)


class ConsoleServer:
    """Handle of a running console (from :func:`serve_console`).

    Attributes:
        url: the page's address, with ``?token=...`` when a token is set.
        host, port: where it listens (``port`` is the real one when 0 was asked).
        token: the access token, or None.
    """

    def __init__(self, server: uvicorn.Server, thread: threading.Thread, stopping: threading.Event,
                 host: str, port: int, token: str | None) -> None:
        self._server = server
        self._thread = thread
        self._stopping = stopping
        self.host, self.port, self.token = host, port, token
        shown = socket.gethostname() if host in ("0.0.0.0", "::", "[::]") else host  # a wildcard is not an address
        shown = f"[{shown}]" if ":" in shown else shown
        self.url = f"http://{shown}:{port}/" + (f"?token={quote(token)}" if token else "")

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def stop(self, timeout: float = 5.0) -> None:
        """Close open streams, shut the server down and wait for its thread (idempotent)."""
        self._stopping.set()
        self._server.should_exit = True
        self._thread.join(timeout)

    def __enter__(self) -> ConsoleServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def serve_console(
    hub: ConsoleHub,
    host: str = "127.0.0.1",
    port: int = 8765,
    token: str | None = None,
    allow_remote: bool = False,
    jpeg_quality: int = 80,
    start_timeout_s: float = 10.0,
) -> ConsoleServer:
    """Serve the console for ``hub`` in a background thread and return its handle (``.url``, ``.stop()``).

    Args:
        hub: the hub the control loop publishes to.
        host: address to listen on; loopback (``127.0.0.1``) by default.
        port: TCP port; 0 picks a free one (read it from the handle).
        token: access token required on every request (header or ``?token=``); see :func:`generate_token`.
        allow_remote: must be True to listen on a non-loopback address (which also needs ``token``).
        jpeg_quality: JPEG quality of the camera frames.
        start_timeout_s: how long to wait for the server to come up [s].

    Raises:
        ConfigError: a non-loopback ``host`` without ``allow_remote`` and a token, or the port is taken.
        TeleskillError: the server did not start in time.
    """
    loopback = is_loopback(host)
    if not loopback and not allow_remote:
        raise ConfigError(
            f"refusing to serve the console on non-loopback address {host!r}: anyone on the network could pause "
            "or resume the robot. Use host 127.0.0.1, or pass --allow-remote (allow_remote=True) with a token."
        )
    if not loopback and not token:
        raise ConfigError(
            f"serving the console on {host!r} needs an access token: pass --allow-remote without --token to get "
            "a generated one printed, or token=teleskill.console.server.generate_token()"
        )
    try:
        family = socket.AF_INET6 if ":" in host.strip("[]") else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(("localhost" if host == "localhost" else host.strip("[]"), port))
    except OSError as e:
        raise ConfigError(f"cannot listen on {host}:{port} ({e}); choose another --port (0 picks a free one)") from e
    stopping = threading.Event()
    app = build_app(hub, token=token, loopback_only=loopback, jpeg_quality=jpeg_quality, stopping=stopping)
    config = uvicorn.Config(app, log_level="warning", lifespan="off", timeout_graceful_shutdown=2, access_log=False)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, name="teleskill-console", daemon=True)
    thread.start()
    deadline = time.monotonic() + start_timeout_s
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            server.should_exit = True
            sock.close()
            raise TeleskillError(f"the console server on {host}:{port} did not start; see the log above")
        time.sleep(0.01)
    handle = ConsoleServer(server, thread, stopping, host, sock.getsockname()[1], token)
    log.info("console at %s", handle.url)
    return handle

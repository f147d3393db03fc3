"""Fake UR controller ports on a loopback address: the RTDE handshake (30004), the dashboard greeting
(29999), and listeners that accept and never answer or answer garbage. Loopback only; each server
stops with :meth:`FakeServer.close` (its threads are daemons and poll a stop flag every 0.1 s).

``free_host(port)`` finds a loopback address 127.0.0.N on which ``port`` is free, so tests can serve
RTDE on its fixed port 30004 without colliding with anything on 127.0.0.1.
"""

from __future__ import annotations

import random
import socket
import struct
import threading
from collections.abc import Callable

#: what a handler gets: the accepted connection and the server's stop flag.
Handler = Callable[[socket.socket, threading.Event], None]


def _recv(conn: socket.socket, stop: threading.Event, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n and not stop.is_set():
        try:
            chunk = conn.recv(n - len(buf))
        except TimeoutError:
            continue
        except OSError:
            return None
        if not chunk:
            return None
        buf += chunk
    return buf if len(buf) == n else None


def rtde(version: tuple[int, int, int, int] = (5, 11, 1, 108318), accepted: bool = True,
         alive: Callable[[], bool] = lambda: True) -> Handler:  # fmt: skip
    """An RTDE server answering the protocol-version (``V``) and controller-version (``v``) requests;
    a connection is closed at once while ``alive()`` is false (nothing listening there in the fake world)."""

    def handle(conn: socket.socket, stop: threading.Event) -> None:
        if not alive():
            return
        while not stop.is_set():
            head = _recv(conn, stop, 3)
            if head is None:
                return
            size, kind = struct.unpack(">HB", head)
            if _recv(conn, stop, size - 3) is None:
                return
            if kind == ord("V"):
                conn.sendall(struct.pack(">HBB", 4, kind, int(accepted)))
            elif kind == ord("v"):
                conn.sendall(struct.pack(">HBIIII", 19, kind, *version))
            else:
                return

    return handle


def dashboard(greeting: str = "Connected: Universal Robots Dashboard Server") -> Handler:
    """A dashboard server that greets, then reads (and ignores) whatever it is sent."""

    def handle(conn: socket.socket, stop: threading.Event) -> None:
        conn.sendall(greeting.encode() + b"\n")
        while not stop.is_set() and _recv(conn, stop, 1) is not None:
            pass

    return handle


def silent(conn: socket.socket, stop: threading.Event) -> None:
    """Accept and never answer (a wrong device, a half-booted controller)."""
    while not stop.is_set() and _recv(conn, stop, 1) is not None:
        pass


def garbage(conn: socket.socket, stop: threading.Event) -> None:
    """Answer anything with bytes of no protocol."""
    conn.sendall(b"HTTP/1.0 400 Bad Request\r\n\r\n")
    while not stop.is_set() and _recv(conn, stop, 1) is not None:
        pass


class FakeServer:
    """A TCP server on ``host:port`` (port 0 = any free one) running ``handler`` per connection."""

    def __init__(self, handler: Handler, host: str = "127.0.0.1", port: int = 0) -> None:
        self.handler = handler
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind((host, port))
        self._srv.listen(8)
        self._srv.settimeout(0.1)
        self.host, self.port = self._srv.getsockname()
        self.connections = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            self.connections += 1
            threading.Thread(target=self._handle, args=(conn,), daemon=True).start()

    def _handle(self, conn: socket.socket) -> None:
        conn.settimeout(0.1)
        with conn:
            try:
                self.handler(conn, self._stop)
            except OSError:
                pass

    def close(self) -> None:
        self._stop.set()
        self._srv.close()
        self._thread.join(timeout=1.0)

    def __enter__(self) -> FakeServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def free_host(port: int = 30004, tries: int = 50) -> str:
    """A loopback address 127.0.0.N (N in 2..254) on which TCP ``port`` is free right now."""
    rng = random.Random()
    for _ in range(tries):
        host = f"127.0.0.{rng.randint(2, 254)}"
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.bind((host, port))
            return host
        except OSError:
            continue
        finally:
            s.close()
    raise RuntimeError(f"no loopback address with port {port} free after {tries} tries")


def serve_on_free_host(handler: Handler, port: int = 30004) -> FakeServer:
    """``FakeServer(handler)`` on ``port`` of a free loopback address (retrying a lost bind race)."""
    for _ in range(10):
        try:
            return FakeServer(handler, free_host(port), port)
        except OSError:
            continue
    raise RuntimeError(f"could not bind port {port} on a loopback address")

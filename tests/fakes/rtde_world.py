"""The shared state behind the fake ``rtde_control`` / ``rtde_receive`` modules: one simulated UR
controller per host, with a log of every call the driver made.

:func:`add` also serves the RTDE handshake (:mod:`fakes.ur_server`) on port 30004 of the host, as a
real controller does, so the driver's bounded pre-connect handshake finds a controller there; use
:data:`HOST`, a loopback address on which that port was free. The fake interfaces, like ur_rtde, open a
TCP connection to an unknown host and wait for RTDE: refused -> ``RuntimeError`` at once, accepted but
silent -> they wait :data:`HANG_S` (the real library waits forever) and then raise.
"""

from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np

from fakes import ur_server

#: how long the fake interfaces wait on a silent peer before giving up [s] (ur_rtde: forever).
HANG_S = 5.0


class FakeController:
    """A UR controller that integrates ``speedJ`` velocities at each ``waitPeriod``."""

    def __init__(self, host: str, q: np.ndarray | None = None) -> None:
        self.host = host
        self.q = np.zeros(6) if q is None else np.asarray(q, dtype=float).copy()
        self.qd = np.zeros(6)
        self.tcp_pose = [0.4, 0.0, 0.2, 0.0, 3.1416, 0.0]  # x y z rx ry rz (axis-angle)
        self.connected = True
        self.q_limit = 6.0  # |q| beyond this is outside the fake safety limits
        self.tcp: list[float] | None = None
        self.watchdog_hz: float | None = None
        self.kicks = 0
        self.calls: list[tuple[float, str, tuple]] = []
        self.lock = threading.Lock()

    def log(self, name: str, *args: object) -> None:
        with self.lock:
            self.calls.append((time.monotonic(), name, args))

    def names(self, since: float = 0.0) -> list[str]:
        with self.lock:
            return [n for t, n, _ in self.calls if t >= since]

    def last(self, name: str) -> tuple | None:
        with self.lock:
            for _, n, a in reversed(self.calls):
                if n == name:
                    return a
        return None


WORLDS: dict[str, FakeController] = {}
#: the RTDE handshake servers started by :func:`add`, one per host (kept for the whole test process).
SERVERS: dict[str, ur_server.FakeServer] = {}
#: a loopback address whose RTDE port was free when the tests started.
HOST = ur_server.free_host(30004)


def _alive(host: str) -> bool:
    w = WORLDS.get(host)
    return w is not None and w.connected


def add(host: str = HOST, **kwargs: object) -> FakeController:
    """A fake controller at ``host`` (use :data:`HOST`), answering the RTDE handshake on port 30004."""
    WORLDS[host] = FakeController(host, **kwargs)
    if host not in SERVERS:
        SERVERS[host] = ur_server.FakeServer(ur_server.rtde(alive=lambda: _alive(host)), host, 30004)
    return WORLDS[host]


def lookup(host: str) -> FakeController:
    """The controller at ``host``; an unknown host is connected to like ur_rtde does (see the docstring)."""
    if host in WORLDS:
        return WORLDS[host]
    try:
        sock = socket.create_connection((host, 30004), timeout=1.0)
    except OSError as e:
        raise RuntimeError(f"Error: Could not connect to: {host} at 30004, verify the IP") from e
    with sock:
        sock.sendall(struct.pack(">HBH", 5, ord("V"), 2))
        sock.settimeout(HANG_S)
        try:
            reply = sock.recv(16)
        except TimeoutError:
            reply = b""
    raise RuntimeError(f"fake ur_rtde: {host}:30004 did not speak RTDE ({reply!r}) within {HANG_S} s; the real "
                       "library would still be waiting")

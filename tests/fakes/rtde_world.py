"""The shared state behind the fake ``rtde_control`` / ``rtde_receive`` modules: one simulated UR
controller per host, with a log of every call the driver made."""

from __future__ import annotations

import threading
import time

import numpy as np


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


def add(host: str, **kwargs: object) -> FakeController:
    WORLDS[host] = FakeController(host, **kwargs)
    return WORLDS[host]


def lookup(host: str) -> FakeController:
    if host not in WORLDS:
        raise RuntimeError(f"Error: Could not connect to: {host} at 30004, verify the IP")
    return WORLDS[host]

"""Fake ``rtde_control`` (ur_rtde's control interface), backed by :mod:`fakes.rtde_world`."""

from __future__ import annotations

import time

import numpy as np

from fakes import rtde_world


class RTDEControlInterface:
    def __init__(self, hostname: str, frequency: float = -1.0, *args: object) -> None:
        self._w = rtde_world.lookup(hostname)
        self._dt = 1.0 / (frequency if frequency > 0 else 500.0)

    def _send(self, name: str, *args: object) -> bool:
        self._w.log(name, *args)
        if not self._w.connected:
            raise RuntimeError("RTDE control script is not running or the connection was lost")
        return True

    def isConnected(self) -> bool:
        return self._w.connected

    def speedJ(self, qd, acceleration: float = 0.5, time: float = 0.0) -> bool:
        self._send("speedJ", list(qd), acceleration, time)
        self._w.qd = np.asarray(qd, dtype=float)
        return True

    def speedStop(self, a: float = 10.0) -> None:
        self._w.log("speedStop", a)
        self._w.qd = np.zeros(6)
        if not self._w.connected:
            raise RuntimeError("RTDE control: not connected")

    def stopJ(self, a: float = 2.0, asynchronous: bool = False) -> None:
        self._w.log("stopJ", a)

    def moveJ(self, q, speed: float = 1.05, acceleration: float = 1.4, asynchronous: bool = False) -> bool:
        self._send("moveJ", list(q), speed, acceleration, asynchronous)
        self._w.q = np.asarray(q, dtype=float).copy()
        self._w.qd = np.zeros(6)
        return True

    def setTcp(self, pose) -> bool:
        self._send("setTcp", list(pose))
        self._w.tcp = list(pose)
        return True

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        self._send("setWatchdog", min_frequency)
        self._w.watchdog_hz = min_frequency
        return True

    def kickWatchdog(self) -> bool:
        self._w.kicks += 1
        return self._w.connected

    def isJointsWithinSafetyLimits(self, q) -> bool:
        return bool(np.all(np.abs(np.asarray(q)) < self._w.q_limit))

    def initPeriod(self) -> float:
        return time.monotonic()

    def waitPeriod(self, t_start: float) -> None:
        rest = t_start + self._dt - time.monotonic()
        if rest > 0:
            time.sleep(rest)
        self._w.q = self._w.q + self._w.qd * self._dt

    def stopScript(self) -> None:
        self._w.log("stopScript")

    def disconnect(self) -> None:
        self._w.log("disconnect")

"""Fake ``rtde_receive`` (ur_rtde's receive interface), backed by :mod:`fakes.rtde_world`."""

from __future__ import annotations

from fakes import rtde_world


class RTDEReceiveInterface:
    def __init__(self, hostname: str, frequency: float = -1.0, *args: object) -> None:
        self._w = rtde_world.lookup(hostname)

    def _check(self) -> None:
        if not self._w.connected:
            raise RuntimeError("RTDE receive: connection lost")

    def isConnected(self) -> bool:
        return self._w.connected

    def getActualQ(self) -> list[float]:
        self._check()
        return [float(v) for v in self._w.q]

    def getActualQd(self) -> list[float]:
        self._check()
        return [float(v) for v in self._w.qd]

    def getActualTCPPose(self) -> list[float]:
        self._check()
        return list(self._w.tcp_pose)

    def disconnect(self) -> None:
        pass

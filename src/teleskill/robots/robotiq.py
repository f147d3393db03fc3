"""Robotiq 2F-85 gripper through the Robotiq URCap's ASCII socket (port 63352 on the UR controller).

Protocol (one line per request, newline-terminated): ``SET ACT 1`` / ``SET GTO 1`` / ``SET POS n`` /
``SET SPE n`` / ``SET FOR n`` answer ``ack``; ``GET POS`` answers ``POS n``; ``GET STA`` answers
``STA n`` (3 = activated). Raw finger position 3..227 maps 85 mm (open) .. 0 mm (closed); this
driver speaks the normalised opening 0 = closed .. 1 = open, like :class:`teleskill.robots.base.RobotState`.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from dataclasses import dataclass

from teleskill.config import Config, num
from teleskill.errors import ConnectionLostError

#: raw position of the fully open fingers (85 mm).
RAW_OPEN = 3
#: raw position of the fully closed fingers (0 mm).
RAW_CLOSED = 227
#: stroke of the 2F-85 [m].
STROKE_M = 0.085
#: longest reply line accepted [bytes]; the URCap's are a few bytes.
_MAX_REPLY = 256


def opening_to_raw(opening: float) -> int:
    """Normalised opening 0..1 (1 = open) -> raw position 227..3 (clipped)."""
    x = min(max(float(opening), 0.0), 1.0)
    return int(round(RAW_CLOSED - x * (RAW_CLOSED - RAW_OPEN)))


def raw_to_opening(raw: int) -> float:
    """Raw position -> normalised opening 0..1 (clipped); ``opening * STROKE_M`` is the gap [m]."""
    x = (RAW_CLOSED - int(raw)) / (RAW_CLOSED - RAW_OPEN)
    return min(max(x, 0.0), 1.0)


@dataclass
class RobotiqConfig(Config):
    """The Robotiq 2F-85 driven through the URCap socket: the ``[gripper]`` section of the workcell file.

    Attributes:
        enabled: whether a gripper is attached.
        speed: finger speed, normalised 0..1 (raw 0..255).
        force: grip force, normalised 0..1 (raw 0..255).
        timeout_s: socket timeout of one request [s].
        activation_timeout_s: longest wait for activation to complete [s].
    """

    enabled: bool = True
    speed: float = num(1.0, ge=0.0, le=1.0)
    force: float = num(0.5, ge=0.0, le=1.0)
    timeout_s: float = num(1.0, gt=0.0, le=60.0)
    activation_timeout_s: float = num(5.0, gt=0.0, le=600.0)


class RobotiqGripper:
    """A Robotiq 2F-85 on the URCap socket.

    Args:
        host: UR controller address (the URCap server runs on the controller).
        port: URCap socket port (63352).
        speed: finger speed, normalised 0..1.
        force: grip force, normalised 0..1.
        timeout_s: socket timeout of one request [s].
        activation_timeout_s: longest wait for activation to finish [s].

    Every failure raises :class:`teleskill.errors.ConnectionLostError` naming ``host:port`` and, for a
    protocol error, the reply received.
    """

    def __init__(
        self,
        host: str,
        port: int = 63352,
        speed: float = 1.0,
        force: float = 0.5,
        timeout_s: float = 1.0,
        activation_timeout_s: float = 5.0,
    ) -> None:
        self.host = host
        self.port = port
        self.speed = speed
        self.force = force
        self.timeout_s = timeout_s
        self.activation_timeout_s = activation_timeout_s
        self._sock: socket.socket | None = None
        self._buf = b""
        self._lock = threading.Lock()

    @property
    def where(self) -> str:
        return f"{self.host}:{self.port}"

    @property
    def is_connected(self) -> bool:
        return self._sock is not None

    def connect(self) -> None:
        """Open the socket (idempotent)."""
        if self._sock is not None:
            return
        if not self.host:
            raise ConnectionLostError("no gripper host: set robot.host in your workcell file")
        try:
            self._sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        except OSError as e:
            raise ConnectionLostError(
                f"cannot reach the Robotiq gripper at {self.where} ({e}); check the robot is on and the "
                "Robotiq URCap is installed and running (its socket server listens on port 63352)"
            ) from e
        self._buf = b""

    def close(self) -> None:
        """Close the socket (idempotent, never raises)."""
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.close()
            except OSError:
                pass

    def _request(self, line: str) -> str:
        if self._sock is None:
            raise ConnectionLostError(f"Robotiq gripper at {self.where} is not connected: call connect() first")
        with self._lock:
            deadline = time.monotonic() + self.timeout_s  # one deadline for the whole request
            try:
                self._sock.settimeout(self.timeout_s)
                self._sock.sendall(line.encode("ascii") + b"\n")
                while b"\n" not in self._buf:
                    if len(self._buf) > _MAX_REPLY:
                        self.close()
                        raise ConnectionLostError(
                            f"Robotiq gripper at {self.where} sent {len(self._buf)} bytes without a line end in "
                            f"reply to {line!r} ({self._buf[:40]!r}...); is something else listening on that port?"
                        )
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise TimeoutError
                    self._sock.settimeout(left)
                    chunk = self._sock.recv(1024)
                    if not chunk:
                        raise ConnectionResetError("the gripper closed the connection")
                    self._buf += chunk
            except TimeoutError as e:
                self.close()
                raise ConnectionLostError(
                    f"Robotiq gripper at {self.where} did not answer {line!r} within {self.timeout_s} s; "
                    "check the URCap is running, then reconnect"
                ) from e
            except OSError as e:
                self.close()
                raise ConnectionLostError(
                    f"Robotiq gripper connection to {self.where} dropped during {line!r} ({e}); reconnect"
                ) from e
            reply, self._buf = self._buf.split(b"\n", 1)
        try:
            return reply.decode("ascii").strip()
        except UnicodeDecodeError as e:
            raise ConnectionLostError(
                f"Robotiq gripper at {self.where} sent a non-ASCII reply {reply!r} to {line!r}; "
                "is something else listening on that port?"
            ) from e

    def _set(self, var: str, value: int) -> None:
        line = f"SET {var} {value}"
        reply = self._request(line)
        if reply != "ack":
            raise ConnectionLostError(
                f"Robotiq gripper at {self.where} answered {reply!r} to {line!r} (expected 'ack'); "
                "check the gripper is activated and the port belongs to the Robotiq URCap"
            )

    def _get(self, var: str) -> int:
        line = f"GET {var}"
        reply = self._request(line)
        parts = reply.split()
        if len(parts) != 2 or parts[0] != var or not parts[1].lstrip("-").isdigit():
            raise ConnectionLostError(
                f"Robotiq gripper at {self.where} answered {reply!r} to {line!r} (expected '{var} <n>'); "
                "check the port belongs to the Robotiq URCap"
            )
        return int(parts[1])

    def activate(self) -> None:
        """Activate the gripper, wait until it reports activated (``STA 3``), set speed and force."""
        self.connect()
        self._set("ACT", 1)
        self._set("GTO", 1)
        deadline = time.monotonic() + self.activation_timeout_s
        while self._get("STA") != 3:
            if time.monotonic() > deadline:
                raise ConnectionLostError(
                    f"Robotiq gripper at {self.where} did not finish activating within "
                    f"{self.activation_timeout_s} s; check its cable and the URCap's gripper dashboard"
                )
            time.sleep(0.02)
        self.set_speed(self.speed)
        self.set_force(self.force)

    def set_speed(self, speed: float) -> None:
        """Finger speed, normalised 0..1."""
        self.speed = speed
        self._set("SPE", _to_byte(speed, "speed"))

    def set_force(self, force: float) -> None:
        """Grip force, normalised 0..1."""
        self.force = force
        self._set("FOR", _to_byte(force, "force"))

    def set_opening(self, opening: float) -> None:
        """Move the fingers towards ``opening`` (0 = closed .. 1 = open); returns at once."""
        if not math.isfinite(opening):
            raise ValueError(f"gripper opening must be a finite number in 0..1, got {opening}")
        self._set("POS", opening_to_raw(opening))

    def opening(self) -> float:
        """Measured opening, normalised 0 = closed .. 1 = open."""
        return raw_to_opening(self._get("POS"))


def _to_byte(x: float, name: str) -> int:
    if not (math.isfinite(x) and 0.0 <= x <= 1.0):
        raise ValueError(f"gripper {name} is normalised: give a value in 0..1, got {x}")
    return int(round(x * 255))

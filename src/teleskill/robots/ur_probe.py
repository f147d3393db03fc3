"""Short, bounded conversations with a UR controller's ports: is this really a ready UR controller?

A bare TCP connect proves only that something accepts. Each probe here speaks the first exchange of
the port's protocol within one deadline for the whole conversation (connect, send, every read) and
raises :class:`teleskill.errors.ConnectionLostError` naming ``host:port`` and what did not happen:

* :func:`rtde_handshake` (RTDE, port 30004): ``RTDE_REQUEST_PROTOCOL_VERSION`` (type ``V``, version 2)
  must be accepted, then ``RTDE_GET_URCONTROL_VERSION`` (type ``v``) answers the controller's version.
  Each RTDE package is ``uint16 size`` (header included) ``uint8 type`` payload, big-endian.
* :func:`dashboard_greeting` (dashboard server, port 29999): the server greets first with
  ``Connected: Universal Robots Dashboard Server``.
* :func:`robotiq_reply` (Robotiq URCap socket, port 63352): ``GET ACT`` answers ``ACT <n>``.

ur_rtde's ``RTDEReceiveInterface`` / ``RTDEControlInterface`` constructors block without a deadline and
hold the Python GIL while they wait (so neither a watchdog thread nor Ctrl-C can stop them):
:class:`teleskill.robots.ur_rtde_robot.UR3Robot` runs :func:`rtde_handshake` first, so an address that
accepts but never speaks RTDE is refused within the deadline instead of hanging the process.
"""

from __future__ import annotations

import socket
import struct
import time

from teleskill.errors import ConnectionLostError

#: The RTDE port; ur_rtde 1.6's interfaces always connect here (their constructors take no port).
RTDE_PORT = 30004
#: RTDE protocol version requested (CB3.4+/e-Series).
RTDE_PROTOCOL_VERSION = 2
_RTDE_REQUEST_PROTOCOL_VERSION = ord("V")
_RTDE_GET_URCONTROL_VERSION = ord("v")
_RTDE_TEXT_MESSAGE = ord("M")
#: What the dashboard server says first.
DASHBOARD_GREETING = "Connected: Universal Robots Dashboard Server"
_MAX_REPLY = 4096


class _Conversation:
    """One TCP conversation with a single deadline for connect, send and every read."""

    def __init__(self, host: str, port: int, timeout_s: float, what: str) -> None:
        self.where = f"{host}:{port}"
        self.what = what
        self.timeout_s = timeout_s
        self.deadline = time.monotonic() + timeout_s
        try:
            self.sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as e:
            raise ConnectionLostError(
                f"{what} at {self.where} is not reachable ({e}); check the robot is on, the network cable, "
                "and robot.host and the port in your workcell file"
            ) from e
        self.buf = b""

    def __enter__(self) -> _Conversation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.sock.close()

    def send(self, data: bytes) -> None:
        try:
            self.sock.settimeout(self._left("send"))
            self.sock.sendall(data)
        except OSError as e:
            raise self._dropped(e) from e

    def _left(self, doing: str) -> float:
        left = self.deadline - time.monotonic()
        if left <= 0:
            raise self._silent(doing)
        return left

    def _silent(self, doing: str) -> ConnectionLostError:
        return ConnectionLostError(
            f"{self.where} accepted the connection but did not {doing} within {self.timeout_s:g} s, so it is not "
            f"a ready {self.what} (a wrong address or port, another device, or a controller still booting)"
        )

    def _dropped(self, e: BaseException | str) -> ConnectionLostError:
        return ConnectionLostError(f"{self.what} at {self.where} closed the connection ({e}); is it a UR controller?")

    def read(self, n: int, doing: str) -> bytes:
        """Exactly ``n`` bytes before the deadline."""
        while len(self.buf) < n:
            self._fill(doing)
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def read_line(self, doing: str) -> str:
        """One newline-terminated ASCII line (without the newline) before the deadline."""
        while b"\n" not in self.buf:
            if len(self.buf) > _MAX_REPLY:
                raise self.garbage(self.buf[:80], doing)
            self._fill(doing)
        line, self.buf = self.buf.split(b"\n", 1)
        try:
            return line.decode("ascii").strip()
        except UnicodeDecodeError:
            raise self.garbage(line[:80], doing) from None

    def _fill(self, doing: str) -> None:
        try:
            self.sock.settimeout(self._left(doing))
            chunk = self.sock.recv(_MAX_REPLY)
        except TimeoutError:
            raise self._silent(doing) from None
        except OSError as e:
            raise self._dropped(e) from e
        if not chunk:
            raise self._dropped(f"end of stream before it would {doing}")
        self.buf += chunk

    def garbage(self, got: object, doing: str) -> ConnectionLostError:
        return ConnectionLostError(
            f"{self.where} answered {got!r} when asked to {doing}: that is not a {self.what}; check robot.host "
            "and the port in your workcell file"
        )


def _rtde_package(conv: _Conversation, want: int, doing: str) -> bytes:
    """The payload of the next RTDE package of type ``want`` (text messages in between are skipped)."""
    while True:
        size, kind = struct.unpack(">HB", conv.read(3, doing))
        if size < 3 or size > _MAX_REPLY:
            raise conv.garbage(f"an RTDE header of size {size}", doing)
        payload = conv.read(size - 3, doing)
        if kind == want:
            return payload
        if kind != _RTDE_TEXT_MESSAGE:
            raise conv.garbage(f"RTDE package type {kind}", doing)


def rtde_handshake(host: str, port: int = RTDE_PORT, timeout_s: float = 1.0) -> str:
    """Negotiate the RTDE protocol version and read the controller version within ``timeout_s`` [s].

    Returns:
        The controller version, e.g. ``"URControl 5.11.1.108318"``.
    """
    with _Conversation(host, port, timeout_s, "RTDE server of a UR controller") as conv:
        doing = "answer the RTDE protocol-version request"
        conv.send(struct.pack(">HBH", 5, _RTDE_REQUEST_PROTOCOL_VERSION, RTDE_PROTOCOL_VERSION))
        payload = _rtde_package(conv, _RTDE_REQUEST_PROTOCOL_VERSION, doing)
        if len(payload) != 1:
            raise conv.garbage(payload, doing)
        if payload[0] != 1:
            raise ConnectionLostError(
                f"the UR controller at {conv.where} refused RTDE protocol version {RTDE_PROTOCOL_VERSION}; "
                "update the controller software (CB3 3.4 or later, or e-Series)"
            )
        doing = "answer the RTDE controller-version request"
        conv.send(struct.pack(">HB", 3, _RTDE_GET_URCONTROL_VERSION))
        payload = _rtde_package(conv, _RTDE_GET_URCONTROL_VERSION, doing)
        if len(payload) != 16:
            raise conv.garbage(payload, doing)
        major, minor, bugfix, build = struct.unpack(">IIII", payload)
        return f"URControl {major}.{minor}.{bugfix}.{build}"


def dashboard_greeting(host: str, port: int = 29999, timeout_s: float = 1.0) -> str:
    """Read the dashboard server's greeting within ``timeout_s`` [s]; returns it."""
    with _Conversation(host, port, timeout_s, "UR dashboard server") as conv:
        doing = "send the dashboard server's greeting"
        line = conv.read_line(doing)
        if not line.startswith(DASHBOARD_GREETING):
            raise conv.garbage(line[:80], doing)
        return line


def robotiq_reply(host: str, port: int = 63352, timeout_s: float = 1.0) -> str:
    """Ask the Robotiq URCap socket ``GET ACT`` within ``timeout_s`` [s]; returns the reply (``ACT 0|1``)."""
    with _Conversation(host, port, timeout_s, "Robotiq URCap gripper socket") as conv:
        doing = "answer 'GET ACT'"
        conv.send(b"GET ACT\n")
        line = conv.read_line(doing)
        parts = line.split()
        if len(parts) != 2 or parts[0] != "ACT" or not parts[1].isdigit():
            raise conv.garbage(line[:80], doing)
        return line

"""A keyboard stand-in for the VIVE controller, for a desk without VR.

A terminal reports key presses but no key releases, so a press counts as *held* for ``hold_s``
(the terminal's auto-repeat keeps a held key alive after its initial repeat delay). Motion keys
command a TCP velocity in the **robot base frame**; the device rotates it into the tracking frame
with the inverse of the VR calibration, so the teleop step's calibration maps it back and the arm
moves the way the key says. The controller orientation is held so the tool keeps the current mode's
reference orientation.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import tty
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO

import numpy as np
from scipy.spatial.transform import Rotation

from teleskill.config import Config, num
from teleskill.devices.base import ControllerSample, Device
from teleskill.devices.keymap import KEY_HELP  # noqa: F401 - re-exported: the key bindings
from teleskill.errors import ConnectionLostError
from teleskill.geometry.frames import VRCalibration

#: key -> unit direction in the robot base frame.
MOVE_KEYS: dict[str, tuple[float, float, float]] = {
    "w": (1.0, 0.0, 0.0),
    "s": (-1.0, 0.0, 0.0),
    "a": (0.0, 1.0, 0.0),
    "d": (0.0, -1.0, 0.0),
    "r": (0.0, 0.0, 1.0),
    "f": (0.0, 0.0, -1.0),
}


@dataclass
class KeyboardConfig(Config):
    """Keyboard device settings.

    Attributes:
        speed: TCP speed of a motion key [m/s].
        hold_s: how long one key press counts as held [s].
        long_press_s: how long ``x`` holds the menu button [s] (>= 3 s: a discard).
        forward_rpy_deg: tool orientation held in the forward mode, ``R = Rz(z) Ry(y) Rx(x)`` [deg].
        downward_rpy_deg: the same for the downward mode [deg].
        calibration_a: VR calibration ``A`` (3x3), as in the workcell file's ``[vr]`` section.
        calibration_b: VR calibration ``B`` (3x3).
    """

    speed: float = num(0.05, gt=0.0, le=1.0)
    hold_s: float = num(0.25, gt=0.0, le=10.0)
    long_press_s: float = num(3.2, gt=0.0, le=60.0)
    forward_rpy_deg: tuple[float, float, float] = num((90.0, 0.0, 90.0), ge=-360.0, le=360.0)
    downward_rpy_deg: tuple[float, float, float] = num((180.0, 0.0, 90.0), ge=-360.0, le=360.0)
    calibration_a: list[list[float]] = num(VRCalibration().A, ge=-1.0, le=1.0)
    calibration_b: list[list[float]] = num(VRCalibration().B, ge=-1.0, le=1.0)


class TerminalKeySource:
    """Non-blocking key reader on a terminal in cbreak mode (restored by :meth:`close`)."""

    def __init__(self, stream: IO[str] | None = None) -> None:
        self._stream = stream or sys.stdin
        self._fd: int | None = None
        self._saved: list | None = None

    def open(self) -> None:
        fd = self._stream.fileno()
        if not os.isatty(fd):
            raise ConnectionLostError(
                "the keyboard device needs an interactive terminal (stdin is not a TTY); "
                "run the command in a terminal, or use --device replay with a recorded trace"
            )
        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        self._fd = fd

    def __call__(self) -> str:
        if self._fd is None:
            return ""
        out = []
        while select.select([self._fd], [], [], 0.0)[0]:
            chunk = os.read(self._fd, 64)
            if not chunk:
                break
            out.append(chunk.decode("utf-8", errors="ignore"))
        return "".join(out)

    def close(self) -> None:
        if self._fd is not None and self._saved is not None:
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
        self._fd = None


class KeyboardDevice(Device):
    """Keys -> :class:`ControllerSample` (tracking frame), see :data:`KEY_HELP`.

    Args:
        config: speeds, hold times, mode orientations and the VR calibration.
        key_source: callable returning the characters typed since its last call, never blocking
            (default: :class:`TerminalKeySource` on stdin).
        bell: stream the haptic bell is written to (default stderr).
    """

    def __init__(
        self,
        config: KeyboardConfig | None = None,
        key_source: Callable[[], str] | None = None,
        bell: IO[str] | None = None,
    ) -> None:
        self.config = config or KeyboardConfig()
        self._calib = VRCalibration(self.config.calibration_a, self.config.calibration_b)
        self._terminal = TerminalKeySource() if key_source is None else None
        self._source = key_source if key_source is not None else self._terminal
        self._bell = bell
        self._deadman = False
        self._mode = "forward"
        self._move_until: dict[str, float] = {}
        self._grip_until = -np.inf
        self._menu_until = -np.inf
        self._pad_until = -np.inf
        self._pad_y = 0.0
        cfg = self.config
        self._tool_quat = {
            "forward": Rotation.from_euler("xyz", cfg.forward_rpy_deg, degrees=True).as_quat(),
            "downward": Rotation.from_euler("xyz", cfg.downward_rpy_deg, degrees=True).as_quat(),
        }

    def connect(self) -> None:
        if self._terminal is not None:
            self._terminal.open()

    def close(self) -> None:
        if self._terminal is not None:
            self._terminal.close()

    def _handle(self, key: str, now: float) -> None:
        cfg = self.config
        if key == " ":
            self._deadman = not self._deadman
        elif key in MOVE_KEYS:
            self._move_until[key] = now + cfg.hold_s
        elif key == "g":
            self._grip_until = now + cfg.hold_s
        elif key in ("1", "2"):
            self._mode = "forward" if key == "1" else "downward"
            self._pad_y = 1.0 if key == "1" else -1.0
            self._pad_until = now + cfg.hold_s
        elif key == "m":
            self._menu_until = now + cfg.hold_s
        elif key == "x":
            self._menu_until = now + cfg.long_press_s

    def read(self, now: float) -> ControllerSample:
        for key in self._source().lower():
            self._handle(key, now)
        v_base = np.zeros(3)
        for key, until in self._move_until.items():
            if now < until:
                v_base += MOVE_KEYS[key]
        if np.any(v_base):
            v_base = v_base / np.linalg.norm(v_base) * self.config.speed
        pad_pressed = now < self._pad_until
        return ControllerSample(
            timestamp=now,
            linear_velocity=self._calib.from_robot_velocity(v_base),
            orientation=self._calib.from_robot_orientation(self._tool_quat[self._mode]),
            trigger=1.0 if self._deadman else 0.0,
            grip=now < self._grip_until,
            trackpad=(0.0, self._pad_y if pad_pressed else 0.0),
            trackpad_pressed=pad_pressed,
            menu=now < self._menu_until,
        )

    def haptic(self, strength: float, duration_s: float = 0.05) -> None:
        """Ring the terminal bell."""
        out = self._bell or sys.stderr
        out.write("\a")
        out.flush()

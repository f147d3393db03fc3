"""The controller sample and device interface shared by the VIVE, keyboard, replay and simulated operator.

A :class:`ControllerSample` is *raw device data in the device's tracking frame* (for the VIVE: OpenVR's
standing universe, y up). The mapping to the robot base frame is a calibration applied by the teleop
step (:mod:`teleskill.geometry.frames`), so every device, the simulated operator included, passes
through the same path: frame mapping -> constraints -> IK -> ``speed_j``.

Button semantics (paper section II-B and the authors' code):

* ``trigger`` (analog 0..1): dead-man / clutch; motion and recording only while held (> threshold);
* ``grip``: pressed state; the gripper toggles on *release*;
* ``trackpad`` (x, y) in [-1, 1] and ``trackpad_pressed``: press with |x| < 0.3 and y > 0.6 selects
  ``forward``, y < -0.6 selects ``downward``;
* ``menu``: pressed state; a short press saves the episode and resets, held >= 3 s discards and resets.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np


@dataclass
class ControllerSample:
    """One controller reading, in the device's tracking frame.

    Attributes:
        timestamp: time the sample was taken [s] (same clock as the control loop's ``now``).
        linear_velocity: controller linear velocity [m/s] (3,), tracking frame (OpenVR ``vVelocity``).
        orientation: controller orientation, quaternion xyzw (4,), tracking frame.
        position: controller position [m] (3,), tracking frame (informational).
        trigger: analog trigger value 0..1.
        grip: grip button held.
        trackpad: trackpad touch position (x, y), each in [-1, 1].
        trackpad_pressed: trackpad clicked.
        menu: menu button held.
        tracking_valid: False when the device lost tracking (the teleop step then holds).
    """

    timestamp: float
    linear_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    orientation: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    trigger: float = 0.0
    grip: bool = False
    trackpad: tuple[float, float] = (0.0, 0.0)
    trackpad_pressed: bool = False
    menu: bool = False
    tracking_valid: bool = True

    def to_dict(self) -> dict:
        """A JSON-friendly dict (the schema of recorded controller traces)."""
        return {
            "timestamp": float(self.timestamp),
            "linear_velocity": [float(v) for v in self.linear_velocity],
            "orientation": [float(v) for v in self.orientation],
            "position": [float(v) for v in self.position],
            "trigger": float(self.trigger),
            "grip": bool(self.grip),
            "trackpad": [float(self.trackpad[0]), float(self.trackpad[1])],
            "trackpad_pressed": bool(self.trackpad_pressed),
            "menu": bool(self.menu),
            "tracking_valid": bool(self.tracking_valid),
        }

    @classmethod
    def from_dict(cls, d: dict) -> ControllerSample:
        return cls(
            timestamp=float(d["timestamp"]),
            linear_velocity=np.asarray(d["linear_velocity"], dtype=float),
            orientation=np.asarray(d["orientation"], dtype=float),
            position=np.asarray(d.get("position", [0.0, 0.0, 0.0]), dtype=float),
            trigger=float(d["trigger"]),
            grip=bool(d["grip"]),
            trackpad=(float(d["trackpad"][0]), float(d["trackpad"][1])),
            trackpad_pressed=bool(d["trackpad_pressed"]),
            menu=bool(d["menu"]),
            tracking_valid=bool(d.get("tracking_valid", True)),
        )


class Device(abc.ABC):
    """An operator input device. The teleop loop never knows which one it drives.

    Attributes:
        finished: True once a device with a scripted end (a replayed trace, the simulated operator) has
            nothing more to do; a live device never finishes.
    """

    finished: bool = False

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the device; raise :class:`teleskill.errors.ConnectionLostError` with a clear message."""

    @abc.abstractmethod
    def read(self, now: float) -> ControllerSample:
        """The latest sample at loop time ``now`` [s]. Never blocks for long; never raises for
        a lost stream: it returns a sample with ``tracking_valid=False`` or an old ``timestamp``."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release the device (idempotent)."""

    def haptic(self, strength: float, duration_s: float = 0.05) -> None:  # noqa: B027 - optional
        """Alert the operator (VIVE: ``triggerHapticPulse``; keyboard: terminal bell). Optional."""

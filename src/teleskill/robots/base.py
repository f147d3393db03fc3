"""The robot interface every layer above the drivers uses, real or simulated.

Timing model: the caller runs a fixed-rate control loop. Each tick it reads :meth:`Robot.state`,
sends one :meth:`Robot.speed_j` command (held until the next one, like RTDE ``speedJ``) and calls
:meth:`Robot.sync`, which waits for the next control tick. On the real arm ``sync`` paces against
the wall clock; in the simulator it advances the physics by exactly one control period (as fast as
the CPU allows), so the same loop runs unchanged on both.

Fail-safe contract: implementations never leave the arm moving on error. Any exception inside
``speed_j``/``move_j``/``sync`` must first command zero velocity (``stop``) and then raise a
:class:`teleskill.errors.TeleskillError` subclass with a clear message.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from teleskill.spaces import MODES, STATE_DIM, mode_one_hot


@dataclass
class RobotState:
    """One proprioceptive sample.

    Attributes:
        q: joint angles [rad], shape (6,).
        tcp_pos: TCP position in the base frame [m], shape (3,).
        tcp_quat: TCP orientation in the base frame, quaternion xyzw, shape (4,).
        gripper: opening normalised 0 = closed .. 1 = open (85 mm on the 2F-85).
        mode: configuration mode, ``"forward"`` or ``"downward"``.
        timestamp: time of the sample [s] (wall clock on hardware, simulation time in the sim).
        qd: measured joint velocities [rad/s], shape (6,).
    """

    q: np.ndarray
    tcp_pos: np.ndarray
    tcp_quat: np.ndarray
    gripper: float
    mode: str
    timestamp: float
    qd: np.ndarray = field(default_factory=lambda: np.zeros(6))

    def vector(self) -> np.ndarray:
        """The paper's 16-d state vector (see :mod:`teleskill.spaces`)."""
        v = np.empty(STATE_DIM)
        v[0:6] = self.q
        v[6:9] = self.tcp_pos
        v[9:13] = self.tcp_quat
        v[13] = self.gripper
        v[14:16] = mode_one_hot(self.mode)
        return v


class Robot(abc.ABC):
    """A 6-joint arm with a parallel gripper, commanded in joint velocity.

    Subclasses: :class:`teleskill.sim.robot.SimRobot`, :class:`teleskill.robots.ur_rtde_robot.UR3Robot`.
    """

    #: control period [s] of :meth:`sync` (e.g. 1/30 for the 30 Hz teleop loop).
    control_period_s: float = 1.0 / 30.0
    #: an emergency stop is latched (the simulator's safety monitor); a robot without one never latches.
    estopped: bool = False
    #: the latched stop's event (``kind``, ``time`` [s], ``detail``), or None.
    estop_reason: Any = None

    def __init__(self) -> None:
        self._mode = "forward"

    # -- lifecycle -------------------------------------------------------------------------------
    @abc.abstractmethod
    def connect(self) -> None:
        """Open the connection (idempotent). Raises ConnectionLostError with a clear message."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop the arm and release the connection (idempotent, never raises)."""

    @property
    @abc.abstractmethod
    def is_connected(self) -> bool:
        """Whether commands can be sent."""

    # -- sensing ---------------------------------------------------------------------------------
    @abc.abstractmethod
    def state(self) -> RobotState:
        """The latest proprioceptive state."""

    # -- commands --------------------------------------------------------------------------------
    @abc.abstractmethod
    def speed_j(self, qd: np.ndarray, accel: float = 1.2) -> None:
        """Command joint velocities ``qd`` [rad/s] (6,), with joint acceleration ``accel`` [rad/s^2].

        The command is held until the next call (like RTDE ``speedJ``); implementations replace a
        command older than their timeout by zero velocity. Non-finite input -> zero velocity.
        """

    @abc.abstractmethod
    def move_j(self, q: np.ndarray, speed: float = 1.05, accel: float = 1.4) -> None:
        """Blocking joint-space move to ``q`` [rad] (6,), used for mode switches and resets."""

    @abc.abstractmethod
    def set_gripper(self, opening: float) -> None:
        """Gripper target, normalised 0 = closed .. 1 = open. Non-blocking."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Zero joint velocity now (``speedStop``). Never raises."""

    @abc.abstractmethod
    def sync(self) -> None:
        """Wait for the next control tick (wall clock on hardware, one physics period in sim)."""

    # -- configuration mode (a software label, set after the mode's base pose is reached) ----------
    @property
    def mode(self) -> str:
        return self._mode

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"unknown configuration mode {mode!r}; expected one of {MODES}")
        self._mode = mode

    def __enter__(self) -> Robot:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

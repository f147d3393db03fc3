"""One control tick, written once: apply a command to a :class:`~teleskill.robots.base.Robot`, stamp a step.

Every loop that drives the arm (teleoperation, the shared-autonomy rollout, episode replay, the Gymnasium
env, the console demo) does the same thing each tick::

    if the command asks for the other configuration mode:
        stop, move_j to that mode's base joint pose (ModeToJoint), label the robot with the mode
    else:
        speed_j(qd)                                       (joint velocities [rad/s], held until the next)
    set_gripper(target)                                   (when the command has one)
    ... robot.sync()                                      (wait for the next tick; the caller does it)

:func:`apply_command` is that tick; :class:`StepClock` gives recorded steps their strictly increasing
wall-clock timestamps.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from teleskill.constraints import mode_base_joints
from teleskill.robots.base import Robot

#: joint speed [rad/s] and acceleration [rad/s^2] of a mode switch's ``move_j`` (the Robot defaults).
SWITCH_SPEED = 1.05
SWITCH_ACCEL = 1.4


def switch_mode(robot: Robot, mode: str, speed: float = SWITCH_SPEED, accel: float = SWITCH_ACCEL) -> None:
    """ModeToJoint: stop, ``move_j`` to ``mode``'s base joint pose [rad], then label the robot with ``mode``."""
    robot.stop()
    robot.move_j(np.asarray(mode_base_joints(mode), dtype=float), speed, accel)
    robot.set_mode(mode)


def apply_command(
    robot: Robot,
    qd: npt.ArrayLike,
    gripper: float | None = None,
    mode_request: str | None = None,
    *,
    move_speed: float = SWITCH_SPEED,
    move_accel: float = SWITCH_ACCEL,
) -> bool:
    """Apply one tick's command to ``robot`` (see the module docstring); the caller then calls ``sync``.

    Args:
        robot: the arm.
        qd: joint velocities [rad/s] (6,), ignored when the mode switches.
        gripper: gripper target, 0 = closed .. 1 = open, or None to leave the gripper alone.
        mode_request: ``"forward"`` / ``"downward"`` to switch configuration mode (a no-op request for
            the current mode is ignored), or None.
        move_speed, move_accel: joint speed [rad/s] / acceleration [rad/s^2] of the switch's ``move_j``.

    Returns:
        True when the robot switched mode (``move_j`` to the mode's base pose) instead of ``speed_j``.
    """
    switched = mode_request is not None and mode_request != robot.mode
    if switched:
        switch_mode(robot, mode_request, move_speed, move_accel)
    else:
        robot.speed_j(np.asarray(qd, dtype=float))
    if gripper is not None:
        robot.set_gripper(float(gripper))
    return switched


class StepClock:
    """Strictly increasing wall-clock timestamps [s] for recorded steps (the repository requires them).

    Args:
        clock: the wall clock [s].
    """

    def __init__(self, clock: Callable[[], float] = time.time) -> None:
        self.clock = clock
        self.last = -math.inf

    def __call__(self) -> float:
        """The clock's time, nudged just past the previous stamp when the clock did not advance."""
        ts = float(self.clock())
        if ts <= self.last:
            ts = math.nextafter(self.last, math.inf)
        self.last = ts
        return ts

"""Safe engagement: never start teleoperation or autonomous execution far from where the robot is.

Like GELLO, :func:`check_engage` refuses to engage when any joint of the commanded start differs from
the robot's measured joints by more than a margin (default 0.8 rad); :func:`ramp_to` then brings the
arm there in small joint steps (default 0.01 rad per control tick) through the ordinary
``speed_j``/``sync`` loop, so it works unchanged on :class:`teleskill.sim.robot.SimRobot` and
:class:`teleskill.robots.ur_rtde_robot.UR3Robot` (``Robot.move_j`` is the other way there).
Joint differences are not wrapped: a 2*pi difference on a multi-turn joint is real motion.
"""

from __future__ import annotations

import math

import numpy as np

from teleskill.errors import SafetyStop
from teleskill.robots.base import Robot

#: GELLO's engage margin [rad].
DEFAULT_MARGIN_RAD = 0.8
#: GELLO's ramp step [rad per tick].
DEFAULT_STEP_RAD = 0.01


def joint_mismatch(q_robot: np.ndarray, q_start: np.ndarray) -> np.ndarray:
    """Absolute per-joint difference ``|q_start - q_robot|`` [rad], shape (6,)."""
    a = np.asarray(q_robot, dtype=float).reshape(-1)
    b = np.asarray(q_start, dtype=float).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"joint vectors differ in length: robot {a.shape}, start {b.shape}")
    return np.abs(b - a)


def check_engage(q_robot: np.ndarray, q_start: np.ndarray, margin_rad: float = DEFAULT_MARGIN_RAD) -> None:
    """Raise :class:`teleskill.errors.SafetyStop` when any joint differs by more than ``margin_rad``.

    Args:
        q_robot: measured joint angles [rad], shape (6,).
        q_start: joint angles the operator or policy would start from [rad], shape (6,).
        margin_rad: largest accepted difference per joint [rad].
    """
    diff = joint_mismatch(q_robot, q_start)
    if not np.all(np.isfinite(diff)):
        raise SafetyStop(f"cannot engage: non-finite joint angles (robot {np.asarray(q_robot).tolist()})")
    worst = int(np.argmax(diff))
    if diff[worst] > margin_rad:
        raise SafetyStop(
            f"refusing to engage: joint {worst} is {diff[worst]:.2f} rad from the commanded start "
            f"(margin {margin_rad:.2f} rad). Bring the arm there first with "
            "teleskill.robots.engage.ramp_to(robot, q_start) or robot.move_j(q_start)"
        )


def ramp_to(
    robot: Robot,
    q_target: np.ndarray,
    step_rad: float = DEFAULT_STEP_RAD,
    tol_rad: float = 1e-3,
    max_ticks: int | None = None,
) -> int:
    """Drive ``robot`` to ``q_target`` [rad] (6,) moving each joint at most ``step_rad`` per tick.

    Each tick commands ``qd = clip(q_target - q, +-step_rad) / robot.control_period_s`` and calls
    ``robot.sync()``; the arm is stopped on arrival and on any exception (Ctrl-C included).

    Returns:
        The number of ticks used. Raises SafetyStop when not there after ``max_ticks`` ticks
        (default: three times the ideal count plus 30).
    """
    target = np.asarray(q_target, dtype=float).reshape(-1)
    if target.shape != (6,) or not np.all(np.isfinite(target)):
        raise ValueError(f"ramp_to needs 6 finite joint angles [rad], got {target.tolist()}")
    if step_rad <= 0:
        raise ValueError(f"step_rad must be > 0, got {step_rad}")
    if max_ticks is None:
        span = float(np.max(np.abs(target - robot.state().q)))
        max_ticks = 3 * math.ceil(span / step_rad) + 30
    try:
        for tick in range(max_ticks + 1):
            err = target - robot.state().q
            if float(np.max(np.abs(err))) <= tol_rad:
                robot.speed_j(np.zeros(6))
                return tick
            robot.speed_j(np.clip(err, -step_rad, step_rad) / robot.control_period_s)
            robot.sync()
    except BaseException:
        robot.stop()
        raise
    robot.stop()
    raise SafetyStop(
        f"ramp to {np.round(target, 3).tolist()} rad did not arrive within {max_ticks} ticks "
        f"(still {float(np.max(np.abs(err))):.3f} rad away); check for an obstacle or a joint limit"
    )

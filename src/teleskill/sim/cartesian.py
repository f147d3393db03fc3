"""Resolved-rate Cartesian motion of the simulated TCP, for scripted motions in tests and benchmarks.

``qd = J^+ [k (p_goal - p); k_r axis_angle(R_goal R^T)]`` with the MuJoCo TCP-site Jacobian (base frame),
damped least squares, clipped to linear/angular speed limits. Not the teleop path (that is
``teleskill.teleop``); this only needs the simulator.
"""

from __future__ import annotations

import mujoco
import numpy as np

from teleskill.sim.robot import SimRobot

#: rotation matrix of the forward configuration's tool (tool z = base +x, tool x = base +y).
R_FORWARD = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: rotation matrix of the downward configuration's tool (tool z = base -z, tool x = base +y).
R_DOWNWARD = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def rot_x(angle: float) -> np.ndarray:
    """Rotation about the base x axis by ``angle`` [rad], (3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_error(r_goal: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Axis-angle vector [rad] (3,) of ``r_goal r^T`` (base frame)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, (r_goal @ r.T).reshape(9))
    if q[0] < 0:
        q = -q
    s = np.linalg.norm(q[1:])
    if s < 1e-12:
        return np.zeros(3)
    return q[1:] / s * 2.0 * np.arctan2(s, q[0])


def tcp_velocity_to_qd(robot: SimRobot, v: np.ndarray, w: np.ndarray, damping: float = 1e-3) -> np.ndarray:
    """Joint velocities [rad/s] (6,) that give TCP linear velocity ``v`` [m/s] and angular ``w`` [rad/s]."""
    jp, jr = np.zeros((3, robot.model.nv)), np.zeros((3, robot.model.nv))
    mujoco.mj_jacSite(robot.model, robot.data, jp, jr, robot._tcp)
    j = np.vstack([jp[:, robot._dadr], jr[:, robot._dadr]])
    return j.T @ np.linalg.solve(j @ j.T + damping * np.eye(6), np.concatenate([v, w]))


def move_tcp(
    robot: SimRobot,
    pos: np.ndarray,
    rot: np.ndarray,
    max_speed: float = 0.15,
    max_ang_speed: float = 1.0,
    tol: float = 2e-3,
    timeout_s: float = 6.0,
) -> bool:
    """Drive the TCP to ``pos`` [m] with orientation ``rot`` (3, 3), one ``speed_j`` per control period.

    Returns:
        True when reached within ``tol`` [m] (and ~0.02 rad), False on timeout or e-stop.
    """
    t_end = robot.data.time + timeout_s
    while robot.data.time < t_end and not robot.estopped:
        p, r = robot.tcp_pose()
        dp, dr = np.asarray(pos) - p, rotation_error(rot, r)
        if np.linalg.norm(dp) < tol and np.linalg.norm(dr) < 0.02:
            robot.speed_j(np.zeros(6), accel=4.0)
            robot.sync()
            return True
        v = 4.0 * dp
        v *= min(1.0, max_speed / max(np.linalg.norm(v), 1e-12))
        w = 4.0 * dr
        w *= min(1.0, max_ang_speed / max(np.linalg.norm(w), 1e-12))
        robot.speed_j(tcp_velocity_to_qd(robot, v, w), accel=4.0)
        robot.sync()
    robot.speed_j(np.zeros(6), accel=4.0)
    return False


def wait(robot: SimRobot, seconds: float) -> None:
    """Hold still (zero velocity) for ``seconds`` of simulation time."""
    for _ in range(round(seconds / robot.control_period_s)):
        robot.speed_j(np.zeros(6), accel=4.0)
        robot.sync()

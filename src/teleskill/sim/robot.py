"""SimRobot: the simulated UR3 + gripper behind the :class:`teleskill.robots.base.Robot` interface.

Control model (per physics substep ``dt``): the commanded joint velocity ``qd_cmd`` ramps toward the
``speed_j`` target at most ``accel * dt`` per joint (like RTDE ``speedJ``), a joint reference integrates
it (``q_ref += qd_cmd dt``, kept within ``max_tracking_error_rad`` of ``q``), and stiff servos apply
``kp (q_ref - q) + kv (qd_cmd - qd)`` with gravity compensated. One :meth:`SimRobot.sync` is exactly
``n`` substeps (one control period). A safety event latches an emergency stop: the reference freezes at
the current joints, velocity zero, and ``speed_j`` is ignored until the workcell resets.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from teleskill.errors import SafetyStop
from teleskill.geometry.rotations import matrix_to_quat
from teleskill.kinematics.ur_params import UR_PARAMS
from teleskill.robots.base import Robot, RobotState
from teleskill.sim.config import SimConfig
from teleskill.sim.gripper import FINGER_JOINTS, GRIPPER_ACTUATORS, TCP_SITE
from teleskill.sim.safety import SafetyEvent, SafetyMonitor
from teleskill.sim.ur3_mjcf import JOINT_NAMES

#: deceleration used by :meth:`SimRobot.stop` [rad/s^2].
STOP_DECEL = 10.0


class SimRobot(Robot):
    """The simulated arm. Built by :class:`teleskill.sim.workcell.SimWorkcell`; use ``workcell.robot``.

    Args:
        model, data: the compiled workcell and its state.
        cfg: simulator settings.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, cfg: SimConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.params = UR_PARAMS["ur3"]
        self.qd_max = np.array(self.params.qd_max)
        self._connected = True
        #: called before every physics substep with the MuJoCo data (disturbances).
        self.substep_hooks: list[Callable[[mujoco.MjData], None]] = []
        #: called after every control period (task progress).
        self.tick_hooks: list[Callable[[], None]] = []
        self.bind(model, data)

    # -- wiring -----------------------------------------------------------------------------------
    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Attach to a (new) compiled scene; resets the controller state and the e-stop."""
        self.model, self.data = model, data
        jids = [model.joint(n).id for n in JOINT_NAMES]
        self._qadr = np.array([model.jnt_qposadr[j] for j in jids])
        self._dadr = np.array([model.jnt_dofadr[j] for j in jids])
        self._act = np.array([model.actuator(f"{n}_servo").id for n in JOINT_NAMES])
        self._grip_act = np.array([model.actuator(n).id for n in GRIPPER_ACTUATORS])
        self._finger_qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in FINGER_JOINTS])
        self._finger_dadr = np.array([model.jnt_dofadr[model.joint(n).id] for n in FINGER_JOINTS])
        self._tcp = model.site(TCP_SITE).id
        self._kv_over_kp = self.cfg.arm.kv / self.cfg.arm.kp
        self.n_substeps = max(1, round(self.cfg.control_period_s / self.cfg.timestep_s))
        self.control_period_s = self.cfg.control_period_s
        self.dt = float(model.opt.timestep)
        limits = np.array([model.jnt_range[j] for j in jids])
        self.q_limits = limits
        self.monitor = SafetyMonitor(model, self._qadr, self._dadr, limits, self.qd_max, self.cfg.safety)
        self.reset_controller()

    def reset_controller(self) -> None:
        """Hold the current joints and gripper opening; clear the e-stop and the safety history."""
        self._q_ref = self.data.qpos[self._qadr].copy()
        self._qd_cmd = np.zeros(6)
        self._qd_target = np.zeros(6)
        self._accel = 1.2
        self._last_cmd_time = float(self.data.time)
        half = self.cfg.gripper.stroke_m / 2
        self._grip_ref = float(np.clip(self.data.qpos[self._finger_qadr[1]], 0.0, half))
        self._grip_target = self._grip_ref
        self._estop: SafetyEvent | None = None
        self._profile: tuple | None = None
        self.events: list[SafetyEvent] = []
        self.monitor.reset()
        self._write_ctrl()

    def set_joints(self, q: np.ndarray, gripper: float) -> None:
        """Place the arm at ``q`` [rad] (6,) and the fingers at opening ``gripper`` (0..1) at rest (reset only)."""
        self.data.qpos[self._qadr] = q
        self.data.qvel[self._dadr] = 0.0
        half = self.cfg.gripper.stroke_m / 2
        self.data.qpos[self._finger_qadr] = float(np.clip(gripper, 0.0, 1.0)) * half
        self.data.qvel[self._finger_dadr] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self.reset_controller()

    # -- lifecycle ----------------------------------------------------------------------------------
    def connect(self) -> None:
        self._connected = True

    def close(self) -> None:
        self.stop()
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    # -- sensing ------------------------------------------------------------------------------------
    def state(self) -> RobotState:
        d = self.data
        return RobotState(
            q=d.qpos[self._qadr].copy(),
            tcp_pos=d.site_xpos[self._tcp].copy(),
            tcp_quat=matrix_to_quat(d.site_xmat[self._tcp].reshape(3, 3)),
            gripper=self.gripper_opening(),
            mode=self.mode,
            timestamp=float(d.time),
            qd=d.qvel[self._dadr].copy(),
        )

    def gripper_opening(self) -> float:
        """Measured pad gap normalised by the stroke, 0 = closed .. 1 = open."""
        gap = float(np.sum(self.data.qpos[self._finger_qadr]))
        return float(np.clip(gap / self.cfg.gripper.stroke_m, 0.0, 1.0))

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position [m] (3,) and rotation matrix (3, 3) in the base frame."""
        return self.data.site_xpos[self._tcp].copy(), self.data.site_xmat[self._tcp].reshape(3, 3).copy()

    @property
    def estopped(self) -> bool:
        """Whether an emergency stop is latched (cleared by the workcell's reset)."""
        return self._estop is not None

    @property
    def estop_reason(self) -> SafetyEvent | None:
        """The event that latched the emergency stop, or None."""
        return self._estop

    # -- commands -----------------------------------------------------------------------------------
    def speed_j(self, qd: np.ndarray, accel: float = 1.2) -> None:
        if self._estop is not None:
            return
        qd = np.asarray(qd, dtype=float).reshape(-1)
        if qd.shape != (6,) or not np.all(np.isfinite(qd)):
            qd = np.zeros(6)
        self._qd_target = np.clip(qd, -self.qd_max, self.qd_max)
        self._accel = float(accel) if np.isfinite(accel) and accel > 0 else 1.2
        self._last_cmd_time = float(self.data.time)

    def set_gripper(self, opening: float) -> None:
        if not np.isfinite(opening):
            return
        self._grip_target = float(np.clip(opening, 0.0, 1.0)) * self.cfg.gripper.stroke_m / 2

    def stop(self) -> None:
        self._qd_target = np.zeros(6)
        self._accel = max(self._accel, STOP_DECEL)

    def move_j(self, q: np.ndarray, speed: float = 1.05, accel: float = 1.4) -> None:
        """Blocking synchronised trapezoidal joint move to ``q`` [rad] (6,) in whole control periods.

        Raises:
            SafetyStop: the target is non-finite or outside the joint limits (the arm holds still), or an
                emergency stop latched during the move (the arm is stopped).
        """
        q = np.asarray(q, dtype=float).reshape(-1)
        self.stop()
        if self._estop is not None:
            raise SafetyStop(f"move_j refused: emergency stop latched ({self._estop.detail}); reset the workcell")
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise SafetyStop("move_j refused: the target joints are not 6 finite numbers; the arm holds still")
        if np.any(q < self.q_limits[:, 0]) or np.any(q > self.q_limits[:, 1]):
            raise SafetyStop("move_j refused: the target is outside the UR3 joint limits; the arm holds still")
        while np.any(np.abs(self._qd_cmd) > 1e-9):  # finish braking any running speed_j motion
            self.sync()
            self._check_estop("move_j")
        q0 = self._q_ref.copy()
        delta = q - q0
        span = float(np.max(np.abs(delta)))
        if span > 1e-9:
            v = min(speed, float(np.min(self.qd_max))) / span  # path parameter s in 0..1
            a = accel / span
            t_acc = v / a
            if v * t_acc > 1.0:  # triangle profile
                t_acc = (1.0 / a) ** 0.5
                v = a * t_acc
            t_total = 2 * t_acc + (1.0 - v * t_acc) / v
            t0 = float(self.data.time)

            def profile(t: float) -> tuple[float, float]:
                if t <= 0:
                    return 0.0, 0.0
                if t >= t_total:
                    return 1.0, 0.0
                if t < t_acc:
                    return 0.5 * a * t * t, a * t
                if t > t_total - t_acc:
                    r = t_total - t
                    return 1.0 - 0.5 * a * r * r, a * r
                return 0.5 * a * t_acc * t_acc + v * (t - t_acc), v

            self._profile = (q0, delta, t0, profile)
            while float(self.data.time) - t0 < t_total:
                self._step_period()
                self._check_estop("move_j")
            self._profile = None
        self._q_ref = q.copy()
        self._qd_cmd[:] = 0.0
        self._qd_target[:] = 0.0
        for _ in range(round(0.5 / self.control_period_s)):  # settle
            if np.max(np.abs(self.data.qpos[self._qadr] - q)) < 1e-3:
                break
            self._step_period()
            self._check_estop("move_j")

    def _check_estop(self, what: str) -> None:
        if self._estop is not None:
            raise SafetyStop(f"{what} stopped: {self._estop.kind} ({self._estop.detail}); reset the workcell")

    # -- stepping -----------------------------------------------------------------------------------
    def sync(self) -> None:
        """Advance the physics by exactly one control period (``n_substeps`` physics steps)."""
        self._step_period()

    def _write_ctrl(self) -> None:
        self.data.ctrl[self._act] = self._q_ref + self._kv_over_kp * self._qd_cmd
        self.data.ctrl[self._grip_act] = self._grip_ref

    def _latch(self, event: SafetyEvent) -> None:
        self._estop = event
        self._q_ref = self.data.qpos[self._qadr].copy()
        self._qd_cmd[:] = 0.0
        self._qd_target[:] = 0.0
        self._profile = None

    def _step_period(self) -> None:
        m, d = self.model, self.data
        dt = self.dt
        grip_step = self.cfg.gripper.speed_m_s / 2 * dt
        lim = self.cfg.arm.max_tracking_error_rad
        if float(d.time) - self._last_cmd_time > self.cfg.arm.command_timeout_s:
            self._qd_target[:] = 0.0
        for _ in range(self.n_substeps):
            if self._estop is None:
                if self._profile is not None:
                    q0, delta, t0, profile = self._profile
                    s, sd = profile(float(d.time) + dt - t0)
                    self._q_ref = q0 + s * delta
                    self._qd_cmd = sd * delta
                else:
                    step = self._accel * dt
                    self._qd_cmd += np.clip(self._qd_target - self._qd_cmd, -step, step)
                    q = d.qpos[self._qadr]
                    self._q_ref = np.clip(self._q_ref + self._qd_cmd * dt, q - lim, q + lim)
            self._grip_ref += float(np.clip(self._grip_target - self._grip_ref, -grip_step, grip_step))
            self._write_ctrl()
            for hook in self.substep_hooks:
                hook(d)
            mujoco.mj_step(m, d)
            for event in self.monitor.check(d):
                self.events.append(event)
                if self._estop is None and self.monitor.is_estop(event):
                    self._latch(event)
            if not np.all(np.isfinite(d.qpos)):
                raise SafetyStop("the physics diverged (non-finite state); reset the workcell")
        mujoco.mj_kinematics(m, d)
        for hook in self.tick_hooks:
            hook()

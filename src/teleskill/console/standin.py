"""A kinematic stand-in for the MuJoCo workcell, used by the console demo when :mod:`teleskill.sim` is
not importable (or is asked for explicitly, e.g. in fast tests).

It offers the slice of the ``SimWorkcell`` API the console feeder uses: ``.robot`` (a
:class:`teleskill.robots.base.Robot` that integrates commanded joint velocities, ``q += qd * dt`` per
:meth:`~StandInRobot.sync`) and ``.render(camera, height, width)`` (a drawn side view of the arm).
There is no physics, contact or task logic here.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from teleskill.constraints import mode_base_joints
from teleskill.errors import ConnectionLostError
from teleskill.kinematics.ur_params import UR_PARAMS
from teleskill.robots.base import Robot, RobotState

#: the forward configuration's base joints [rad] (the authors' ModeToJoint, forward).
FORWARD_Q = mode_base_joints("forward")


class StandInRobot(Robot):
    """Joint-velocity integrator with the :class:`Robot` interface (ideal tracking, no dynamics).

    Attributes:
        commanded: the last commanded joint velocity [rad/s], shape (6,).
    """

    def __init__(self, q0: np.ndarray = FORWARD_Q, control_period_s: float = 1.0 / 30.0) -> None:
        super().__init__()
        self.control_period_s = control_period_s
        self._q = np.array(q0, dtype=float)
        self.commanded = np.zeros(6)
        self._gripper = 1.0
        self._t = 0.0
        self._connected = False
        self._qd_max = np.array(UR_PARAMS["ur3"].qd_max)

    def connect(self) -> None:
        self._connected = True

    def close(self) -> None:
        self.stop()
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def state(self) -> RobotState:
        return RobotState(
            q=self._q.copy(),
            tcp_pos=np.zeros(3),
            tcp_quat=np.array([0.0, 0.0, 0.0, 1.0]),
            gripper=self._gripper,
            mode=self.mode,
            timestamp=self._t,
            qd=self.commanded.copy(),
        )

    def speed_j(self, qd: np.ndarray, accel: float = 1.2) -> None:
        if not self._connected:
            self.stop()
            raise ConnectionLostError("stand-in robot is not connected; call connect() first")
        v = np.asarray(qd, dtype=float).reshape(-1)
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            self.stop()
            return
        self.commanded = np.clip(v, -self._qd_max, self._qd_max)

    def move_j(self, q: np.ndarray, speed: float = 1.05, accel: float = 1.4) -> None:
        self._q = np.array(q, dtype=float)
        self.commanded = np.zeros(6)

    def set_gripper(self, opening: float) -> None:
        self._gripper = float(np.clip(opening, 0.0, 1.0))

    def stop(self) -> None:
        self.commanded = np.zeros(6)

    def sync(self) -> None:
        self._q = self._q + self.commanded * self.control_period_s
        self._t += self.control_period_s


class StandInWorkcell:
    """The stand-in workcell: a :class:`StandInRobot` and a drawn camera view."""

    def __init__(self, task: str = "pouring", seed: int = 0) -> None:
        self.task = task
        self.task_name = task
        self.seed = seed
        self.robot = StandInRobot()
        self.robot.connect()
        self.safety_events: list = []

    def reset(self, seed: int | None = None) -> None:
        """Back to the forward base pose, still (no objects to place)."""
        self.robot.move_j(FORWARD_Q)
        self.robot.set_mode("forward")

    def evaluate(self) -> None:
        """No task logic: success is unknown."""
        return None

    def close(self) -> None:
        """Release the stand-in robot."""
        self.robot.close()

    def render(self, camera: str = "rear", height: int = 240, width: int = 320) -> np.ndarray:
        """A side view of the arm (shoulder, elbow, wrist 1 in the arm plane) and the task objects.

        Returns:
            RGB ``uint8`` image, shape (height, width, 3). ``camera`` is accepted for API parity.
        """
        p = UR_PARAMS["ur3"]
        q = self.robot.state().q
        scale = 0.55 * height  # pixels per metre
        base = np.array([0.3 * width, 0.85 * height])
        img = Image.new("RGB", (width, height), (34, 38, 46))
        draw = ImageDraw.Draw(img)
        draw.rectangle([0, base[1], width, height], fill=(92, 74, 60))  # table
        # task objects on the table, in front of the arm
        obj = (200, 60, 60) if self.task == "pick_place" else (70, 150, 220)
        cx = base[0] + 0.42 * scale
        draw.rectangle([cx - 12, base[1] - 30, cx + 12, base[1]], fill=obj)
        # planar chain in the arm plane: x forward, z up (UR shoulder/elbow/wrist1 all rotate about y)
        pts = [np.array([0.0, 0.0]), np.array([0.0, p.d[0]])]
        ang = q[1]
        pts.append(pts[-1] + p.a[1] * np.array([np.cos(ang), np.sin(ang)]))
        ang += q[2]
        pts.append(pts[-1] + p.a[2] * np.array([np.cos(ang), np.sin(ang)]))
        ang += q[3]  # wrist 1 tilts the tool (wrist 2 + flange, about d5 + d6 long)
        pts.append(pts[-1] + (p.d[4] + p.d[5]) * np.array([np.cos(ang), np.sin(ang)]))
        px = [(base[0] + s[0] * scale, base[1] - s[1] * scale) for s in pts]
        draw.line(px, fill=(210, 210, 215), width=max(2, height // 40), joint="curve")
        r = max(2, height // 60)
        for x, y in px:
            draw.ellipse([x - r, y - r, x + r, y + r], fill=(250, 200, 60))
        draw.text((6, 6), f"stand-in view ({camera})  t={self.robot.state().timestamp:6.2f}s", fill=(200, 200, 200))
        return np.asarray(img, dtype=np.uint8)

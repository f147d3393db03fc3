"""The scripted operator: a simulated human holding a VIVE controller, seen only as a :class:`Device`.

Each :meth:`ScriptedOperator.read` looks at the (delayed) simulator state, asks the
:class:`teleskill.operator.planner.TaskPlanner` for the current waypoint and moves its "hand" like a
calm person: a P-controller on the TCP position error with a speed cap and an acceleration limit,
orientation turned toward the waypoint at a bounded angular speed, band-limited tremor on both. The
desired base-frame velocity and tool orientation are mapped to the *tracking frame* with the
calibration's inverse, so the demonstration passes through frames -> constraints -> IK -> ``speed_j``
exactly as a human's would. Buttons: trigger held while operating, grip pressed and released to
toggle the gripper, trackpad up/down pressed to select forward/downward, menu short press to end.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from teleskill.config import Config, num
from teleskill.devices.base import ControllerSample, Device
from teleskill.geometry.frames import VRCalibration
from teleskill.geometry.rotations import axis_angle_to_quat, normalize_quat, quat_angle, quat_mul, quat_slerp
from teleskill.operator.human_factors import (
    DelayedView,
    HumanFactors,
    Mistake,
    Tremor,
    draw_mistake,
    draw_standoff_offset,
)
from teleskill.operator.planner import Observation, PlannerConfig, Target, TaskPlanner


@dataclass
class HandConfig(Config):
    """How the simulated hand moves and presses buttons.

    Attributes:
        position_gain: P gain from TCP position error to hand velocity [1/s].
        max_angular_speed: cap on the hand's turning speed [rad/s].
        max_lead_rad: the hand's orientation stays within this of the TCP's [rad] (the operator
            waits for the arm; the teleop step holds on IK jumps larger than ~1 rad).
        press_ticks: control ticks a button is held for a short press.
        release_ticks: control ticks between two presses.
        stall_ticks: ticks of an arm not following before the hand backs off.
        grip_settle_s: after a grip press, finger motion against the press is not taken as a surprise
            for this long [s] (fingers squeezing a slipping object take a moment to turn around).
        retry_s: press the trackpad again when the mode has not changed this long after a press [s].
        control_period_s: the loop period the operator is read at [s].
    """

    position_gain: float = num(3.0, gt=0.0, le=100.0)
    max_angular_speed: float = num(1.2, gt=0.0, le=20.0)
    max_lead_rad: float = num(0.8, gt=0.0, le=3.15)
    press_ticks: int = num(3, ge=1, le=1000)
    release_ticks: int = num(3, ge=1, le=1000)
    retry_s: float = num(1.0, gt=0.0, le=60.0)
    grip_settle_s: float = num(1.0, ge=0.0, le=60.0)
    stall_ticks: int = num(3, ge=1, le=1000)
    control_period_s: float = num(1.0 / 30.0, gt=0.0, le=1.0)


@dataclass
class _Press:
    button: str  # "grip" | "forward" | "downward" | "menu"
    ticks_left: int
    release_left: int


@dataclass
class OperatorLog:
    """What the operator did, for tests and reports.

    Attributes:
        phases: (time [s], phase name) at each phase change.
        presses: (time [s], button) of each press.
        mistake: this episode's mistake, or None.
    """

    phases: list[tuple[float, str]] = field(default_factory=list)
    presses: list[tuple[float, str]] = field(default_factory=list)
    mistake: Mistake | None = None


class ScriptedOperator(Device):
    """A simulated operator that demonstrates ``task`` in ``workcell`` through the Device interface.

    Args:
        workcell: a :class:`teleskill.sim.SimWorkcell` (privileged state: ``object_poses()`` and
            ``robot.state()``; the operator never commands the robot).
        task: ``pouring``, ``pick_place`` or ``multi_skill``.
        factors: :class:`HumanFactors` (delay, speed, tremor, mistakes).
        seed: seeds tremor and mistakes; :meth:`reset` takes a new one per episode.
        calibration: the VR calibration the teleop step uses (its inverse maps the hand to the tracking frame).
        planner_config: geometry of the task phases.
        hand: :class:`HandConfig`.
    """

    def __init__(
        self,
        workcell: Any,
        task: str,
        factors: HumanFactors | None = None,
        seed: int = 0,
        calibration: VRCalibration | None = None,
        planner_config: PlannerConfig | None = None,
        hand: HandConfig | None = None,
    ):
        self.workcell = workcell
        self.task = task
        self.factors = factors or HumanFactors()
        self.calibration = calibration or VRCalibration()
        self.hand = hand or HandConfig()
        self.planner = TaskPlanner(task, planner_config)
        self.reset(seed)

    # -- Device --------------------------------------------------------------------------------------
    def connect(self) -> None:
        """Nothing to open (the simulator is in-process)."""

    def reset(self, seed: int, mistake: Mistake | None = None) -> None:
        """Start a new episode: new random streams, a fresh plan, this episode's mistake drawn.

        Args:
            seed: episode seed.
            mistake: force this mistake instead of drawing one (None: draw with ``mistake_rate``).
        """
        rng = np.random.default_rng([seed, 7919])
        f, dt = self.factors, self.hand.control_period_s
        self.log = OperatorLog(mistake=mistake if mistake is not None else draw_mistake(f, rng))
        self.planner.mistake = self.log.mistake
        self.planner.reset()
        self.planner.standoff_offset = draw_standoff_offset(f, np.random.default_rng([seed, 104729]))
        self._tremor_v = Tremor(f.tremor_linear_mps, f.tremor_bandwidth_hz, dt, 3, rng)
        self._tremor_r = Tremor(f.tremor_angular_rad, f.tremor_bandwidth_hz, dt, 3, rng)
        self._view = DelayedView(f.reaction_delay_s)
        self._v = np.zeros(3)
        self._hand_quat: np.ndarray | None = None
        self._grip_closed = False
        self._press: _Press | None = None
        self._mode_pending: tuple[str, float] | None = None  # (mode pressed for, press time [s])
        self._finished = False
        self._ticks = 0
        self._stall = 0
        self._prev_tcp: tuple[np.ndarray, np.ndarray] | None = None
        self._prev_gripper: float | None = None
        self._last_phase = ""
        self._last_t: float | None = None

    def resume(self, now: float, holding: bool, grip_closed: bool, regrasp: bool = False) -> None:
        """Take over mid-episode from the current state (a supervisor's correction), without mistakes.

        Args:
            now: loop time [s].
            holding: the task object is in the gripper.
            grip_closed: the gripper is currently commanded closed.
            regrasp: the object is held badly: open where it is and grasp it again.
        """
        self._view.clear()  # re-plan from the objects as they are now, not as last seen
        obs = self.observe(now)
        self.log.mistake = None
        self.planner.mistake = None
        self.planner.standoff_offset = np.zeros(3)
        self.planner.resume(obs, holding)
        if regrasp:
            self.planner.regrasp(obs)
        self._hand_quat = obs.tcp_quat.copy()
        self._v = np.zeros(3)
        self._grip_closed = grip_closed
        self._press = None
        self._mode_pending = None
        self._finished = False
        self._stall = 0
        self._prev_tcp = None
        self._prev_gripper = None
        self._last_t = now

    @property
    def finished(self) -> bool:
        """The operator pressed the menu button to end the episode."""
        return self._finished

    @property
    def phase(self) -> str:
        return self.planner.phase

    def observe(self, now: float) -> Observation:
        """The operator's view at ``now``: current robot state, object poses delayed by the reaction time."""
        st = self.workcell.robot.state()
        self._view.push(now, self.workcell.object_poses())
        objects = self._view.get(now)
        return Observation(now, np.asarray(st.tcp_pos, float), np.asarray(st.tcp_quat, float),
                           float(st.gripper), st.mode, objects)

    def read(self, now: float) -> ControllerSample:
        """The controller sample at loop time ``now`` [s] (tracking frame)."""
        dt = self.hand.control_period_s if self._last_t is None else max(now - self._last_t, 1e-6)
        self._last_t = now
        self._ticks += 1
        obs = self.observe(now)
        if self._hand_quat is None:
            self._hand_quat = obs.tcp_quat.copy()
        if self._finished:
            return self._sample(now, np.zeros(3), trigger=0.0)
        tgt = self.planner.update(obs, self._grip_closed)
        if self.planner.phase != self._last_phase:
            self._last_phase = self.planner.phase
            self.log.phases.append((now, self._last_phase))
        self._notice_stall(obs)
        self._notice_gripper(obs)
        buttons = self._buttons(now, obs, tgt)
        moving = self._press is None or self._press.button == "grip"
        v = self._hand_velocity(obs, tgt, dt) if moving and obs.mode == tgt.mode else self._brake(dt)
        self._turn_hand(obs, tgt, dt)
        return self._sample(now, v, trigger=1.0, **buttons)

    # -- hand motion -------------------------------------------------------------------------------
    def _notice_stall(self, obs: Observation) -> None:
        """A person whose arm stops following (the teleop step holds, e.g. on an IK jump) slows the
        hand and brings the wrist back toward the tool's orientation until the arm moves again."""
        prev, self._prev_tcp = self._prev_tcp, (obs.tcp_pos.copy(), obs.tcp_quat.copy())
        if prev is None:
            return
        moved = np.linalg.norm(obs.tcp_pos - prev[0]) > 2e-4 or float(quat_angle(obs.tcp_quat, prev[1])) > 2e-3
        lead = float(quat_angle(obs.tcp_quat, self._hand_quat))
        pushing = float(np.linalg.norm(self._v)) > 0.01 or lead > 0.05
        self._stall = 0 if moved or not pushing else self._stall + 1
        if self._stall >= self.hand.stall_ticks:
            self._v *= 0.5
            self._hand_quat = normalize_quat(quat_slerp(obs.tcp_quat, self._hand_quat, 0.5))
            self._stall = 0

    def _notice_gripper(self, obs: Observation) -> None:
        """A person who sees the fingers move against what they believe they commanded (the state changed
        hands at a take-over in the middle of a press) corrects the belief, so the next press is right."""
        prev, self._prev_gripper = self._prev_gripper, obs.gripper
        last_press = self.log.presses[-1][0] if self.log.presses else -np.inf
        if prev is None or self._press is not None or obs.time - last_press < self.hand.grip_settle_s:
            return  # after one's own press the fingers may take a moment to turn around
        step = obs.gripper - prev
        if abs(step) > 0.03:  # about half the fingers' full speed per tick: a real opening or closing, not slip
            self._grip_closed = step < 0

    def _accel_limit(self, v_des: np.ndarray, dt: float) -> np.ndarray:
        dv = v_des - self._v
        max_dv = self.factors.max_accel_mps2 * dt
        n = float(np.linalg.norm(dv))
        if n > max_dv:
            dv *= max_dv / n
        self._v = self._v + dv
        return self._v

    def _brake(self, dt: float) -> np.ndarray:
        return self._accel_limit(np.zeros(3), dt)

    def _hand_velocity(self, obs: Observation, tgt: Target, dt: float) -> np.ndarray:
        err = tgt.pos - obs.tcp_pos
        vmax = self.factors.max_speed_mps * self.factors.speed_scale
        if tgt.max_speed is not None:
            vmax = min(vmax, tgt.max_speed * self.factors.speed_scale)
        v_des = self.hand.position_gain * err
        n = float(np.linalg.norm(v_des))
        if n > vmax:
            v_des *= vmax / n
        return self._accel_limit(v_des, dt) + self._tremor_v.sample()

    def _turn_hand(self, obs: Observation, tgt: Target, dt: float) -> None:
        q = self._hand_quat
        ang = float(quat_angle(q, tgt.quat))
        step = self.hand.max_angular_speed * dt
        q = normalize_quat(tgt.quat if ang <= step else quat_slerp(q, tgt.quat, step / ang))
        lead = float(quat_angle(obs.tcp_quat, q))  # a person waits for the arm to follow the wrist
        if lead > self.hand.max_lead_rad:
            q = normalize_quat(quat_slerp(obs.tcp_quat, q, self.hand.max_lead_rad / lead))
        self._hand_quat = q

    # -- buttons -----------------------------------------------------------------------------------
    def _buttons(self, now: float, obs: Observation, tgt: Target) -> dict:
        if self._press is not None:
            p = self._press
            if p.ticks_left > 0:
                p.ticks_left -= 1
                return self._button_state(p.button)
            p.release_left -= 1
            if p.release_left <= 0:
                self._press = None
            return {}
        if self._mode_pending is not None and (
            obs.mode == self._mode_pending[0] or now - self._mode_pending[1] > self.hand.retry_s
        ):
            self._mode_pending = None  # switched, or the press was not taken: look again
        if self._ticks <= self.hand.press_ticks:
            return {}  # a person first settles the grip on the trigger before pressing buttons
        if obs.mode != tgt.mode and self._mode_pending is None:
            self._start_press(now, tgt.mode)
            self._mode_pending = (tgt.mode, now)
        elif self._grip_closed != tgt.grip_closed and np.linalg.norm(tgt.pos - obs.tcp_pos) <= tgt.tol_m:
            self._start_press(now, "grip")
            self._grip_closed = tgt.grip_closed
        elif tgt.end:
            self._start_press(now, "menu")
            self._finished = True
        else:
            return {}
        return self._buttons(now, obs, tgt)

    def _start_press(self, now: float, button: str) -> None:
        self._press = _Press(button, self.hand.press_ticks, self.hand.release_ticks)
        self.log.presses.append((now, button))

    @staticmethod
    def _button_state(button: str) -> dict:
        if button == "grip":
            return {"grip": True}
        if button == "menu":
            return {"menu": True}
        return {"trackpad": (0.0, 0.9 if button == "forward" else -0.9), "trackpad_pressed": True}

    def _sample(self, now: float, v_base: np.ndarray, trigger: float, **buttons: Any) -> ControllerSample:
        tremor = self._tremor_r.sample()
        q_hand = quat_mul(axis_angle_to_quat(tremor), self._hand_quat) if np.any(tremor) else self._hand_quat
        return ControllerSample(
            timestamp=now,
            linear_velocity=self.calibration.from_robot_velocity(v_base),
            orientation=self.calibration.from_robot_orientation(q_hand),
            position=np.zeros(3),
            trigger=trigger,
            **buttons,
        )


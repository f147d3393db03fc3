"""The pure teleop step (paper Algorithm 1, lines 10-23): controller sample + robot state -> command.

Per tick:

1. buttons (every fresh sample): grip release toggles the gripper, trackpad selects a mode, menu saves or
   discards the episode (:mod:`teleskill.teleop.buttons`);
2. validity and dead man: tracking lost, a sample more than ``stale_timeout_s`` away from ``now``, non-finite values,
   a released trigger or a quaternion whose norm is off 1 by more than 1e-3 -> hold (``qd = 0``);
3. the action, in the robot base frame, before any constraint:
   ``[v_robot = A·v_vr (m/s), q_act = q_vr_robot ⊗ conj(q_tcp) (xyzw), grip ±1, mode_change ±1/0]``
   with ``q_vr_robot`` the controller orientation mapped by :class:`teleskill.geometry.frames.VRCalibration`
   and ``q_act`` signed so that ``w >= 0`` (q and -q are the same rotation; one sign helps learning);
4. the command from :meth:`teleskill.teleop.execute.ActionExecutor.command` on that action, the same
   path a recorded or learned action takes, so a recorded action replays to the same command.

Grip toggles and mode requests take effect only while the dead man is held (Algorithm 1 reads them
inside the trigger branch); menu events always do. When the command holds (no IK, IK jump), the tick
is not engaged: no action is recorded and no mode switch is requested. :meth:`TeleopStep.step`
never raises; an unexpected error becomes the hold reason ``internal_error``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from teleskill.config import Config, num
from teleskill.constraints.rotation import CLIP_NAMES
from teleskill.devices.base import ControllerSample
from teleskill.devices.vive import ViveConfig
from teleskill.robots.base import RobotState
from teleskill.teleop.buttons import ButtonConfig, ButtonLogic
from teleskill.teleop.execute import ActionExecutor, ExecutorConfig

#: Every hold reason the step reports (the executor may add ``bad_mode`` or ``internal_error: ...``).
HOLD_REASONS: tuple[str, ...] = (
    "deadman_released", "stale_sample", "non_finite", "bad_quaternion", "tracking_lost", "no_ik", "ik_jump",
)  # fmt: skip

_NO_CLIP = (False,) * len(CLIP_NAMES)
_QUAT_NORM_TOL = 1e-3


@dataclass
class TeleopConfig(Config):
    """Settings of :class:`TeleopStep`.

    Attributes:
        executor: action execution (IK, gains, limits).
        vr: the controller's calibration (VR tracking frame -> robot base frame) and the dead-man
            ``trigger_threshold`` (trigger value 0..1 above which the dead man counts as held).
        stale_timeout_s: hold when the sample is older than this [s].
        menu_long_press_s: menu hold time [s] that discards the episode.
        debounce_s: button debounce time [s].
    """

    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    vr: ViveConfig = field(default_factory=ViveConfig)
    stale_timeout_s: float = num(0.1, gt=0.0, le=10.0)
    menu_long_press_s: float = num(3.0, gt=0.0, le=60.0)
    debounce_s: float = num(0.03, ge=0.0, le=1.0)


@dataclass
class TeleopOutput:
    """Result of one teleop tick.

    Attributes:
        qd: joint velocity command [rad/s] (6,); zeros when not engaged.
        gripper_target: gripper opening 0 = closed .. 1 = open.
        mode_request: ``"forward"``/``"downward"`` when the operator asks for the other mode, else None.
        episode_event: ``"save"``, ``"discard"`` or None.
        engaged: dead man held and the command valid (the tick to record).
        action: the 9-d action (see module docstring) when engaged, else None.
        clipped: 6 bools, constraints active on the goal (x, y, z, alpha, beta, gamma).
        hold_reason: None when engaged, otherwise one of :data:`HOLD_REASONS`.
    """

    qd: np.ndarray
    gripper_target: float
    mode_request: str | None
    episode_event: str | None
    engaged: bool
    action: np.ndarray | None
    clipped: tuple[bool, ...]
    hold_reason: str | None


class TeleopStep:
    """Algorithm 1's teleop tick, pure apart from the button and gripper state it keeps."""

    def __init__(self, config: TeleopConfig | None = None):
        self.config = config or TeleopConfig()
        self.executor = ActionExecutor(self.config.executor)
        self.calibration = self.config.vr.calibration()
        self.buttons = ButtonLogic(
            ButtonConfig(menu_long_press_s=self.config.menu_long_press_s, debounce_s=self.config.debounce_s)
        )
        self.reset()

    def reset(self) -> None:
        """Forget button state; the gripper state is re-read from the robot on the next step."""
        self.buttons.reset()
        self._gripper_open: bool | None = None

    def set_gripper_state(self, opening_target: float) -> None:
        """Start from the gripper command another controller last sent (0 = closed .. 1 = open), e.g. the
        policy's at a take-over: the operator's next grip press then toggles from what the robot does now
        (re-reading the measured opening would call a gripper closed on a wide object open)."""
        self._gripper_open = bool(opening_target >= 0.5)

    def _hold(self, reason: str, episode_event: str | None = None, clipped=_NO_CLIP) -> TeleopOutput:
        return TeleopOutput(
            qd=np.zeros(6), gripper_target=1.0 if self._gripper_open in (None, True) else 0.0,
            mode_request=None, episode_event=episode_event, engaged=False, action=None,
            clipped=clipped, hold_reason=reason,
        )  # fmt: skip

    def step(self, sample: ControllerSample, robot_state: RobotState, now: float) -> TeleopOutput:
        """One tick at loop time ``now`` [s] (same clock as ``sample.timestamp``). Never raises."""
        try:
            return self._step(sample, robot_state, now)
        except Exception as exc:  # noqa: BLE001 - the control path must hold, never raise
            return self._hold(f"internal_error: {type(exc).__name__}: {exc}")

    def _step(self, s: ControllerSample, state: RobotState, now: float) -> TeleopOutput:
        cfg = self.config
        if self._gripper_open is None:
            g = float(state.gripper)
            self._gripper_open = not (math.isfinite(g) and g < 0.5)
        ts = float(s.timestamp)
        now = float(now)
        fresh = math.isfinite(ts) and math.isfinite(now) and abs(now - ts) <= cfg.stale_timeout_s
        ev = None
        if fresh:
            ev = self.buttons.update(bool(s.grip), s.trackpad, bool(s.trackpad_pressed), bool(s.menu), now)
        episode_event = ev.episode_event if ev is not None else None
        if not s.tracking_valid:
            return self._hold("tracking_lost", episode_event)
        if not fresh:
            return self._hold("stale_sample", episode_event)
        trigger = float(s.trigger)
        if not math.isfinite(trigger):
            return self._hold("non_finite", episode_event)
        if trigger <= cfg.vr.trigger_threshold:
            return self._hold("deadman_released", episode_event)
        vx, vy, vz = np.asarray(s.linear_velocity, dtype=float).tolist()
        ox, oy, oz, ow = np.asarray(s.orientation, dtype=float).tolist()
        if not all(math.isfinite(v) for v in (vx, vy, vz, ox, oy, oz, ow)):
            return self._hold("non_finite", episode_event)
        if abs(math.sqrt(ox * ox + oy * oy + oz * oz + ow * ow) - 1.0) > _QUAT_NORM_TOL:
            return self._hold("bad_quaternion", episode_event)
        # Grip toggles and mode requests count only while the dead man is held.
        if ev.grip_toggled:
            self._gripper_open = not self._gripper_open
        mode_change = 0.0
        if ev.mode_request is not None and ev.mode_request != state.mode:
            mode_change = 1.0 if ev.mode_request == "downward" else -1.0
        v_robot = self.calibration.to_robot_velocity((vx, vy, vz))
        qvx, qvy, qvz, qvw = self.calibration.to_robot_orientation((ox, oy, oz, ow)).tolist()
        tx, ty, tz, tw = np.asarray(state.tcp_quat, dtype=float).tolist()
        # q_act = q_vr_robot ⊗ conj(q_tcp), sign chosen with w >= 0 (one representative per rotation)
        ax = -qvw * tx + qvx * tw - qvy * tz + qvz * ty
        ay = -qvw * ty + qvx * tz + qvy * tw - qvz * tx
        az = -qvw * tz - qvx * ty + qvy * tx + qvz * tw
        aw = qvw * tw + qvx * tx + qvy * ty + qvz * tz
        if aw < 0.0:
            ax, ay, az, aw = -ax, -ay, -az, -aw
        grip = -1.0 if self._gripper_open else 1.0
        action = np.array([v_robot[0], v_robot[1], v_robot[2], ax, ay, az, aw, grip, mode_change])
        cmd = self.executor.command(action, state)
        clipped = tuple(cmd.clipped[n] for n in CLIP_NAMES)
        if cmd.hold_reason is not None:
            return self._hold(cmd.hold_reason, episode_event, clipped)
        return TeleopOutput(
            qd=cmd.qd, gripper_target=cmd.gripper_target, mode_request=cmd.mode_request,
            episode_event=episode_event, engaged=True, action=action, clipped=clipped, hold_reason=None,
        )  # fmt: skip

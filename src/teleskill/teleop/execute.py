"""Action execution: a 9-d action (teleop, replay or policy) -> a joint-velocity command.

The one path every actor's action goes through (Algorithm 1 lines 18-21)::

    goal_pos  = tcp_pos + dpos * position_lookahead_s          (dpos: TCP velocity [m/s], base frame)
    goal_quat = dquat ⊗ tcp_quat                                (xyzw)
    goal      = constrain_pose(goal, mode)                      (Table I box + projected angles, alpha
                                                                 hysteresis on the TCP's alpha)
    q_goal    = ik(goal, q)                                     (analytic, nearest to q; tracked when far)
    qd        = (q_goal - q) * gain, scaled down uniformly so no joint exceeds its speed limit

IK jump: when the nearest solution is more than ``max_ik_jump_rad`` from ``q`` on some joint, the goal
is either far but reached smoothly or reached by a jump. The size alone cannot tell: the goal lies
``position_lookahead_s`` ahead of the TCP, so a fast, smooth operator move (0.17 m/s down in the pouring
approach: wrist 1 turns 58 deg on the way to a goal 1 s ahead) is far in joint space. So the solution is
then tracked (:func:`teleskill.kinematics.ur_model.ik_track`) along the straight path from the TCP to the
goal in steps of at most :data:`IK_PATH_STEP_M` / :data:`IK_PATH_STEP_RAD`; it is a jump when a joint
turns by more than ``max_ik_jump_rad`` within one step (a branch flip, a pass near a singularity), and
otherwise ``q_goal`` is the tracked solution. A nearer goal costs one IK call, as before.

Fail-safe: :meth:`ActionExecutor.command` never raises. A non-finite action or state, a zero
quaternion, an unknown mode, an unreachable goal (or path pose) or an IK jump gives ``qd = 0`` and a
``hold_reason`` code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from teleskill.config import Config, num
from teleskill.constraints.limits import ModeLimits, mode_limits
from teleskill.constraints.position import clip_scalar
from teleskill.constraints.rotation import CLIP_NAMES, alpha_deg_flat, constrain_orientation_flat
from teleskill.errors import ConfigError
from teleskill.kinematics.ur_model import ik_track, pose_flat, ur_model
from teleskill.spaces import ACTION_DIM, MODES

_NO_CLIP = dict.fromkeys(CLIP_NAMES, False)
#: largest TCP translation [m] and rotation [rad] of one step of the IK path check.
IK_PATH_STEP_M = 0.02
IK_PATH_STEP_RAD = 0.1


@dataclass
class LimitsOverride(Config):
    """Optional replacement of a mode's Table I limits (``None`` keeps the table value).

    Attributes:
        x, y, z: TCP position range (min, max) [m].
        alpha, beta, gamma: projected angle range (min, max) [deg].
    """

    x: tuple[float, float] | None = num(None, ge=-10.0, le=10.0)
    y: tuple[float, float] | None = num(None, ge=-10.0, le=10.0)
    z: tuple[float, float] | None = num(None, ge=-10.0, le=10.0)
    alpha: tuple[float, float] | None = num(None, ge=-360.0, le=360.0)
    beta: tuple[float, float] | None = num(None, ge=-360.0, le=360.0)
    gamma: tuple[float, float] | None = num(None, ge=-360.0, le=360.0)

    def check(self) -> None:
        for k in CLIP_NAMES:
            rng = getattr(self, k)
            if rng is not None and (len(rng) != 2 or not rng[0] < rng[1]):
                raise ConfigError(f"{k} = {rng!r}: must be (lo, hi) with lo < hi")

    def apply(self, base: ModeLimits) -> ModeLimits:
        """``base`` with the fields given here replaced."""
        return ModeLimits(**{k: getattr(self, k) or getattr(base, k) for k in CLIP_NAMES})


@dataclass
class ExecutorConfig(Config):
    """Settings of :class:`ActionExecutor`.

    Attributes:
        robot_model: UR model name (``ur3``, ``ur3e``, ``ur5e``).
        tcp_offset: TCP distance from the flange along flange z [m] (paper: 0.127).
        position_lookahead_s: goal position = TCP + dpos * this [s] (the authors: 1 s).
        gain: joint-space proportional gain [1/s]: ``qd = (q_goal - q) * gain``.
        max_joint_speed_rad_s: per-joint speed clamp [rad/s] (never above the model's ``qd_max``).
        max_ik_jump_rad: a goal whose nearest IK solution is further than this [rad] on some joint is
            tracked along the TCP path; it holds when a joint turns by more within one path step (module
            docstring).
        yaw_limits: forward gamma range, ``"paper"`` (Table I, ±45 deg) or ``"code"`` (±50 deg).
        forward_limits, downward_limits: per-mode overrides of the Table I limits.
    """

    robot_model: str = "ur3"
    tcp_offset: float = num(0.127, ge=0.0, le=1.0)
    position_lookahead_s: float = num(1.0, gt=0.0, le=10.0)
    gain: float = num(1.0, gt=0.0, le=100.0)
    max_joint_speed_rad_s: float = num(1.0, gt=0.0, le=100.0)
    max_ik_jump_rad: float = num(1.0, gt=0.0, le=6.3)
    yaw_limits: Literal["paper", "code"] = "paper"
    forward_limits: LimitsOverride = field(default_factory=LimitsOverride)
    downward_limits: LimitsOverride = field(default_factory=LimitsOverride)


@dataclass
class Command:
    """What the robot is told to do this tick.

    Attributes:
        qd: joint velocities [rad/s] (6,); zeros when holding.
        gripper_target: gripper opening 0 = closed .. 1 = open (from ``grip``: +1 close, -1 open).
        mode_request: ``"forward"``/``"downward"`` when ``mode_change`` asks for the other mode, else None.
        clipped: which constraints were active, keys ``x y z alpha beta gamma``.
        goal_pos: constrained goal TCP position [m] (3,), base frame (NaN when not computed).
        goal_quat: constrained goal TCP orientation xyzw (4,) (NaN when not computed).
        hold_reason: None when moving, otherwise why ``qd`` is zero.
    """

    qd: np.ndarray
    gripper_target: float
    mode_request: str | None
    clipped: dict[str, bool]
    goal_pos: np.ndarray
    goal_quat: np.ndarray
    hold_reason: str | None = None


def _finite(values: list[float]) -> bool:
    return all(map(math.isfinite, values))


def _current_gripper(state) -> float:
    """The measured gripper opening, kept when holding (1.0 = open if the state has no usable value)."""
    try:
        g = float(state.gripper)
    except (AttributeError, TypeError, ValueError):
        return 1.0
    return min(1.0, max(0.0, g)) if math.isfinite(g) else 1.0


class ActionExecutor:
    """Turns 9-d actions into joint-velocity commands through constraints and IK (see module docstring).

    Raises:
        ConfigError: at construction, for an unknown robot model (the config's ranges are checked when
            it is built, :class:`teleskill.config.Config`).
    """

    def __init__(self, config: ExecutorConfig | None = None):
        self.config = config or ExecutorConfig()
        c = self.config
        try:
            self.model = ur_model(c.robot_model, c.tcp_offset)
            self.limits = {
                "forward": c.forward_limits.apply(mode_limits("forward", c.yaw_limits)),
                "downward": c.downward_limits.apply(mode_limits("downward", c.yaw_limits)),
            }
        except ValueError as exc:
            raise ConfigError(f"executor config: {exc}") from exc
        self.speed_limits = [min(c.max_joint_speed_rad_s, m) for m in self.model.params.qd_max]

    def _hold(
        self, reason: str, gripper: float, mode_request: str | None, clipped=None, goal=None
    ) -> Command:
        nan3, nan4 = np.full(3, math.nan), np.full(4, math.nan)
        pos, quat = goal if goal is not None else (nan3, nan4)
        return Command(
            qd=np.zeros(6), gripper_target=gripper, mode_request=mode_request,
            clipped=dict(clipped) if clipped is not None else dict(_NO_CLIP),
            goal_pos=pos, goal_quat=quat, hold_reason=reason,
        )  # fmt: skip

    def command(self, action9, robot_state) -> Command:
        """The command for ``action9`` (see :mod:`teleskill.spaces`) from ``robot_state``. Never raises.

        Args:
            action9: ``[dpos (3) m/s, dquat xyzw (4), grip ±1, mode_change ±1/0]``.
            robot_state: a :class:`teleskill.robots.base.RobotState` (``q``, ``tcp_pos``, ``tcp_quat``,
                ``gripper``, ``mode``).

        Returns:
            A :class:`Command`; ``qd`` is zero whenever ``hold_reason`` is set.
        """
        gripper_now = _current_gripper(robot_state)
        try:
            return self._command(action9, robot_state, gripper_now)
        except Exception as exc:  # noqa: BLE001 - the control path must hold, never raise
            return self._hold(f"internal_error: {type(exc).__name__}: {exc}", gripper_now, None)

    def _command(self, action9, state, gripper_now: float) -> Command:
        a = np.asarray(action9, dtype=float).ravel().tolist()
        if len(a) != ACTION_DIM or not _finite(a):
            return self._hold("non_finite", gripper_now, None)
        dx, dy, dz, ax, ay, az, aw, grip, mode_change = a
        gripper = 0.0 if grip > 0.0 else 1.0
        mode = state.mode
        if mode not in MODES:
            return self._hold("bad_mode", gripper, None)
        mode_request = None
        if mode_change > 0.5 and mode != "downward":
            mode_request = "downward"
        elif mode_change < -0.5 and mode != "forward":
            mode_request = "forward"
        q = np.asarray(state.q, dtype=float).ravel().tolist()
        p = np.asarray(state.tcp_pos, dtype=float).ravel().tolist()
        t = np.asarray(state.tcp_quat, dtype=float).ravel().tolist()
        if len(q) != 6 or len(p) != 3 or len(t) != 4 or not (_finite(q) and _finite(p) and _finite(t)):
            return self._hold("non_finite", gripper, mode_request)
        na = math.sqrt(ax * ax + ay * ay + az * az + aw * aw)
        nt = math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + t[3] * t[3])
        if not (1e-6 <= na < math.inf and 1e-6 <= nt < math.inf):  # zero, or so huge its norm overflows
            return self._hold("bad_quaternion", gripper, mode_request)
        ax, ay, az, aw = ax / na, ay / na, az / na, aw / na
        tx, ty, tz, tw = t[0] / nt, t[1] / nt, t[2] / nt, t[3] / nt
        # goal orientation dquat ⊗ tcp_quat (Hamilton, xyzw)
        gq = (
            aw * tx + ax * tw + ay * tz - az * ty,
            aw * ty - ax * tz + ay * tw + az * tx,
            aw * tz + ax * ty - ay * tx + az * tw,
            aw * tw - ax * tx - ay * ty - az * tz,
        )
        n = math.sqrt(gq[0] * gq[0] + gq[1] * gq[1] + gq[2] * gq[2] + gq[3] * gq[3])
        gq = (gq[0] / n, gq[1] / n, gq[2] / n, gq[3] / n)
        look = self.config.position_lookahead_s
        gx, gy, gz = p[0] + dx * look, p[1] + dy * look, p[2] + dz * look
        if not _finite([gx, gy, gz]):
            return self._hold("non_finite", gripper, mode_request)
        lim = self.limits[mode]
        cx, cy, cz = clip_scalar(gx, *lim.x), clip_scalar(gy, *lim.y), clip_scalar(gz, *lim.z)
        forward = mode == "forward"
        # the TCP's alpha: the side the previous constrained goals brought the arm to (alpha hysteresis)
        cq, rot_flags = constrain_orientation_flat(gq, forward, lim, alpha_deg_flat((tx, ty, tz, tw), forward))
        flags = (cx != gx, cy != gy, cz != gz, *rot_flags)
        clipped = dict(zip(CLIP_NAMES, flags, strict=True))
        goal = (np.array([cx, cy, cz]), np.array(cq))
        q_goal = self.model.ik_flat_near(pose_flat(cx, cy, cz, *cq), q)
        if q_goal is None:
            return self._hold("no_ik", gripper, mode_request, clipped, goal)
        if max(abs(g - c) for g, c in zip(q_goal, q, strict=True)) > self.config.max_ik_jump_rad:
            q_goal, max_step = ik_track(self.model, ((p[0], p[1], p[2]), (tx, ty, tz, tw)), ((cx, cy, cz), cq), q,
                                        IK_PATH_STEP_M, IK_PATH_STEP_RAD)
            if q_goal is None:
                return self._hold("no_ik", gripper, mode_request, clipped, goal)
            if max_step > self.config.max_ik_jump_rad:
                return self._hold("ik_jump", gripper, mode_request, clipped, goal)
        delta = [g - c for g, c in zip(q_goal, q, strict=True)]
        gain = self.config.gain
        qd = [d * gain for d in delta]
        scale = 1.0
        for v, vmax in zip(qd, self.speed_limits, strict=True):
            if abs(v) * scale > vmax:
                scale = vmax / abs(v)
        return Command(
            qd=np.array(qd) * scale, gripper_target=gripper, mode_request=mode_request,
            clipped=clipped, goal_pos=goal[0], goal_quat=goal[1], hold_reason=None,
        )  # fmt: skip

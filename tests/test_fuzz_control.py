"""Fixed-seed fuzz of the two command paths (issue 19 "keep them found"): the teleop step and the action
executor, fed NaN, infinity, zero, huge and non-unit inputs beside ordinary ones.

Every output must be a finite joint-velocity command within the speed clamp, zero whenever it holds,
never an ``internal_error``; every goal of a command that moves is re-measured with
:func:`teleskill.constraints.rotation.pose_angles` and must lie inside its mode's Table I limits.
``FUZZ_N`` = 6000 samples per path here (seeds 19 and 20, about 2 s each on this machine: 100k take
about 40 s, over the suite's budget); ``benchmarks/control_fuzz.py`` runs the issue's 100k per path.
"""

from __future__ import annotations

import math

import numpy as np

from teleskill.constraints.limits import mode_base_joints
from teleskill.constraints.rotation import pose_angles
from teleskill.devices.base import ControllerSample
from teleskill.geometry.rotations import matrix_to_quat
from teleskill.kinematics.ur_model import ur_model
from teleskill.robots.base import RobotState
from teleskill.teleop.execute import ActionExecutor
from teleskill.teleop.step import TeleopStep

FUZZ_N = 6000
SEED = 19
_SPECIAL = np.array([math.nan, math.inf, -math.inf, 0.0, 1e300, -1e300, 1e-300, 1e30, -1e30])


def _nasty(rng: np.random.Generator, x: np.ndarray, p: float = 0.08) -> np.ndarray:
    """``x`` with a fraction ``p`` of its entries replaced by NaN/inf/zero/huge/tiny values."""
    x = np.array(x, dtype=float)
    hit = rng.random(x.shape) < p
    x[hit] = rng.choice(_SPECIAL, size=int(hit.sum()))
    return x


def _states(rng: np.random.Generator, n: int) -> list[RobotState]:
    """Arm states near each mode's base pose (joints +-0.4 rad), TCP from forward kinematics."""
    model = ur_model("ur3", 0.127)
    out = []
    for _ in range(n):
        mode = "forward" if rng.random() < 0.5 else "downward"
        q = mode_base_joints(mode) + rng.uniform(-0.4, 0.4, 6)
        T = model.fk(q)
        out.append(RobotState(q, T[:3, 3].copy(), matrix_to_quat(T[:3, :3]), float(rng.random()), mode, 0.0))
    return out


def _check_command(qd, hold, goal_pos, goal_quat, mode, limits, speed_limits, where) -> bool:
    """The invariants of one command; returns whether it moved (re-measured goal checked)."""
    qd = np.asarray(qd, dtype=float)
    assert qd.shape == (6,) and np.all(np.isfinite(qd)), where
    assert np.all(np.abs(qd) <= np.asarray(speed_limits) + 1e-12), where
    assert hold is None or not hold.startswith("internal_error"), (where, hold)
    if hold is not None:
        assert not np.any(qd), where
        return False
    lim = limits[mode]
    for v, (lo, hi) in zip(goal_pos, (lim.x, lim.y, lim.z), strict=True):
        assert lo - 1e-9 <= v <= hi + 1e-9, where
    angles = pose_angles(goal_quat, mode)
    for a, (lo, hi) in zip(angles, (lim.alpha, lim.beta, lim.gamma), strict=True):
        assert lo - 1e-6 <= a <= hi + 1e-6, (where, angles)
    return True


def run_executor_fuzz(n: int, seed: int) -> dict[str, int]:
    """``n`` fuzzed executor commands, every invariant asserted; counts of moving and holding commands."""
    rng = np.random.default_rng(seed)
    ex = ActionExecutor()
    states = _states(rng, 64)
    moved = holds = 0
    for i in range(n):
        st = states[i % len(states)]
        dpos = rng.normal(0.0, 0.3, 3)
        dquat = rng.normal(0.0, 1.0, 4) * (10.0 ** rng.uniform(-8, 8))  # non-unit, any scale
        if rng.random() < 0.3:
            dquat = np.array([0.0, 0.0, 0.0, 1.0]) + rng.normal(0.0, 0.05, 4)
        action = _nasty(rng, np.concatenate([dpos, dquat, [rng.choice([-1.0, 1.0]), rng.choice([-1.0, 0.0, 1.0])]]))
        if rng.random() < 0.05:  # a corrupted robot state
            st = RobotState(_nasty(rng, st.q, 0.3), _nasty(rng, st.tcp_pos, 0.3), _nasty(rng, st.tcp_quat, 0.3),
                            st.gripper, st.mode, 0.0)  # fmt: skip
        cmd = ex.command(action, st)
        if _check_command(cmd.qd, cmd.hold_reason, cmd.goal_pos, cmd.goal_quat, st.mode, ex.limits,
                          ex.speed_limits, f"sample {i}: action {action.tolist()}"):  # fmt: skip
            moved += 1
        else:
            holds += 1
    return {"samples": n, "moved": moved, "held": holds}


def run_teleop_fuzz(n: int, seed: int) -> dict[str, int]:
    """``n`` fuzzed teleop ticks, every invariant asserted; counts of engaged (recorded) ticks."""
    rng = np.random.default_rng(seed)
    step = TeleopStep()
    ex = step.executor
    states = _states(rng, 64)
    seen_recorded = 0
    for i in range(n):
        st = states[i % len(states)]
        now = float(i) * 0.033
        if rng.random() < 0.7:  # near the TCP's orientation (an operator holding still-ish), else anywhere
            quat = step.calibration.from_robot_orientation(st.tcp_quat + rng.normal(0.0, 0.05, 4))
        else:
            quat = rng.normal(0.0, 1.0, 4)
        quat = quat / np.linalg.norm(quat) * (1.0 if rng.random() < 0.8 else 10.0 ** rng.uniform(-6, 6))
        sample = ControllerSample(
            timestamp=float(_nasty(rng, np.array([now - rng.uniform(0.0, 0.15)]), 0.03)[0]),
            linear_velocity=_nasty(rng, rng.normal(0.0, 0.3, 3)),
            orientation=_nasty(rng, quat),
            trigger=float(_nasty(rng, np.array([rng.uniform(0.0, 1.0)]), 0.05)[0]),
            grip=bool(rng.random() < 0.05), menu=False, tracking_valid=bool(rng.random() > 0.02),
        )  # fmt: skip
        out = step.step(sample, st, now)
        cmd_goal = None
        if out.engaged:
            assert out.action is not None and np.all(np.isfinite(out.action)), i
            cmd_goal = ex.command(out.action, st)  # the same action, re-executed: its goal is re-measured
            np.testing.assert_allclose(cmd_goal.qd, out.qd, atol=1e-12)
            seen_recorded += 1
        _check_command(out.qd, out.hold_reason, None if cmd_goal is None else cmd_goal.goal_pos,
                       None if cmd_goal is None else cmd_goal.goal_quat, st.mode, ex.limits, ex.speed_limits,
                       f"sample {i}")  # fmt: skip
        assert 0.0 <= out.gripper_target <= 1.0
    return {"samples": n, "engaged": seen_recorded, "held": n - seen_recorded}


def test_executor_fuzz_never_moves_outside_table_i_or_unsafely():
    counts = run_executor_fuzz(FUZZ_N, SEED)
    assert counts["moved"] > FUZZ_N // 10 and counts["held"] > FUZZ_N // 20, counts  # both branches exercised


def test_teleop_step_fuzz_never_moves_outside_table_i_or_unsafely():
    counts = run_teleop_fuzz(FUZZ_N, SEED + 1)
    assert counts["engaged"] > FUZZ_N // 20 and counts["held"] > FUZZ_N // 10, counts


def test_a_1e300_quaternion_is_a_bad_input_not_an_internal_error():
    """Issue 19 item 9: its norm overflowed and the executor reported ``internal_error: ZeroDivisionError``."""
    ex = ActionExecutor()
    st = _states(np.random.default_rng(0), 1)[0]
    for q in ([1e300, 0.0, 0.0, 1e300], [0.0, 0.0, 0.0, 1e300], [1e-300, 0.0, 0.0, 0.0]):
        cmd = ex.command(np.array([0.0, 0.0, 0.0, *q, -1.0, 0.0]), st)
        assert cmd.hold_reason == "bad_quaternion" and not np.any(cmd.qd), (q, cmd.hold_reason)

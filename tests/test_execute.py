"""ActionExecutor: the constraint + IK + speed-clamp path and its holds."""

import math

import numpy as np
import pytest

from teleskill.constraints import mode_base_joints
from teleskill.errors import ConfigError
from teleskill.geometry.rotations import matrix_to_quat, quat_to_matrix
from teleskill.kinematics import ur_model
from teleskill.robots.base import RobotState
from teleskill.spaces import null_action
from teleskill.teleop.execute import ActionExecutor, ExecutorConfig, LimitsOverride


def state_at(q, mode="forward", gripper=1.0):
    T = ur_model("ur3", 0.127).fk(q)
    return RobotState(
        q=np.asarray(q, float),
        tcp_pos=T[:3, 3],
        tcp_quat=matrix_to_quat(T[:3, :3]),
        gripper=gripper,
        mode=mode,
        timestamp=0.0,
    )


def inside_state(mode):
    """A joint state whose TCP is inside the mode's box (base pose moved to the box centre)."""
    m = ur_model("ur3", 0.127)
    q0 = mode_base_joints(mode)
    T = m.fk(q0)
    T[:3, 3] = [0.45, 0.0, 0.2] if mode == "forward" else [0.3, 0.0, 0.09]
    return state_at(m.ik(T, q0), mode)


@pytest.mark.parametrize("mode", ["forward", "downward"])
def test_null_action_inside_limits_gives_zero_velocity(mode):
    ex = ActionExecutor()
    cmd = ex.command(null_action(), inside_state(mode))
    assert cmd.hold_reason is None
    assert np.abs(cmd.qd).max() < 1e-9
    assert not any(cmd.clipped.values())


def test_velocity_action_moves_tcp_along_commanded_direction():
    ex = ActionExecutor()
    st = inside_state("forward")
    a = null_action()
    a[0:3] = [0.02, 0.0, 0.0]
    cmd = ex.command(a, st)
    assert cmd.hold_reason is None
    assert np.allclose(cmd.goal_pos, st.tcp_pos + [0.02, 0, 0])
    v = ur_model("ur3", 0.127).jacobian(st.q) @ cmd.qd
    assert v[0] > 0.01 and abs(v[1]) < 0.005 and abs(v[2]) < 0.005


def test_speed_clamp_scales_uniformly():
    ex = ActionExecutor(ExecutorConfig(max_joint_speed_rad_s=0.05, max_ik_jump_rad=2.0))
    st = inside_state("forward")
    a = null_action()
    a[0:3] = [0.05, 0.05, -0.05]
    free = ActionExecutor(ExecutorConfig(max_joint_speed_rad_s=100.0, max_ik_jump_rad=2.0)).command(a, st)
    cmd = ex.command(a, st)
    assert np.abs(cmd.qd).max() == pytest.approx(0.05)
    assert np.allclose(cmd.qd / np.linalg.norm(cmd.qd), free.qd / np.linalg.norm(free.qd))
    # never above the model's qd_max even if configured higher
    assert all(v <= m for v, m in zip(free.qd, ur_model("ur3").qd_max, strict=True))


def test_goal_is_constrained_and_flags_reported():
    ex = ActionExecutor()
    st = inside_state("forward")
    a = null_action()
    a[0:3] = [0.0, 0.0, 1.0]  # 1 m up: clipped to z max
    cmd = ex.command(a, st)
    assert cmd.goal_pos[2] == 0.30 and cmd.clipped["z"] and not cmd.clipped["x"]


def test_grip_and_mode_change_mapping():
    ex = ActionExecutor()
    st = inside_state("forward")
    a = null_action()
    a[7], a[8] = 1.0, 1.0
    cmd = ex.command(a, st)
    assert cmd.gripper_target == 0.0 and cmd.mode_request == "downward"
    a[7], a[8] = -1.0, -1.0
    cmd = ex.command(a, st)
    assert cmd.gripper_target == 1.0 and cmd.mode_request is None  # already forward


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda a, s: a.__setitem__(0, np.nan), "non_finite"),
        (lambda a, s: a.__setitem__(slice(3, 7), 0.0), "bad_quaternion"),
        (lambda a, s: setattr(s, "q", np.full(6, np.inf)), "non_finite"),
        (lambda a, s: setattr(s, "mode", "sideways"), "bad_mode"),
        # joints 2 rad off the TCP's solution on wrist 3: the first small path step would turn it 2 rad
        (lambda a, s: setattr(s, "q", s.q + [0.0, 0.0, 0.0, 0.0, 0.0, 2.0]), "ik_jump"),
    ],
)
def test_holds_give_zero_velocity_and_reason(mutate, reason):
    ex = ActionExecutor()
    a, st = null_action(), inside_state("forward")
    mutate(a, st)
    cmd = ex.command(a, st)
    assert cmd.hold_reason == reason and np.all(cmd.qd == 0.0)


def test_no_ik_and_internal_errors_hold():
    ex = ActionExecutor(ExecutorConfig(forward_limits=LimitsOverride(x=(2.0, 3.0))))
    cmd = ex.command(null_action(), inside_state("forward"))
    assert cmd.hold_reason == "no_ik" and np.all(cmd.qd == 0.0) and cmd.clipped["x"]
    cmd = ex.command(null_action(), object())  # a state without fields
    assert cmd.hold_reason.startswith("internal_error") and np.all(cmd.qd == 0.0)
    cmd = ex.command(np.zeros(5), inside_state("forward"))
    assert cmd.hold_reason == "non_finite"


def test_bad_config_rejected():
    with pytest.raises(ConfigError):
        ActionExecutor(ExecutorConfig(robot_model="ur99"))
    with pytest.raises(ConfigError):
        ActionExecutor(ExecutorConfig(gain=-1.0))
    with pytest.raises(ConfigError):
        ActionExecutor(ExecutorConfig(yaw_limits="both"))
    assert ActionExecutor(ExecutorConfig(yaw_limits="code")).limits["forward"].gamma == (-50.0, 50.0)


def test_random_actions_never_raise_and_respect_clamp():
    rng = np.random.default_rng(3)
    ex = ActionExecutor()
    states = [inside_state("forward"), inside_state("downward")]
    specials = [np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0]
    for i in range(2000):
        a = (
            rng.normal(scale=[0.1] * 3 + [1.0] * 4 + [1.0, 1.0])
            if i % 3
            else rng.normal(size=9) * 10.0 ** rng.integers(-3, 300)
        )
        if i % 7 == 0:
            a[rng.integers(9)] = specials[rng.integers(len(specials))]
        cmd = ex.command(a, states[i % 2])
        assert cmd.qd.shape == (6,) and np.all(np.isfinite(cmd.qd))
        assert np.abs(cmd.qd).max() <= 1.0 + 1e-12
        assert 0.0 <= cmd.gripper_target <= 1.0
        assert (cmd.hold_reason is None) or np.all(cmd.qd == 0.0)
        assert math.isfinite(cmd.gripper_target)


def test_fast_smooth_approach_is_no_ik_jump():
    """Issue 15: the pouring approach (seed 4 of `collect --task pouring --seed 0`, t = 0.27 s) held on ik_jump
    with every Table I angle within 3 deg of 0: the goal 1 s ahead (0.17 m/s down) needs wrist 1 to turn
    58 deg = 1.01 rad, above max_ik_jump_rad, though the move is smooth. It is no jump: the arm moves."""
    st = state_at([0.06562062526537137, -1.428006380815766, -1.9689053601912387, -2.9086993886443446,
                   -1.5526435206346914, -0.01764851697722447])
    a = np.array([0.00374573163090499, -0.03976634785279545, -0.17375592310909163,  # dpos [m/s]
                  0.00727260922372314, -0.01181492758484878, -0.02134246978664486, 0.9996759553098444,  # dquat
                  -1.0, 0.0])
    cmd = ActionExecutor().command(a, st)
    assert cmd.hold_reason is None and not any(cmd.clipped.values())
    q_goal = ur_model("ur3", 0.127).ik(np.block([[quat_to_matrix(cmd.goal_quat), cmd.goal_pos[:, None]],
                                                 [np.zeros((1, 3)), np.ones((1, 1))]]), st.q)
    assert np.abs(q_goal - st.q).max() > 1.0  # the plain joint distance the old check held on
    v = ur_model("ur3", 0.127).jacobian(st.q) @ cmd.qd
    assert v[2] < -0.1  # the TCP heads down, as commanded



def test_hand_held_at_alpha_180_gives_a_steady_arm():
    """Issue 17 s5, closed loop: the hand held at alpha ~ 180 deg (jittering between +179 and -179) with the arm
    at alpha 135: every constrained goal keeps alpha 135, no tick holds on ik_jump, and the arm stays still."""
    from teleskill.constraints import constrain_pose_with_status, pose_angles
    from teleskill.constraints.limits import ModeLimits
    from teleskill.geometry.rotations import quat_conj, quat_mul

    def oriented(alpha):
        exact = ModeLimits(x=(-1, 1), y=(-1, 1), z=(-1, 1), alpha=(alpha, alpha), beta=(5, 5), gamma=(10, 10))
        return constrain_pose_with_status([0.45, 0.0, 0.2], [0.0, 0.0, 0.0, 1.0], "forward", exact)[1]

    m = ur_model("ur3", 0.127)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = quat_to_matrix(oriented(135.0)), [0.45, 0.0, 0.2]
    q = m.ik(T, mode_base_joints("forward"))
    ex = ActionExecutor()
    alphas, q_start = [], q.copy()
    for k in range(30):
        st = state_at(q)
        a = null_action()
        a[3:7] = quat_mul(oriented(179.0 if k % 2 else -179.0), quat_conj(st.tcp_quat))
        cmd = ex.command(a, st)
        assert cmd.hold_reason is None, (k, cmd.hold_reason)
        alphas.append(pose_angles(cmd.goal_quat, "forward")[0])
        q = q + cmd.qd / 30.0
    np.testing.assert_allclose(alphas, 135.0, atol=1e-6)
    assert np.abs(q - q_start).max() < 1e-6  # the goal is where the arm is: it does not move

"""TeleopStep (Algorithm 1's tick) and the button logic."""

import numpy as np
import pytest

from teleskill.constraints import mode_base_joints
from teleskill.devices.base import ControllerSample
from teleskill.geometry.rotations import axis_angle_to_quat, matrix_to_quat, quat_angle, quat_conj, quat_mul
from teleskill.kinematics import ur_model
from teleskill.robots.base import RobotState
from teleskill.teleop.buttons import ButtonLogic
from teleskill.teleop.step import HOLD_REASONS, TeleopStep


def state_at(mode="forward", offset=(0.0, 0.0, 0.0), gripper=1.0, q=None):
    m = ur_model("ur3", 0.127)
    q0 = mode_base_joints(mode) if q is None else q
    T = m.fk(q0)
    T[:3, 3] += offset
    q = m.ik(T, q0)
    T = m.fk(q)
    return RobotState(
        q=q, tcp_pos=T[:3, 3], tcp_quat=matrix_to_quat(T[:3, :3]), gripper=gripper, mode=mode, timestamp=0.0
    )


FWD_OFFSET = (0.06, 0.0, -0.02)  # moves the forward base TCP inside the Table I box


def sample_for(step, state, v_robot=(0.0, 0.0, 0.0), rot=None, t=0.0, **kw):
    q = state.tcp_quat if rot is None else quat_mul(rot, state.tcp_quat)
    cal = step.calibration
    kw.setdefault("trigger", 1.0)
    return ControllerSample(
        timestamp=t,
        linear_velocity=cal.from_robot_velocity(v_robot),
        orientation=cal.from_robot_orientation(q),
        **kw,
    )


def test_engaged_step_builds_the_action_and_replays_to_the_same_command():
    step = TeleopStep()
    st = state_at("forward", FWD_OFFSET)
    rot = axis_angle_to_quat([0.0, 0.0, 0.05])
    out = step.step(sample_for(step, st, (0.01, -0.02, 0.005), rot), st, 0.0)
    assert out.engaged and out.hold_reason is None
    assert np.allclose(out.action[:3], [0.01, -0.02, 0.005], atol=1e-12)
    q_vr = step.calibration.to_robot_orientation(sample_for(step, st, rot=rot).orientation)
    assert quat_angle(out.action[3:7], quat_mul(q_vr, quat_conj(st.tcp_quat))) < 1e-9 and out.action[6] >= 0
    assert out.action[7] == -1.0 and out.action[8] == 0.0
    replay = step.executor.command(out.action, st)
    assert np.array_equal(replay.qd, out.qd)
    assert np.abs(out.qd).max() > 0


def test_hold_reasons():
    step = TeleopStep()
    st = state_at("forward", FWD_OFFSET)
    cases = {
        "deadman_released": (sample_for(step, st, trigger=0.2), 0.0),
        "stale_sample": (sample_for(step, st, t=0.0), 0.5),
        "tracking_lost": (sample_for(step, st, tracking_valid=False), 0.0),
        "non_finite": (sample_for(step, st, v_robot=(np.nan, 0, 0)), 0.0),
        "bad_quaternion": (
            ControllerSample(timestamp=0.0, orientation=np.array([0, 0, 0, 0.9]), trigger=1.0),
            0.0,
        ),
        "ik_jump": (sample_for(step, st), 0.0),  # with joints 2 rad off the TCP's solution on wrist 3, below
    }
    jumped = state_at("forward", FWD_OFFSET)
    jumped.q = jumped.q + [0.0, 0.0, 0.0, 0.0, 0.0, 2.0]
    for reason, (s, now) in cases.items():
        step.reset()
        out = step.step(s, jumped if reason == "ik_jump" else st, now)
        assert out.hold_reason == reason and not out.engaged and out.action is None
        assert np.all(out.qd == 0.0)
    step.reset()
    far = state_at("forward", FWD_OFFSET)
    far.tcp_pos = np.array([0.45, 0.0, 0.2])
    far.q = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # q far from any solution of the goal -> no IK or jump
    out = step.step(sample_for(step, far), far, 0.0)
    assert out.hold_reason in ("ik_jump", "no_ik")
    assert set(cases) <= set(HOLD_REASONS)


def test_grip_toggles_on_release_only_while_engaged_and_mode_request():
    step = TeleopStep()
    st = state_at("forward", FWD_OFFSET)
    t = 0.0

    def tick(**kw):
        nonlocal t
        t += 0.05
        return step.step(sample_for(step, st, t=t, **kw), st, t)

    assert tick().gripper_target == 1.0
    tick(grip=True)
    out = tick(grip=False)
    assert out.gripper_target == 0.0 and out.action[7] == 1.0
    tick(grip=True, trigger=0.0)
    assert tick(grip=False, trigger=0.0).gripper_target == 0.0  # released dead man: no toggle
    tick(trackpad=(0.0, -0.9))
    out = tick(trackpad=(0.0, -0.9), trackpad_pressed=True)
    assert out.mode_request == "downward" and out.action[8] == 1.0
    tick()
    out = tick(trackpad=(0.0, 0.9), trackpad_pressed=True)
    assert out.mode_request is None and out.action[8] == 0.0  # already forward


def test_gripper_state_read_from_robot_after_reset():
    step = TeleopStep()
    st = state_at("forward", FWD_OFFSET, gripper=0.1)
    out = step.step(sample_for(step, st, trigger=0.0), st, 0.0)
    assert out.gripper_target == 0.0


def test_menu_short_press_saves_long_press_discards_once():
    b = ButtonLogic()
    b.update(False, (0, 0), False, False, 0.0)
    assert b.update(False, (0, 0), False, True, 0.1).episode_event is None
    assert b.update(False, (0, 0), False, False, 0.5).episode_event == "save"
    b.update(False, (0, 0), False, True, 1.0)
    events = [b.update(False, (0, 0), False, True, 1.0 + k * 0.5).episode_event for k in range(1, 10)]
    assert events.count("discard") == 1 and events.index("discard") == 5  # fires at 3 s
    assert b.update(False, (0, 0), False, False, 6.0).episode_event is None


def test_debounce_and_button_held_through_reset():
    b = ButtonLogic()
    b.update(False, (0, 0), False, False, 0.0)
    b.update(True, (0, 0), False, False, 1.0)
    assert not b.update(False, (0, 0), False, False, 1.01).grip_toggled  # chatter within 30 ms
    assert b.update(False, (0, 0), False, False, 1.05).grip_toggled
    b.reset()
    b.update(False, (0, 0), False, True, 2.0)  # menu held at reset
    assert b.update(False, (0, 0), False, False, 2.5).episode_event is None
    assert b.update(False, (0.5, 0.9), True, False, 3.0).mode_request is None  # |x| too large


@pytest.mark.parametrize("seed", [0, 1])
def test_ten_thousand_random_and_adversarial_samples(seed):
    rng = np.random.default_rng(seed)
    step = TeleopStep()
    states = [state_at("forward", FWD_OFFSET), state_at("downward")]
    specials = [np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0, 1e-300]
    n_engaged = 0
    for i in range(5000):
        st = states[i % 2]
        kind = i % 10
        v = rng.normal(scale=0.05, size=3)
        rot = axis_angle_to_quat(rng.normal(scale=0.1, size=3))
        s = sample_for(step, st, v, rot, t=float(i), trigger=float(rng.uniform(0.4, 1.0)), grip=bool(rng.random() < 0.1),
                       trackpad=(float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1))), trackpad_pressed=bool(rng.random() < 0.05),
                       menu=bool(rng.random() < 0.05))  # fmt: skip
        now = float(i)
        if kind == 1:
            s.linear_velocity[rng.integers(3)] = specials[rng.integers(len(specials))]
        elif kind == 2:
            s.orientation = rng.normal(size=4) * 10.0 ** rng.integers(-5, 5)
        elif kind == 3:
            s.orientation = np.zeros(4)
        elif kind == 4:
            now += float(rng.choice([0.2, 1e9, np.nan]))
        elif kind == 5:
            s.trigger = float(rng.choice([np.nan, np.inf, -1.0, 0.0]))
        elif kind == 6:
            s.linear_velocity = rng.normal(size=3) * 10.0 ** rng.integers(0, 300)
        elif kind == 7:
            s.orientation = rng.normal(size=4)
            s.orientation /= np.linalg.norm(s.orientation)
        elif kind == 8:
            s.tracking_valid = False
        out = step.step(s, st, now)
        assert out.qd.shape == (6,) and np.all(np.isfinite(out.qd))
        assert np.abs(out.qd).max() <= 1.0 + 1e-12
        assert 0.0 <= out.gripper_target <= 1.0 and len(out.clipped) == 6
        if out.engaged:
            n_engaged += 1
            assert out.hold_reason is None and out.action.shape == (9,) and np.all(np.isfinite(out.action))
        else:
            assert out.action is None and np.all(out.qd == 0.0) and out.hold_reason is not None
        if kind in (1, 3, 4, 5, 8) and out.engaged:
            assert kind == 1 and np.all(np.isfinite(s.linear_velocity))  # only finite specials may engage
    assert n_engaged > 500


def test_gripper_state_handed_over_from_another_controller():
    step = TeleopStep()
    st = state_at("forward", FWD_OFFSET, gripper=0.75)  # closed on a wide object: reads as "open" by its opening
    step.set_gripper_state(0.0)  # the policy's last command: closed
    out = step.step(sample_for(step, st, t=0.0), st, 0.0)
    assert out.gripper_target == 0.0 and out.action[7] == 1.0  # keeps holding, does not drop the object

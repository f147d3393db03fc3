"""SimRobot: TCP == DH FK, speed_j tracking, fail-safe input, e-stop on a table hit, move_j, determinism."""

import numpy as np
import pytest

from teleskill.constraints import mode_base_joints as base_joints
from teleskill.kinematics import ur_model
from teleskill.sim import SimConfig, make_workcell
from teleskill.sim.cartesian import tcp_velocity_to_qd


@pytest.fixture(scope="module")
def wc():
    w = make_workcell("pick_place", seed=0)
    yield w
    w.close()


def test_sim_tcp_equals_fk(wc):
    import mujoco

    model = ur_model("ur3", 0.127)
    rng = np.random.default_rng(1)
    for _ in range(8):
        q = rng.uniform(-np.pi, np.pi, 6)
        wc.data.qpos[wc.robot._qadr] = q
        mujoco.mj_kinematics(wc.model, wc.data)
        pos, rot = wc.robot.tcp_pose()
        t = model.fk(q)
        assert np.linalg.norm(pos - t[:3, 3]) < 1e-3
        cos = np.clip((np.trace(rot.T @ t[:3, :3]) - 1) / 2, -1, 1)
        assert np.degrees(np.arccos(cos)) < 0.1
    wc.reset(0)


def test_speed_j_tracks_commanded_velocity(wc):
    wc.reset(0)
    r = wc.robot
    qd = np.array([0.25, -0.15, 0.2, 0.3, -0.3, 0.4])
    q0 = r.state().q
    errs = []
    for k in range(30):
        r.speed_j(qd, accel=4.0)
        r.sync()
        if k >= 5:
            errs.append(np.abs(r.state().qd - qd).max())
    travelled = r.state().q - q0
    expected = qd * (30 * r.control_period_s) - qd * np.abs(qd) / (2 * 4.0)  # minus what the ramp-up loses
    assert max(errs) < 0.02 * np.abs(qd).max() + 1e-3
    assert np.abs(travelled - expected).max() < 0.01
    assert not r.estopped


def test_speed_j_non_finite_and_timeout_hold_still(wc):
    wc.reset(0)
    r = wc.robot
    r.speed_j(np.full(6, np.nan))
    for _ in range(10):
        r.sync()
    assert np.abs(r.state().qd).max() < 1e-3
    r.speed_j(np.full(6, 0.2), accel=4.0)
    for _ in range(40):  # no new command for > command_timeout_s: decays to zero
        r.sync()
    assert np.abs(r.state().qd).max() < 1e-3


def test_arm_into_table_emergency_stops(wc):
    wc.reset(0)
    r = wc.robot
    for _ in range(120):
        r.speed_j(tcp_velocity_to_qd(r, np.array([0.0, 0.0, -0.25]), np.zeros(3)), accel=4.0)
        r.sync()
        if r.estopped:
            break
    assert r.estopped
    assert r.estop_reason.kind == "table_collision"
    assert any(e.kind == "table_collision" for e in wc.safety_events)
    q_stop = r.state().q
    for _ in range(10):
        r.speed_j(np.full(6, 0.5))  # ignored while latched
        r.sync()
    assert np.abs(r.state().q - q_stop).max() < 0.03  # braking distance after the latch
    assert np.abs(r.state().qd).max() < 0.05
    wc.reset(1)
    assert not r.estopped and wc.safety_events == []


def test_move_j_mode_switch_without_safety_events(wc):
    wc.reset(2)
    r = wc.robot
    r.move_j(base_joints("forward"))
    assert np.abs(r.state().q - base_joints("forward")).max() < 2e-3
    r.move_j(base_joints("downward"))
    assert np.abs(r.state().q - base_joints("downward")).max() < 2e-3
    assert not r.estopped, wc.safety_events


def test_determinism_same_seed_same_states():
    cfg = SimConfig()
    cfg.pouring.n_beads = 20
    states = []
    for _ in range(2):
        w = make_workcell("pouring", config=cfg, seed=7)
        for k in range(20):
            w.robot.speed_j(np.full(6, 0.1 * np.sin(k / 5)), accel=2.0)
            w.robot.sync()
        states.append(w.data.qpos.copy())
        w.close()
    np.testing.assert_array_equal(states[0], states[1])

"""Teleop session loop (Algorithm 1): recording, save/discard/reset, mode switch, fail-safe, cadence.

A kinematic UR3 (joint velocities integrated exactly, TCP from the DH model) keeps these fast; the
same loop on the MuJoCo workcell is exercised by the operator tests.
"""

import io

import numpy as np
import pytest

from teleskill.constraints import mode_base_joints
from teleskill.data.repository import Repository
from teleskill.devices.base import ControllerSample
from teleskill.devices.replay import ReplayDevice
from teleskill.errors import TeleskillError
from teleskill.geometry.frames import VRCalibration
from teleskill.geometry.rotations import matrix_to_quat
from teleskill.kinematics.ur_model import ur_model
from teleskill.robots.base import Robot, RobotState
from teleskill.spaces import null_action
from teleskill.teleop.execute import ActionExecutor, ExecutorConfig
from teleskill.teleop.session import SessionConfig, TeleopSession
from teleskill.teleop.status import LoopCadence, StatusLine, clipping_axes

DT = 1.0 / 30.0


class KinematicUR3(Robot):
    """Perfect joint-velocity tracking; ``sync`` advances time by one period."""

    def __init__(self, fail_at: int | None = None):
        super().__init__()
        self.model = ur_model("ur3", tcp_offset=0.127)
        self.q = mode_base_joints("forward").copy()
        self.qd = np.zeros(6)
        self.t = 0.0
        self.grip = 1.0
        self.stops = 0
        self.ticks = 0
        self.fail_at = fail_at

    def connect(self):
        pass

    def close(self):
        self.stop()

    @property
    def is_connected(self):
        return True

    def state(self):
        T = self.model.fk(self.q)
        return RobotState(self.q.copy(), T[:3, 3].copy(), matrix_to_quat(T[:3, :3]), self.grip, self.mode, self.t,
                          self.qd.copy())

    def speed_j(self, qd, accel=1.2):
        qd = np.asarray(qd, float)
        self.qd = qd if np.all(np.isfinite(qd)) else np.zeros(6)

    def move_j(self, q, speed=1.05, accel=1.4):
        self.q = np.asarray(q, float).copy()
        self.qd = np.zeros(6)
        self.t += 1.0

    def set_gripper(self, opening):
        self.grip = float(opening)

    def stop(self):
        self.qd = np.zeros(6)
        self.stops += 1

    def sync(self):
        self.ticks += 1
        if self.fail_at is not None and self.ticks >= self.fail_at:
            raise RuntimeError("simulated driver fault")
        self.q = self.q + self.qd * DT
        self.t += DT


def _samples(n_move, v_robot=(0.05, 0.03, -0.02), end="save", extra=None):
    """A controller script: hold trigger and move, then release and press/hold the menu."""
    cal = VRCalibration()
    rob = KinematicUR3()
    q_tool = rob.state().tcp_quat
    q_vr = cal.from_robot_orientation(q_tool)
    v_vr = cal.from_robot_velocity(np.asarray(v_robot))
    out = []
    t = 0.0
    for k in range(n_move):
        s = ControllerSample(t, linear_velocity=v_vr * min(1.0, k / 10), orientation=q_vr, trigger=1.0)
        if extra is not None:
            extra(k, s)
        out.append(s)
        t += DT
    press = 5 if end == "save" else int(3.3 / DT)
    for _ in range(press):
        out.append(ControllerSample(t, orientation=q_vr, trigger=0.0, menu=True))
        t += DT
    for _ in range(5):
        out.append(ControllerSample(t, orientation=q_vr, trigger=0.0))
        t += DT
    return out


def _session(tmp_path, samples, robot=None, **cfg):
    robot = robot or KinematicUR3()
    repo = Repository(tmp_path / "repo")
    dev = ReplayDevice(samples)
    dev.connect()
    sess = TeleopSession(robot, dev, None, repo, "pouring",
                         SessionConfig(status_line=False, reset_noise_deg=0.0, **cfg))
    return sess, robot, repo


def test_saved_episode_replays_through_executor(tmp_path):
    sess, robot, repo = _session(tmp_path, _samples(60))
    res = sess.run_episode(seed=3)
    assert res.outcome == "saved" and res.reason == "operator"
    ep = repo.load(res.episode_id)
    actions, states, done = ep.action, ep.state, ep.done
    # 60 engaged ticks, the first released tick (the arm still moved when the hold was commanded), the done step
    assert len(actions) == res.steps == 62
    assert done[-1] and not done[:-1].any()
    assert ep.hold.tolist() == [False] * 60 + [True, False]
    np.testing.assert_allclose(actions[60], [0, 0, 0, 0, 0, 0, 1, -1, 0])  # hold: no motion, gripper kept open
    np.testing.assert_allclose(actions[-1], null_action())
    assert np.linalg.norm(states[-1, 6:9] - states[0, 6:9]) > 0.05  # the arm really moved

    # replay the recorded actions from the same start: the TCP path is reproduced
    replay = KinematicUR3()
    replay.q = states[0, :6].copy()
    ex = ActionExecutor(ExecutorConfig())
    path = []
    for a, hold in zip(actions[:-1], ep.hold[:-1], strict=True):
        st = replay.state()
        path.append(st.tcp_pos)
        replay.speed_j(np.zeros(6) if hold else ex.command(a, st).qd)
        replay.sync()
    err = np.linalg.norm(np.array(path) - states[:-1, 6:9], axis=1)
    assert err.max() < 0.003


def test_discard_leaves_no_episode(tmp_path):
    sess, robot, repo = _session(tmp_path, _samples(20, end="discard"))
    res = sess.run_episode(seed=0)
    assert res.outcome == "discarded"
    assert repo.episodes() == []
    assert not list((tmp_path / "repo").rglob("*.h5"))


def test_reset_moves_to_base_pose_with_bounded_noise(tmp_path):
    sess, robot, _ = _session(tmp_path, _samples(5))
    sess.config.reset_noise_deg = 5.0
    robot.q = np.zeros(6)
    sess.reset(seed=11)
    dq = np.degrees(robot.q - mode_base_joints("forward"))
    assert np.all(np.abs(dq) <= 5.0) and np.abs(dq).max() > 0.5
    assert robot.grip == 1.0 and robot.mode == "forward"


def test_mode_switch_goes_through_base_pose(tmp_path):
    def press_down(k, s):
        if 10 <= k < 14:
            s.trackpad, s.trackpad_pressed = (0.0, -0.9), True

    sess, robot, repo = _session(tmp_path, _samples(80, v_robot=(0, 0, 0), extra=press_down))
    res = sess.run_episode(seed=0)
    assert robot.mode == "downward"
    assert res.metadata["mode_sequence"] == ["forward", "downward"]
    ep = repo.load(res.episode_id)
    assert (ep.action[:, 8] == 1.0).sum() == 1  # one recorded mode-change action
    assert (ep.state[:, 15] == 1.0).any()  # later states are labelled downward


def test_exception_stops_robot_and_discards(tmp_path):
    robot = KinematicUR3(fail_at=15)
    sess, robot, repo = _session(tmp_path, _samples(40), robot=robot)
    with pytest.raises(TeleskillError, match="robot was stopped"):
        sess.run_episode(seed=0)
    assert np.all(robot.qd == 0) and robot.stops >= 1
    assert repo.episodes() == []


def test_finished_replay_ends_episode(tmp_path):
    samples = _samples(30)[:30]  # the trace ends without a menu press
    sess, robot, repo = _session(tmp_path, samples)
    res = sess.run_episode(seed=0)
    assert res.reason == "device_finished" and res.outcome == "saved"


def test_timeout_saves_with_reason(tmp_path):
    sess, robot, repo = _session(tmp_path, _samples(200), max_episode_s=1.0)
    res = sess.run_episode(seed=0)
    assert res.reason == "timeout" and res.outcome == "saved"
    assert 29 <= res.steps <= 33


def test_cadence_counts_late_ticks():
    t = [0.0]
    cad = LoopCadence(0.1, clock=lambda: t[0])
    for d in (0.05, 0.2, 0.05, 0.15):
        cad.tick_start()
        t[0] += d
        cad.tick_done()
        t[0] += 0.1 - min(d, 0.1)
    rep = cad.report()
    assert rep.ticks == 4 and rep.late_ticks == 2
    assert rep.max_tick_ms == pytest.approx(200.0)
    assert "2 over" in rep.summary()


def test_status_line_text():
    text = StatusLine.format(hz=29.7, late=1, engaged=True, mode="forward", clipped=(False, False, True, False, True,
                             False), episode=2, steps=10, recording=True, hold_reason=None)
    assert "HELD" in text and "z,beta" in text and "29.7 Hz" in text
    assert clipping_axes(None) == "-"
    buf = io.StringIO()
    sl = StatusLine(buf, min_interval_s=0.0)
    sl.update("abc")
    sl.message("done")
    assert buf.getvalue().endswith("done\n")


def test_replay_device_session_in_the_simulator_reproduces_its_motion(tmp_path):
    """Acceptance: a replay-device teleop session in MuJoCo records an episode whose actions, re-run in the
    simulator from the same start (``teleskill data replay``), reproduce the recorded TCP motion."""
    from teleskill.sim import make_workcell
    from teleskill.sim.replay import replay_episode

    wc = make_workcell("pouring", seed=5)
    repo = Repository(tmp_path / "repo")
    dev = ReplayDevice(_samples(45))
    dev.connect()
    sess = TeleopSession(wc.robot, dev, None, repo, "pouring", SessionConfig(status_line=False),
                         reset_fn=wc.reset)
    res = sess.run_episode(seed=5)
    wc.close()
    ep = repo.load(res.episode_id)
    n_hold = int(ep.hold.sum())
    # 45 engaged ticks, the released ticks while the arm decelerated (held, recorded), the done step
    assert res.outcome == "saved" and res.steps == 46 + n_hold and n_hold >= 1
    assert ep.hold[45:45 + n_hold].all() and np.all(np.diff(ep.sim_time[:-1]) < 1.5 / 30)  # no tick of motion left out
    moved = np.linalg.norm(ep.state[-1, 6:9] - ep.state[0, 6:9])
    assert moved > 0.03  # the simulated arm really moved
    rep = replay_episode(repo, res.episode_id)
    # same build, seed, executor config and every tick of motion: the replay is exact (the session stored its
    # executor config; the sim config is not the session's to know, so the default one was used, as recorded)
    assert rep.defaults == ("sim",)
    assert rep.max_error_m < 1e-9, f"replayed TCP path deviates by {rep.max_error_m * 1000:.3f} mm"


def test_a_console_pause_while_the_arm_moves_is_recorded_as_a_hold(tmp_path):
    """A pause stops the step, but the tick the arm still moves through is a tick of motion: recorded with
    ``hold`` and the hold action; paused ticks at rest are not."""
    from teleskill.console.hub import ConsoleHub

    sess, robot, repo = _session(tmp_path, _samples(40))
    sess.hub = ConsoleHub()
    sess.reset(3)
    sess.begin_episode(3)
    results = []
    for k in range(20):
        if k == 12:
            sess.hub.request_pause()
        results.append(sess.tick())
    assert [r.recorded for r in results] == [True] * 13 + [False] * 7  # 12 engaged, the first paused tick
    assert results[12].paused and results[12].output is None
    eid = sess.finish_episode(save=True, reason="operator").episode_id
    ep = repo.load(eid)
    assert ep.hold.tolist() == [False] * 12 + [True, False]
    np.testing.assert_allclose(ep.action[12], [0, 0, 0, 0, 0, 0, 1, -1, 0])

"""Faults of the real-hardware path, over the fakes (issue 19 "keep them found"): a teleop session on
:class:`UR3Robot` (fake ur_rtde + a loopback RTDE handshake server) recording into a repository.

Documented behaviour (``teleop/session.py``): any fault in the loop stops the robot (zero velocity) and
discards the open episode, then raises a clear TeleskillError; a stalled controller stream only holds
the arm (``stale_sample``), so the episode stays open and ends as usual (here: the time cap, saved).
Each case checks the arm was left still, the message, and that the repository is consistent: no
half-written episode, no partial file, ``check()`` clean.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fakes import rtde_control, rtde_receive, rtde_world
from fakes.robotiq_server import FakeRobotiqServer
from teleskill.constraints import mode_base_joints
from teleskill.data.repository import Repository
from teleskill.devices.base import ControllerSample
from teleskill.errors import ConnectionLostError
from teleskill.geometry.frames import VRCalibration
from teleskill.kinematics.ur_model import ur_model
from teleskill.robots.robotiq import RobotiqConfig
from teleskill.robots.ur_rtde_robot import UR3Config, UR3Robot
from teleskill.teleop.session import SessionConfig, TeleopSession

HOST = rtde_world.HOST


class OperatorStream:
    """A VR controller held still with the trigger pressed; after ``stall_after`` reads it repeats its last
    sample (same timestamp: a frozen SteamVR stream). ``on_read(i)`` injects a fault at read ``i``."""

    def __init__(self, robot: UR3Robot, stall_after: int | None = None, on_read=None):
        self.robot, self.stall_after, self.on_read = robot, stall_after, on_read
        self.reads = 0
        self._last: ControllerSample | None = None
        self.finished = False

    def connect(self) -> None:
        pass

    def close(self) -> None:
        pass

    def haptic(self, *args, **kwargs) -> None:
        pass

    def read(self, now: float) -> ControllerSample:
        self.reads += 1
        if self.on_read is not None:
            self.on_read(self.reads)
        if self.stall_after is not None and self.reads > self.stall_after and self._last is not None:
            return self._last
        quat = VRCalibration().from_robot_orientation(self.robot.state().tcp_quat)
        self._last = ControllerSample(now, np.array([0.0, 0.0, 0.02]), quat, trigger=1.0)
        return self._last


@pytest.fixture
def rig(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "rtde_control", rtde_control)
    monkeypatch.setitem(sys.modules, "rtde_receive", rtde_receive)
    rtde_world.WORLDS.clear()
    q0 = mode_base_joints("forward")
    world = rtde_world.add(HOST, q=q0)
    T = ur_model("ur3", 0.127).fk(q0)  # the fake controller reports a fixed TCP pose: make it this q's
    world.tcp_pose = [*T[:3, 3], *Rotation.from_matrix(T[:3, :3]).as_rotvec()]
    grip = FakeRobotiqServer(host=HOST)
    robot = UR3Robot(UR3Config(host=HOST, gripper_port=grip.port, rtde_frequency_hz=250.0, control_period_s=0.02),
                     RobotiqConfig(timeout_s=0.3))  # fmt: skip
    robot.connect()
    repo = Repository(tmp_path / "repo")
    yield world, grip, robot, repo
    robot.close()
    repo.close()
    grip.close()
    rtde_world.WORLDS.clear()


def _session(robot, device, repo, max_episode_s=0.0):
    cfg = SessionConfig(status_line=False, reset_noise_deg=0.0, max_episode_s=max_episode_s, record_images=False)
    session = TeleopSession(robot, device, None, repo, "pouring", cfg)
    session.recorded_before_fault = 0
    session.holds = []
    step = session.step.step

    def counting(sample, state, now):
        out = step(sample, state, now)
        session.recorded_before_fault += bool(out.engaged)
        session.holds.append(out.hold_reason)
        return out

    session.step.step = counting
    return session


def _assert_consistent_and_empty(repo):
    rep = repo.check()
    assert rep.ok, rep.lines()
    assert repo.episodes() == [] and not rep.active_partials
    assert not list((repo.root / "episodes").glob("*/*.partial*"))


def _still(world):
    last = [(n, a) for _, n, a in world.calls if n in ("speedJ", "speedStop")]
    return np.allclose(world.qd, 0.0) and last and (last[-1][0] == "speedStop" or not np.any(last[-1][1][0]))


def test_robot_connection_dropping_mid_episode_holds_discards_and_says_so(rig):
    world, _, robot, repo = rig

    def drop(i):
        if i == 15:
            world.connected = False

    session = _session(robot, OperatorStream(robot, on_read=drop), repo)
    with pytest.raises(ConnectionLostError, match=r"connection to the UR controller at .* lost .*reconnect"):
        session.run_episode(seed=0)
    assert session.recorded_before_fault > 5  # an episode was being recorded when the connection dropped
    assert _still(world)
    assert world.names()[-1] != "speedJ" or not np.any(world.last("speedJ")[0])
    _assert_consistent_and_empty(repo)


def test_gripper_socket_answering_garbage_holds_discards_and_says_so(rig):
    world, grip, robot, repo = rig

    def garble(i):
        if i == 15:
            grip.mode = "garbage"

    session = _session(robot, OperatorStream(robot, on_read=garble), repo)
    with pytest.raises(ConnectionLostError, match=r"Robotiq gripper at .*(non-ASCII|without a line end|answered)"):
        session.run_episode(seed=0)
    assert session.recorded_before_fault > 5
    assert _still(world)
    _assert_consistent_and_empty(repo)


def test_controller_stream_stalling_holds_the_arm_and_saves_only_the_live_part(rig):
    world, _, robot, repo = rig
    device = OperatorStream(robot, stall_after=12)
    session = _session(robot, device, repo, max_episode_s=0.8)
    res = session.run_episode(seed=0)
    assert res.outcome == "saved" and res.reason == "timeout"
    assert _still(world)  # the stale stream left the arm at zero velocity
    # recorded: the 12 live ticks, the ticks while the frozen sample is younger than stale_timeout_s (0.1 s
    # = 5 ticks of 0.02 s, +1 for timing), and the final done step; every later tick held as stale_sample
    fresh_ticks = round(session.step.config.stale_timeout_s / robot.control_period_s) + 1
    assert 12 < res.steps <= 12 + fresh_ticks + 1, res.steps
    assert session.holds[-1] == "stale_sample" and session.holds.count("stale_sample") >= 10, session.holds
    rep = repo.check()
    assert rep.ok, rep.lines()
    ep = repo.load(res.episode_id, verify=True)
    assert len(ep.action) == res.steps and ep.done[-1]

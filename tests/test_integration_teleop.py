"""The teleop session at its seams: engage ramp on hardware, console pause, key help, camera lifetime."""

import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from fakes import pyrealsense2 as fake_rs
from fakes import rtde_control, rtde_receive, rtde_world
from teleskill.cameras.realsense import RealSenseCamera
from teleskill.cli import app
from teleskill.console.hub import ConsoleHub
from teleskill.constraints import mode_base_joints
from teleskill.devices.base import ControllerSample
from teleskill.devices.keymap import KEY_HELP
from teleskill.devices.replay import ReplayDevice
from teleskill.devices.trace import write_trace
from teleskill.errors import ConnectionLostError, SafetyStop
from teleskill.geometry.frames import VRCalibration
from teleskill.robots.robotiq import RobotiqConfig
from teleskill.robots.ur_rtde_robot import UR3Config, UR3Robot
from teleskill.sim import make_workcell
from teleskill.teleop.session import CameraImageSource, SessionConfig, TeleopSession

HOST = rtde_world.HOST
#: a fast controller loop for the fake arm: 0.02 rad per 0.02 s tick = 1 rad/s (the default speed clamp)
FAST_ARM = {"host": HOST, "rtde_frequency_hz": 250.0, "control_period_s": 0.02}


@pytest.fixture
def fake_ur(monkeypatch):
    monkeypatch.setitem(sys.modules, "rtde_control", rtde_control)
    monkeypatch.setitem(sys.modules, "rtde_receive", rtde_receive)
    monkeypatch.setitem(sys.modules, "pyrealsense2", fake_rs)
    fake_rs.reset()
    rtde_world.WORLDS.clear()
    yield lambda q: rtde_world.add(HOST, q=q)
    rtde_world.WORLDS.clear()


def _off_base(joint0_rad):
    return mode_base_joints("forward") + np.array([joint0_rad, 0, 0, 0, 0, 0])


def _hardware_session(ramp):
    robot = UR3Robot(UR3Config(**FAST_ARM), RobotiqConfig(enabled=False))
    robot.connect()
    dev = ReplayDevice([ControllerSample(0.0)])
    dev.connect()
    cfg = SessionConfig(status_line=False, reset_noise_deg=0.0, engage_ramp=ramp, ramp_step_rad=0.02)
    return robot, TeleopSession(robot, dev, None, None, "pouring", cfg)


def test_hardware_reset_ramps_to_the_base_pose_instead_of_jumping(fake_ur):
    world = fake_ur(_off_base(0.3))
    robot, session = _hardware_session(ramp=True)
    try:
        session.reset(seed=0)
        q = robot.state().q
    finally:
        robot.close()
    assert np.max(np.abs(q - mode_base_joints("forward"))) <= 0.011
    names = world.names()
    assert "moveJ" not in names and names.count("speedJ") >= 10  # small steps, not one joint move
    speeds = [np.max(np.abs(np.asarray(a[0]))) for _, n, a in world.calls if n == "speedJ"]
    assert max(speeds) <= 1.0 + 1e-9


def test_hardware_reset_refuses_a_far_start_without_ramp(fake_ur):
    q_far = _off_base(1.2)
    world = fake_ur(q_far)
    robot, session = _hardware_session(ramp=False)
    try:
        with pytest.raises(SafetyStop, match=r"refusing to engage: joint 0 is 1\.20 rad.*--ramp"):
            session.reset(seed=0)
        q = robot.state().q
    finally:
        robot.close()
    np.testing.assert_allclose(q, q_far, atol=1e-9)
    assert "moveJ" not in world.names()
    assert all(not np.any(a[0]) for _, n, a in world.calls if n == "speedJ")


def _spy_cameras(monkeypatch):
    calls = []
    connect, close = RealSenseCamera.connect, RealSenseCamera.close
    monkeypatch.setattr(RealSenseCamera, "connect", lambda self: (calls.append("connect"), connect(self))[1])
    monkeypatch.setattr(RealSenseCamera, "close", lambda self: (calls.append("close"), close(self))[1])
    return calls


def test_teleop_cli_on_ur3_ramps_records_and_closes_the_camera(fake_ur, tmp_path, monkeypatch):
    world = fake_ur(_off_base(0.2))
    calls = _spy_cameras(monkeypatch)
    trace = write_trace(tmp_path / "t.jsonl", [ControllerSample(0.01 * i) for i in range(5)])
    sets = [f"robot.{k}={v}" for k, v in FAST_ARM.items()] + ["gripper.enabled=false", "camera.width=64",
                                                               "camera.height=48"]
    args = ["teleop", "--robot", "ur3", "--device", "replay", "--trace", str(trace), "--max-episode-s", "0.2"]
    res = CliRunner().invoke(app, args + [a for s in sets for a in ("--set", s)])
    assert res.exit_code == 0, res.output
    assert "episode 0:" in res.output
    assert calls[0] == "connect" and calls[-1] == "close"
    # ramped from 0.2 rad away to the base pose plus the reset noise (+-5 deg per joint)
    assert np.max(np.abs(world.q - mode_base_joints("forward"))) < np.radians(5.0) + 0.011
    assert abs(world.q[0] - 0.2 - mode_base_joints("forward")[0]) > 0.1
    assert "moveJ" not in world.names()

    # --no-ramp from 1.2 rad away: refused with a clear message, the camera closed, the arm never moved
    world = fake_ur(_off_base(1.2))
    calls.clear()
    res = CliRunner().invoke(app, args + ["--no-ramp"] + [a for s in sets for a in ("--set", s)])
    assert res.exit_code == 1 and "refusing to engage" in res.output
    assert calls == ["connect", "close"]
    np.testing.assert_allclose(world.q, _off_base(1.2), atol=1e-9)


class FakeCamera:
    def __init__(self, log, name, fail=False):
        self.log, self.name, self.fail = log, name, fail

    def connect(self):
        if self.fail:
            raise ConnectionLostError(f"{self.name} is unplugged")
        self.log.append(("connect", self.name))

    def close(self):
        self.log.append(("close", self.name))


def test_camera_source_connect_closes_the_opened_ones_on_failure():
    log = []
    src = CameraImageSource({"rear": FakeCamera(log, "rear"), "front": FakeCamera(log, "front", fail=True)})
    with pytest.raises(ConnectionLostError, match="front is unplugged"):
        src.connect()
    assert log == [("connect", "rear"), ("close", "rear")]


def test_teleop_help_and_keyboard_start_show_the_keys(monkeypatch):
    runner = CliRunner()
    res = runner.invoke(app, ["teleop", "--help"], env={"COLUMNS": "160"})
    assert res.exit_code == 0
    for line in KEY_HELP.splitlines()[:4]:
        assert line.strip() in res.output
    import teleskill.devices.keyboard as kb

    def no_terminal(self):
        raise ConnectionLostError("no terminal in this test")

    monkeypatch.setattr(kb.KeyboardDevice, "connect", no_terminal)
    res = runner.invoke(app, ["teleop", "--device", "keyboard"])
    assert res.exit_code == 1 and "no terminal in this test" in res.output
    assert KEY_HELP in res.output


def test_console_pause_zeroes_the_next_teleop_command_in_the_sim(monkeypatch):
    wc = make_workcell("pouring", seed=0)
    try:
        robot = wc.robot
        wc.reset(0)
        cal = VRCalibration()
        q_vr = cal.from_robot_orientation(robot.state().tcp_quat)
        v_vr = cal.from_robot_velocity(np.array([0.04, 0.0, 0.0]))
        samples = [ControllerSample(k / 30, linear_velocity=v_vr, orientation=q_vr, trigger=1.0) for k in range(90)]
        dev = ReplayDevice(samples)
        dev.connect()
        hub = ConsoleHub()
        session = TeleopSession(robot, dev, None, None, "pouring", SessionConfig(status_line=False),
                                reset_fn=wc.reset, hub=hub)
        commands = []
        speed_j = robot.speed_j
        monkeypatch.setattr(robot, "speed_j", lambda qd, accel=1.2: (commands.append(np.array(qd)), speed_j(qd))[1])
        session.reset(0)
        session.begin_episode(0)
        results = []
        for k in range(20):
            if k == 8:
                hub.request_pause()
            if k == 14:
                hub.request_resume()
            results.append(session.tick())
    finally:
        wc.close()
    assert [r.paused for r in results] == [False] * 8 + [True] * 6 + [False] * 6
    assert all(np.any(c != 0) for c in commands[2:8])  # moving before the pause
    assert all(np.all(c == 0) for c in commands[8:14])  # the very next tick after the pause holds still
    assert any(np.any(c != 0) for c in commands[14:])
    controllers = [t["controller"] for t in hub.ticks()]
    assert controllers[8:14] == ["paused"] * 6 and controllers[2] == "operator"
    assert [e["kind"] for e in hub.events()] == ["pause", "resume"]

"""The workcell file reaches the teleop step and the executor: ``teleskill teleop`` and ``teleskill run``."""

import sys
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from fakes import pyrealsense2 as fake_rs
from fakes import rtde_control, rtde_receive, rtde_world
from teleskill.cli import app
from teleskill.constraints import mode_base_joints
from teleskill.devices.base import ControllerSample, Device
from teleskill.devices.trace import write_trace
from teleskill.errors import ConfigError
from teleskill.geometry.frames import VRCalibration
from teleskill.geometry.rotations import axis_angle_to_quat, matrix_to_quat, quat_mul
from teleskill.kinematics.ur_model import ur_model
from teleskill.robots.base import RobotState
from teleskill.teleop.from_workcell import executor_config, teleop_config
from teleskill.teleop.step import TeleopConfig, TeleopStep
from teleskill.workcell_config import load_workcell

HOST = rtde_world.HOST
WORKCELL = f"""
[robot]
host = "{HOST}"
tcp_offset = 0.15
max_joint_speed = 0.5
rtde_frequency_hz = 250.0
control_period_s = 0.02

[gripper]
enabled = false

[vr]
trigger_threshold = 0.7

[limits]
yaw = "code"

[limits.downward]
z = [0.05, 0.10]
"""


def _state(tcp_offset=0.127, pan_deg=44.0):
    """The arm at the forward base pose with the shoulder turned ``pan_deg`` (TCP yaw = gamma = pan)."""
    q = mode_base_joints("forward") + np.radians([pan_deg, 0, 0, 0, 0, 0])
    T = ur_model("ur3", tcp_offset).fk(q)
    return RobotState(q, T[:3, 3].copy(), matrix_to_quat(T[:3, :3]), 1.0, "forward", 0.0, np.zeros(6))


def _yawed_sample(state, yaw_deg, trigger=1.0):
    """A still controller asking for the TCP orientation turned ``yaw_deg`` about the base z axis."""
    goal = quat_mul(axis_angle_to_quat(np.array([0.0, 0.0, np.radians(yaw_deg)])), state.tcp_quat)
    return ControllerSample(0.0, orientation=VRCalibration().from_robot_orientation(goal), trigger=trigger)


@pytest.fixture
def toml(tmp_path):
    path = tmp_path / "workcell.toml"
    path.write_text(WORKCELL)
    return path


def test_workcell_limits_and_trigger_change_the_teleop_step(toml):
    wcfg = load_workcell(toml)
    cell_step, default_step = TeleopStep(teleop_config(wcfg, hardware=False)), TeleopStep(TeleopConfig())
    state = _state()
    gamma = 5  # CLIP_NAMES index of the forward yaw
    out_cell = cell_step.step(_yawed_sample(state, 4), state, 0.0)  # ask for gamma = 44 + 4 = 48 deg
    out_default = default_step.step(_yawed_sample(state, 4), state, 0.0)
    assert out_default.engaged and out_default.clipped[gamma]  # Table I: +-45 deg clips 48
    assert out_cell.engaged and not out_cell.clipped[gamma]  # the authors' code: +-50 deg does not
    assert not np.allclose(out_cell.qd, out_default.qd)
    # trigger 0.6 is above the default dead-man threshold (0.5) but below the file's 0.7
    assert default_step.step(_yawed_sample(state, 0, 0.6), state, 0.0).engaged
    held = cell_step.step(_yawed_sample(state, 0, 0.6), state, 0.0)
    assert not held.engaged and held.hold_reason == "deadman_released" and not np.any(held.qd)
    assert cell_step.executor.limits["downward"].z == (0.05, 0.10)
    assert cell_step.executor.limits["downward"].x == default_step.executor.limits["downward"].x


def test_hardware_flag_decides_tcp_offset_and_model(toml):
    wcfg = load_workcell(toml)
    hw, sim = executor_config(wcfg), executor_config(wcfg, hardware=False)
    assert hw.tcp_offset == 0.15 and sim.tcp_offset == 0.127
    assert hw.max_joint_speed_rad_s == sim.max_joint_speed_rad_s == 0.5


def test_improper_calibration_is_a_config_error(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[vr]\ncalibration_a = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]\n")
    with pytest.raises(ConfigError, match="reflection"):
        teleop_config(load_workcell(path))


def test_teleop_cli_builds_its_step_from_the_workcell(toml, tmp_path, monkeypatch):
    """``teleskill teleop --config``: the session gets a step with the file's yaw limits and threshold."""
    import teleskill.teleop.session as session_mod

    captured = {}

    class CapturingSession:
        def __init__(self, robot, device, images, repository, task, config, **kw):
            captured.update(kw, config=config)

        def run_episode(self, seed=None):
            return session_mod.EpisodeResult(outcome="empty", reason="operator")

    monkeypatch.setattr(session_mod, "TeleopSession", CapturingSession)
    trace = write_trace(tmp_path / "t.jsonl", [ControllerSample(0.0)])
    res = CliRunner().invoke(app, ["teleop", "--device", "replay", "--trace", str(trace), "--config", str(toml),
                                   "--set", "robot.engage_margin_rad=0.3"])
    assert res.exit_code == 0, res.output
    step = captured["step"]
    assert step.config.vr.trigger_threshold == 0.7 and step.config.executor.yaw_limits == "code"
    assert step.config.executor.tcp_offset == 0.127  # --robot sim keeps the simulator's TCP
    assert captured["config"].engage_margin_rad == 0.3 and captured["hub"] is None


class StillDevice(Device):
    def connect(self):
        pass

    def read(self, now):
        return ControllerSample(now)


def test_run_on_ur3_builds_executor_and_takeover_from_the_workcell(toml, monkeypatch):
    """``teleskill run --robot ur3 --config``: policy executor, teleop step and takeover use the file."""
    import teleskill.autonomy.run as run_mod
    from teleskill.autonomy.config import RunConfig

    monkeypatch.setitem(sys.modules, "rtde_control", rtde_control)
    monkeypatch.setitem(sys.modules, "rtde_receive", rtde_receive)
    monkeypatch.setitem(sys.modules, "pyrealsense2", fake_rs)
    fake_rs.reset()
    rtde_world.WORLDS.clear()
    rtde_world.add(HOST, q=mode_base_joints("forward"))
    monkeypatch.setattr("teleskill.devices.factory.make_device", lambda name, wcfg, **options: StillDevice())
    session = run_mod.build_session(RunConfig(robot="ur3", operator="keyboard"), SimpleNamespace(image_size=(64, 64)),
                                    workcell_config=load_workcell(toml))
    try:
        ro = session.rollout
        assert ro.executor.config.yaw_limits == "code" and ro.executor.config.tcp_offset == 0.15
        assert ro.executor.config.max_joint_speed_rad_s == 0.5
        assert ro.teleop_step.config.vr.trigger_threshold == 0.7
        assert ro.supervisor.config.vr.trigger_threshold == 0.7 and not ro.supervisor.config.help_haptic
        state = _state(0.15)
        goal = quat_mul(axis_angle_to_quat(np.array([0.0, 0.0, np.radians(4)])), state.tcp_quat)
        dquat = quat_mul(goal, np.array([-1.0, -1.0, -1.0, 1.0]) * state.tcp_quat)
        action = np.concatenate([np.zeros(3), dquat, [-1.0, 0.0]])
        assert not ro.executor.command(action, state).clipped["gamma"]
    finally:
        session.close()
        rtde_world.WORLDS.clear()

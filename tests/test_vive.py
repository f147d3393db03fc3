import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fakes import openvr as fake_openvr
from teleskill.constraints.limits import mode_base_joints
from teleskill.devices.vive import ViveDevice
from teleskill.errors import ConnectionLostError
from teleskill.geometry.frames import VRCalibration
from teleskill.kinematics.ur_model import ur_model
from teleskill.robots.base import RobotState
from teleskill.teleop.step import TeleopStep

MENU, GRIP, PAD = 1 << 1, 1 << 2, 1 << 32


@pytest.fixture
def vr(monkeypatch):
    monkeypatch.setitem(sys.modules, "openvr", fake_openvr)
    return fake_openvr.reset()


@pytest.fixture
def vive(vr):
    dev = ViveDevice()
    dev.connect()
    yield dev
    dev.close()


def test_pose_velocity_and_buttons(vive, vr):
    # controller turned 90 deg about the tracking frame's y (up) axis
    vr.matrix = [[0.0, 0.0, 1.0, 0.1], [0.0, 1.0, 0.0, 1.2], [-1.0, 0.0, 0.0, -0.3]]
    vr.velocity = (0.1, -0.2, 0.3)
    vr.trigger, vr.trackpad, vr.buttons = 0.8, (0.1, 0.9), PAD | GRIP
    s = vive.read(5.0)
    assert vive.controller_index == 3
    assert s.tracking_valid and s.timestamp == 5.0
    np.testing.assert_allclose(s.position, [0.1, 1.2, -0.3])
    np.testing.assert_allclose(s.linear_velocity, [0.1, -0.2, 0.3])
    np.testing.assert_allclose(np.abs(s.orientation), [0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)], atol=1e-9)
    assert s.trigger == pytest.approx(0.8)
    assert s.trackpad == pytest.approx((0.1, 0.9))
    assert s.trackpad_pressed and s.grip and not s.menu
    vr.buttons = MENU
    s = vive.read(5.1)
    assert s.menu and not s.grip and not s.trackpad_pressed


def test_steamvr_missing_is_one_clear_message(vr):
    vr.steamvr_running = False
    with pytest.raises(ConnectionLostError) as e:
        ViveDevice().connect()
    assert "SteamVR is not running" in str(e.value)
    assert e.value.__cause__ is None and e.value.__suppress_context__


def test_openvr_missing_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "openvr", None)
    with pytest.raises(ConnectionLostError, match=r"pip install 'teleskill\[vr\]'"):
        ViveDevice().connect()


def test_no_controller(vr):
    vr.controller_index = None
    with pytest.raises(ConnectionLostError, match="no VIVE controller"):
        ViveDevice().connect()
    assert vr.shutdowns == 1


def test_lost_pose_and_disconnect_are_invalid_not_errors(vive, vr):
    vr.trigger, vr.velocity = 1.0, (0.5, 0.0, 0.0)
    vr.pose_valid = False
    s = vive.read(1.0)
    assert not s.tracking_valid and s.trigger == 0.0
    np.testing.assert_array_equal(s.linear_velocity, np.zeros(3))
    vr.pose_valid, vr.connected = True, False
    assert not vive.read(1.1).tracking_valid
    vr.connected = True
    assert vive.read(1.2).tracking_valid  # controller found again
    vr.matrix = [[np.nan] * 4] * 3
    assert not vive.read(1.3).tracking_valid


def test_haptic_pulse(vive, vr):
    vive.haptic(0.5)
    vive.haptic(float("nan"))
    assert vr.haptics == [(3, 0, 1999)]


def _robot_state():
    q = mode_base_joints("forward")
    T = ur_model("ur3", tcp_offset=0.127).fk(q)
    return RobotState(q, T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_quat(), 1.0, "forward", 0.0)


def test_trigger_release_gives_zero_velocity_next_tick(vive, vr):
    step, state = TeleopStep(), _robot_state()
    # hold the controller so the calibrated target orientation is the tool's own
    r_vr = Rotation.from_quat(VRCalibration().from_robot_orientation(state.tcp_quat)).as_matrix()
    vr.matrix = [[*r_vr[i], 0.0] for i in range(3)]
    vr.velocity = (0.0, 0.0, 0.05)  # tracking z = robot +x
    vr.trigger = 1.0
    out = None
    for k in range(3):
        out = step.step(vive.read(k / 30), state, k / 30)
    assert out.engaged and np.any(out.qd != 0)
    vr.trigger = 0.0
    out = step.step(vive.read(3 / 30), state, 3 / 30)
    assert not out.engaged
    np.testing.assert_array_equal(out.qd, np.zeros(6))


def test_menu_long_press_reported_for_3s_and_discards(vive, vr):
    step, state = TeleopStep(), _robot_state()
    events = []
    vr.buttons = 0
    step.step(vive.read(0.0), state, 0.0)
    vr.buttons = MENU
    t = 0.0
    while t < 3.3:
        t += 1 / 30
        s = vive.read(t)
        assert s.menu
        events.append(step.step(s, state, t).episode_event)
    vr.buttons = 0
    events.append(step.step(vive.read(t + 1 / 30), state, t + 1 / 30).episode_event)
    assert [e for e in events if e] == ["discard"]

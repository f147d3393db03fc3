import io
import json

import numpy as np
import pytest

from teleskill.constraints.rotation import pose_angles
from teleskill.devices.base import ControllerSample
from teleskill.devices.keyboard import KEY_HELP, KeyboardDevice
from teleskill.devices.replay import ReplayDevice
from teleskill.devices.trace import SCHEMA_VERSION, TraceWriter, read_trace, write_trace
from teleskill.errors import DataError
from teleskill.geometry.frames import VRCalibration
from teleskill.teleop.buttons import ButtonLogic


class Keys:
    def __init__(self):
        self.pending = ""

    def __call__(self):
        out, self.pending = self.pending, ""
        return out


@pytest.fixture
def kb():
    keys = Keys()
    bell = io.StringIO()
    return KeyboardDevice(key_source=keys, bell=bell), keys, bell


def test_motion_keys_map_to_base_frame_through_calibration(kb):
    dev, keys, _ = kb
    calib = VRCalibration()
    for t, (key, expected) in enumerate({"w": [1, 0, 0], "a": [0, 1, 0], "f": [0, 0, -1]}.items()):
        keys.pending = key
        s = dev.read(10.0 + t)
        np.testing.assert_allclose(calib.to_robot_velocity(s.linear_velocity), np.array(expected) * 0.05, atol=1e-12)
        assert np.all(dev.read(10.5 + t).linear_velocity == 0)  # released after hold_s
    assert "w / s" in KEY_HELP and "space" in KEY_HELP


def test_deadman_toggles_and_orientation_is_mode_reference(kb):
    dev, keys, _ = kb
    calib = VRCalibration()
    assert dev.read(0.0).trigger == 0.0
    keys.pending = " "
    s = dev.read(0.1)
    assert s.trigger == 1.0
    # the held orientation maps to the forward reference pose (all constraint angles ~0)
    assert np.allclose(pose_angles(calib.to_robot_orientation(s.orientation), "forward"), 0.0, atol=1e-6)
    keys.pending = "2"
    s = dev.read(0.2)
    assert s.trackpad_pressed and s.trackpad == (0.0, -1.0)
    assert np.allclose(pose_angles(calib.to_robot_orientation(s.orientation), "downward"), 0.0, atol=1e-6)
    keys.pending = " "
    assert dev.read(0.3).trigger == 0.0


def test_grip_and_menu_events_through_button_logic(kb):
    dev, keys, _ = kb
    logic, events = ButtonLogic(), []

    def tick(t):
        s = dev.read(t)
        ev = logic.update(s.grip, s.trackpad, s.trackpad_pressed, s.menu, t)
        events.append((ev.grip_toggled, ev.mode_request, ev.episode_event))
        return s

    tick(0.0)
    keys.pending = "g"
    assert tick(0.1).grip
    t = 0.1
    for _ in range(20):
        t += 1 / 30
        tick(t)
    assert sum(e[0] for e in events) == 1  # toggled once, on release
    keys.pending = "x"
    held = []
    for _ in range(110):
        t += 1 / 30
        held.append(tick(t).menu)
    assert all(held[:90])  # the long press is reported held for 3 s
    assert [e[2] for e in events if e[2]] == ["discard"]
    keys.pending = "m"
    for _ in range(20):
        t += 1 / 30
        tick(t)
    assert [e[2] for e in events if e[2]] == ["discard", "save"]


def test_bell_for_haptic(kb):
    dev, _, bell = kb
    dev.haptic(1.0)
    assert bell.getvalue() == "\a"


def _samples(n=5, dt=0.1):
    return [
        ControllerSample(timestamp=100.0 + k * dt, linear_velocity=np.array([k, 0.0, 0.0]), trigger=1.0)
        for k in range(n)
    ]


def test_trace_roundtrip_and_header(tmp_path):
    path = write_trace(tmp_path / "t.jsonl", _samples(), meta={"device": "vive"})
    header, samples = read_trace(path)
    assert header["schema_version"] == SCHEMA_VERSION and header["device"] == "vive"
    assert [s.timestamp for s in samples] == pytest.approx([100.0, 100.1, 100.2, 100.3, 100.4])
    np.testing.assert_allclose(samples[3].linear_velocity, [3, 0, 0])


def test_trace_corruption_is_reported_with_line(tmp_path):
    path = tmp_path / "t.jsonl"
    write_trace(path, _samples(3))
    text = path.read_text()
    path.write_text(text[:-20])  # truncated last line
    with pytest.raises(DataError, match=r"t\.jsonl:4: corrupt or truncated"):
        read_trace(path)
    path.write_text('{"format": "something-else"}\n')
    with pytest.raises(DataError, match="not a teleskill controller trace"):
        read_trace(path)
    path.write_text(json.dumps({"format": "teleskill-controller-trace", "schema_version": 99}) + "\n")
    with pytest.raises(DataError, match="newer"):
        read_trace(path)
    with pytest.raises(DataError, match="does not exist"):
        read_trace(tmp_path / "missing.jsonl")


def test_trace_writer_refuses_nan(tmp_path):
    with TraceWriter(tmp_path / "t.jsonl") as w:
        with pytest.raises(ValueError):
            w.append(ControllerSample(timestamp=float("nan")))
        w.append(_samples(1)[0])
    assert len(read_trace(tmp_path / "t.jsonl")[1]) == 1


def test_replay_timing_restamp_and_end(tmp_path):
    path = write_trace(tmp_path / "t.jsonl", _samples(5, dt=0.1))
    dev = ReplayDevice(path)
    dev.connect()
    assert dev.duration_s == pytest.approx(0.4)
    t0 = 50.0
    got = {}
    for dt in (0.0, 0.05, 0.1, 0.25, 0.399, 0.4):
        s = dev.read(t0 + dt)
        assert s.timestamp == t0 + dt
        got[dt] = s.linear_velocity[0]
    assert got == {0.0: 0, 0.05: 0, 0.1: 1, 0.25: 2, 0.399: 3, 0.4: 4}
    assert not dev.finished
    end = dev.read(t0 + 0.5)
    assert dev.finished and end.trigger == 0.0
    np.testing.assert_array_equal(end.linear_velocity, np.zeros(3))


def test_replay_of_empty_trace_is_a_clear_error(tmp_path):
    path = write_trace(tmp_path / "t.jsonl", [])
    with pytest.raises(DataError, match="no samples"):
        ReplayDevice(path).connect()

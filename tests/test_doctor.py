import socket
import sys

import pytest
from typer.testing import CliRunner

from fakes import openvr as fake_openvr
from fakes import pyrealsense2 as fake_rs
from fakes import rtde_control, rtde_receive
from teleskill import doctor
from teleskill.cli import app


@pytest.fixture
def listeners():
    socks = []
    for _ in range(3):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        socks.append(s)
    yield [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()


@pytest.fixture
def fake_hardware(monkeypatch):
    for name, mod in {"rtde_control": rtde_control, "rtde_receive": rtde_receive, "openvr": fake_openvr,
                      "pyrealsense2": fake_rs}.items():  # fmt: skip
        monkeypatch.setitem(sys.modules, name, mod)
    fake_openvr.reset()
    fake_rs.reset()
    monkeypatch.setattr(doctor, "check_mujoco_render", lambda: doctor.Check("MuJoCo rendering", True, "stub"))


def _ports(ports):
    return ["--set", f"robot.rtde_port={ports[0]}", "--set", f"robot.dashboard_port={ports[1]}",
            "--set", f"robot.gripper_port={ports[2]}"]  # fmt: skip


def test_doctor_on_this_machine_reports_missing_pieces():
    res = CliRunner().invoke(app, ["doctor"])
    assert res.exit_code == 1, res.output
    lines = [ln for ln in res.output.splitlines() if ln.startswith("[")]
    assert len(lines) == 5
    assert lines[0].startswith("[FAIL] robot: no robot host configured")
    for ln in lines[1:]:
        assert ln.startswith("[ OK ]") or "pip install" in ln or "SteamVR" in ln or "camera" in ln, ln
    assert "checks failed" in res.output


def test_sim_only_passes_here():
    res = CliRunner().invoke(app, ["doctor", "--sim-only"])
    assert res.exit_code == 0, res.output
    assert "[ OK ] MuJoCo rendering" in res.output


def test_everything_present(fake_hardware, listeners):
    res = CliRunner().invoke(app, ["doctor", "--set", "robot.host=127.0.0.1", *_ports(listeners)])
    assert res.exit_code == 0, res.output
    assert res.output.count("[ OK ]") == 7 and "controller 3 tracked" in res.output


def test_closed_port_steamvr_and_camera_missing(fake_hardware, listeners):
    closed = listeners[1]
    fake_openvr.STATE.steamvr_running = False
    fake_rs.STATE.serials = ["999"]
    ports = [listeners[0], closed, listeners[2]]
    # close the dashboard listener so that connect is refused
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    refused = s.getsockname()[1]
    s.close()
    ports[1] = refused
    res = CliRunner().invoke(
        app, ["doctor", "--set", "robot.host=127.0.0.1", "--set", "camera.serial=123", *_ports(ports)]
    )
    assert res.exit_code == 1
    assert f"[FAIL] robot dashboard port: 127.0.0.1:{refused} not reachable" in res.output
    assert "[ OK ] robot RTDE port" in res.output
    assert "[FAIL] VIVE (OpenVR): SteamVR is not running" in res.output
    assert "[FAIL] RealSense camera: camera 123 not found" in res.output


def test_bad_config_exits_2(tmp_path):
    p = tmp_path / "w.toml"
    p.write_text("[robot]\nhostname = 'x'\n")
    res = CliRunner().invoke(app, ["doctor", "--config", str(p)])
    assert res.exit_code == 2

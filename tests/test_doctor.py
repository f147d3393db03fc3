import socket
import sys
import time

import pytest
from typer.testing import CliRunner

from fakes import openvr as fake_openvr
from fakes import pyrealsense2 as fake_rs
from fakes import rtde_control, rtde_receive, ur_server
from fakes.robotiq_server import FakeRobotiqServer
from teleskill import doctor
from teleskill.cli import app


@pytest.fixture
def controller():
    """Fake controller ports on one free loopback address: RTDE on 30004, dashboard and URCap anywhere."""
    rtde = ur_server.serve_on_free_host(ur_server.rtde())
    dash = ur_server.FakeServer(ur_server.dashboard(), rtde.host)
    grip = FakeRobotiqServer(host=rtde.host)
    yield rtde.host, [rtde.port, dash.port, grip.port]
    for srv in (rtde, dash, grip):
        srv.close()


@pytest.fixture
def fake_hardware(monkeypatch):
    for name, mod in {"rtde_control": rtde_control, "rtde_receive": rtde_receive, "openvr": fake_openvr,
                      "pyrealsense2": fake_rs}.items():  # fmt: skip
        monkeypatch.setitem(sys.modules, name, mod)
    fake_openvr.reset()
    fake_rs.reset()
    monkeypatch.setattr(doctor, "check_mujoco_render", lambda: doctor.Check("MuJoCo rendering", True, "stub"))


def _ports(host, ports):
    return ["--set", f"robot.host={host}", "--set", f"robot.rtde_port={ports[0]}",
            "--set", f"robot.dashboard_port={ports[1]}", "--set", f"robot.gripper_port={ports[2]}"]  # fmt: skip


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


def test_everything_present(fake_hardware, controller):
    host, ports = controller
    res = CliRunner().invoke(app, ["doctor", *_ports(host, ports)])
    assert res.exit_code == 0, res.output
    assert res.output.count("[ OK ]") == 7 and "controller 3 tracked" in res.output
    assert "URControl 5.11.1" in res.output and "Universal Robots Dashboard Server" in res.output


def test_closed_port_steamvr_and_camera_missing(fake_hardware, controller):
    host, ports = controller
    fake_openvr.STATE.steamvr_running = False
    fake_rs.STATE.serials = ["999"]
    s = socket.socket()  # a port on which nothing listens: connect is refused
    s.bind((host, 0))
    refused = s.getsockname()[1]
    s.close()
    ports = [ports[0], refused, ports[2]]
    res = CliRunner().invoke(app, ["doctor", "--set", "camera.serial=123", *_ports(host, ports)])
    assert res.exit_code == 1
    assert f"[FAIL] robot dashboard port: UR dashboard server at {host}:{refused} is not reachable" in res.output
    assert "[ OK ] robot RTDE port" in res.output
    assert "[FAIL] VIVE (OpenVR): SteamVR is not running" in res.output
    assert "[FAIL] RealSense camera: camera 123 not found" in res.output


@pytest.mark.parametrize("handler", ["silent", "garbage"])
def test_an_endpoint_that_only_accepts_does_not_pass(fake_hardware, handler):
    """Issue 19 item 5: the port checks were a bare TCP connect, so anything listening passed."""
    h = getattr(ur_server, handler)
    rtde = ur_server.serve_on_free_host(h)
    others = [ur_server.FakeServer(h, rtde.host) for _ in range(2)]
    try:
        t0 = time.monotonic()
        res = CliRunner().invoke(app, ["doctor", "--set", "robot.connect_timeout_s=0.3",
                                       *_ports(rtde.host, [rtde.port, others[0].port, others[1].port])])
        assert time.monotonic() - t0 < 5.0
    finally:
        for srv in (rtde, *others):
            srv.close()
    assert res.exit_code == 1, res.output
    for label in ("RTDE", "dashboard", "Robotiq gripper (URCap)"):
        assert f"[FAIL] robot {label} port: " in res.output, res.output
    if handler == "silent":
        assert "did not answer the RTDE protocol-version request within 0.3 s" in res.output
        assert "did not send the dashboard server's greeting" in res.output
        assert "did not answer 'GET ACT'" in res.output
    else:
        assert "that is not a" in res.output


NOT_A_ROTATION = "[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]"  # a reflection, det -1


@pytest.mark.parametrize("setting, says", [
    ("robot.max_joint_speed = nan", "robot.max_joint_speed"),
    ("vr.calibration_a = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, nan]]", "calibration"),
    (f"vr.calibration_b = {NOT_A_ROTATION}", "reflection"),
    ("vr.calibration_a = [[0.5, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]", "not orthonormal"),
    ("robot.rtde_port = 40004", "30004 only"),
])  # fmt: skip
def test_doctor_refuses_what_teleop_refuses(tmp_path, setting, says):
    """Issue 19 item 5: doctor passed a NaN speed limit and a NaN or non-rotation calibration."""
    from teleskill.errors import ConfigError
    from teleskill.teleop.from_workcell import teleop_config
    from teleskill.workcell_config import load_workcell

    section, line = setting.split(".", 1)
    p = tmp_path / "w.toml"
    p.write_text(f"[{section}]\n{line}\n")
    res = CliRunner().invoke(app, ["doctor", "--config", str(p), "--sim-only"])
    assert res.exit_code == 2, res.output
    assert says in res.output and "Traceback" not in res.output
    with pytest.raises(ConfigError, match=says):  # the one validation teleop and run load through
        teleop_config(load_workcell(p))


def test_bad_config_exits_2(tmp_path):
    p = tmp_path / "w.toml"
    p.write_text("[robot]\nhostname = 'x'\n")
    res = CliRunner().invoke(app, ["doctor", "--config", str(p)])
    assert res.exit_code == 2

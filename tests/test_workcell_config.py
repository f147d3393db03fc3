import re
from pathlib import Path

import pytest

from teleskill.config import dump_toml
from teleskill.errors import ConfigError
from teleskill.workcell_config import WorkcellConfig, load_workcell

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "configs" / "workcell.example.toml"


def test_defaults_hold_no_address():
    cfg = load_workcell()
    assert cfg.robot.host == "" and cfg.camera.serial == ""
    assert cfg.robot.tcp_offset == pytest.approx(0.127)
    assert (cfg.robot.rtde_port, cfg.robot.dashboard_port, cfg.robot.gripper_port) == (30004, 29999, 63352)


def test_example_is_the_paper_setup_and_overridable():
    cfg = load_workcell(EXAMPLE, ["robot.host=ur3.lab", "camera.fps=15", "vr.trigger_threshold=0.3"])
    assert cfg.robot.model == "ur3" and cfg.robot.host == "ur3.lab"
    assert (cfg.camera.width, cfg.camera.height, cfg.camera.fps) == (640, 480, 15)
    assert cfg.vr.calibration_a == [[0, 0, 1], [1, 0, 0], [0, 1, 0]]
    assert cfg.vr.trigger_threshold == 0.3
    assert load_workcell(EXAMPLE).robot.host == "192.168.1.10"


def test_roundtrip_through_toml(tmp_path):
    cfg = load_workcell(overrides=["limits.yaw=code", "robot.host=h"])
    p = tmp_path / "w.toml"
    p.write_text(dump_toml(cfg))
    assert load_workcell(p) == cfg


@pytest.mark.parametrize(
    "override, match",
    [
        ("robot.hots=x", "unknown key"),
        ("gripper.force=2.0", "gripper.force"),
        ("robot.command_timeout_s=0", r"robot.command_timeout_s = 0.0: must be a finite number in \(0, 10\]"),
        ("limits.yaw=other", "not one of"),
        ("vr.calibration_a=[[1, 0], [0, 1]]", "3x3"),
        ("limits.forward={x = [0.5, 0.4]}", "lo < hi"),
        ("limits.forward={q = [0, 1]}", "not a limit"),
    ],
)
def test_bad_values_name_the_field(override, match):
    with pytest.raises(ConfigError, match=match):
        load_workcell(overrides=[override])


def test_no_ip_literals_or_serials_in_src():
    ip = re.compile(r"\b(?:\d{1,3}\.){3}\d{1,3}\b")
    allowed = {"127.0.0.1", "0.0.0.0"}
    hits = []
    for f in (ROOT / "src" / "teleskill").rglob("*.py"):
        for n, line in enumerate(f.read_text().splitlines(), 1):
            hits += [f"{f.name}:{n}: {m}" for m in ip.findall(line) if m not in allowed]
    assert hits == []
    assert WorkcellConfig().robot.host == ""

"""``teleskill doctor``: check this machine and the workcell before a session, and say what to fix.

The workcell file is loaded with :func:`teleskill.workcell_config.load_workcell`, the same validation
``teleskill teleop`` and ``teleskill run`` use (ranges, NaN, rotation-matrix calibration, RTDE port), so
doctor refuses what teleop refuses. Checks (each prints one line, ``OK`` or what to do next): the robot
controller's ports, each spoken to in its own protocol within ``robot.connect_timeout_s`` so that an
endpoint that merely accepts does not pass (:mod:`teleskill.robots.ur_probe`: the RTDE protocol-version
request on 30004, the dashboard server's greeting on 29999, the Robotiq URCap's reply to ``GET ACT`` on
63352; only when ``robot.host`` is set), ur_rtde importable, the OpenVR runtime with a tracked controller, pyrealsense2 with the
configured camera, and MuJoCo offscreen rendering (one tiny frame in a subprocess with a timeout).
``--sim-only`` checks just what the simulator needs. The exit code is 1 when a check fails.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import typer

from teleskill.errors import TeleskillError
from teleskill.robots import ur_probe
from teleskill.workcell_config import WorkcellConfig, load_workcell

_RENDER_SCRIPT = """
import mujoco
m = mujoco.MjModel.from_xml_string(
    "<mujoco><worldbody><light pos='0 0 1'/><geom type='sphere' size='0.1'/></worldbody></mujoco>")
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 32, 32)
r.update_scene(d)
img = r.render()
print(mujoco.__version__, img.shape[0], img.shape[1], int(img.max()))
"""

_RENDER_HINT = (
    "set MUJOCO_GL=egl (Mesa EGL: apt-get install libegl1 libgl1-mesa-dri) or MUJOCO_GL=osmesa "
    "(apt-get install libosmesa6)"
)


@dataclass
class Check:
    """One doctor line.

    Attributes:
        name: what was checked.
        ok: whether it passed.
        detail: the finding when ok, otherwise what to do next.
    """

    name: str
    ok: bool
    detail: str

    def line(self) -> str:
        return f"[{' OK ' if self.ok else 'FAIL'}] {self.name}: {self.detail}"


def check_port(probe, host: str, port: int, name: str, timeout_s: float = 1.0) -> Check:
    """Run ``probe(host, port, timeout_s)`` (one of :mod:`teleskill.robots.ur_probe`); its answer or error."""
    try:
        return Check(name, True, f"{host}:{port} answers: {probe(host, port, timeout_s)}")
    except TeleskillError as e:
        return Check(name, False, str(e))


def check_robot_ports(cfg: WorkcellConfig) -> list[Check]:
    """The controller's RTDE, dashboard and (when a gripper is enabled) URCap gripper ports, each in its
    protocol within ``robot.connect_timeout_s``."""
    r = cfg.robot
    if not r.host:
        return [Check("robot", False, "no robot host configured: set robot.host in your workcell file "
                      "(see configs/workcell.example.toml) or pass --set robot.host=ADDRESS")]
    ports = [("RTDE", ur_probe.rtde_handshake, r.rtde_port), ("dashboard", ur_probe.dashboard_greeting,
                                                             r.dashboard_port)]
    if cfg.gripper.enabled:
        ports.append(("Robotiq gripper (URCap)", ur_probe.robotiq_reply, r.gripper_port))
    return [check_port(probe, r.host, port, f"robot {label} port", r.connect_timeout_s) for label, probe, port in ports]


def check_ur_rtde() -> Check:
    """ur_rtde's ``rtde_control`` and ``rtde_receive`` import."""
    try:
        importlib.import_module("rtde_control")
        importlib.import_module("rtde_receive")
    except ImportError as e:
        return Check("ur_rtde", False, f"not importable ({e}): pip install 'teleskill[ur]'")
    return Check("ur_rtde", True, "rtde_control and rtde_receive import")


def check_openvr(cfg: WorkcellConfig | None = None) -> Check:
    """The OpenVR runtime runs and tracks a controller (configured by the workcell's ``[vr]`` section)."""
    from teleskill.devices.vive import ViveDevice

    dev = ViveDevice(cfg.vr if cfg is not None else None)
    try:
        dev.connect()
    except TeleskillError as e:
        return Check("VIVE (OpenVR)", False, str(e))
    try:
        tracked = dev.read(0.0).tracking_valid
        index = dev.controller_index
    finally:
        dev.close()
    if not tracked:
        return Check("VIVE (OpenVR)", False, f"controller {index} found but not tracked: "
                     "bring it into view of the base stations")
    return Check("VIVE (OpenVR)", True, f"controller {index} tracked")


def check_realsense(cfg: WorkcellConfig) -> Check:
    """pyrealsense2 imports and the configured camera (or any, when no serial is set) is plugged in."""
    from teleskill.cameras.realsense import list_serials

    try:
        serials = list_serials()
    except TeleskillError as e:
        return Check("RealSense camera", False, str(e))
    except RuntimeError as e:
        return Check("RealSense camera", False, f"librealsense failed ({e}); re-plug the camera")
    want = cfg.camera.serial
    if not serials:
        return Check("RealSense camera", False, "no camera found: plug the D435 into a USB 3 port")
    if want and want not in serials:
        return Check("RealSense camera", False, f"camera {want} not found (connected: {serials}); "
                     "fix camera.serial in your workcell file")
    return Check("RealSense camera", True, f"found {want or serials[0]}")


def check_mujoco_render(timeout_s: float = 60.0) -> Check:
    """Render one 32x32 frame offscreen in a subprocess (a broken GL stack cannot hang or kill us)."""
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("PYOPENGL_PLATFORM", env["MUJOCO_GL"])
    name = f"MuJoCo rendering (MUJOCO_GL={env['MUJOCO_GL']})"
    try:
        out = subprocess.run(
            [sys.executable, "-c", _RENDER_SCRIPT], env=env, capture_output=True, text=True, timeout=timeout_s
        )
    except subprocess.TimeoutExpired:
        return Check(name, False, f"a 32x32 render did not finish within {timeout_s:.0f} s; {_RENDER_HINT}")
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["no output"])[-1]
        return Check(name, False, f"offscreen rendering failed ({last}); {_RENDER_HINT}")
    version, h, w, peak = out.stdout.split()
    if (int(h), int(w)) != (32, 32) or int(peak) == 0:
        return Check(name, False, f"the test render came back {h}x{w} and black; {_RENDER_HINT}")
    return Check(name, True, f"mujoco {version} renders offscreen")


def run_checks(cfg: WorkcellConfig, sim_only: bool = False) -> list[Check]:
    """All checks for the simulator (``sim_only``) or the real workcell, in display order."""
    checks = [check_mujoco_render()]
    if sim_only:
        return checks
    return [*check_robot_ports(cfg), check_ur_rtde(), check_openvr(cfg), check_realsense(cfg), *checks]


def register(app: typer.Typer) -> None:
    """Add the ``doctor`` verb."""

    @app.command()
    def doctor(
        config: Path | None = typer.Option(None, "--config", help="Workcell TOML (robot host, camera serial, ...)."),
        set_: list[str] = typer.Option([], "--set", help="Override a workcell setting, e.g. robot.host=ADDRESS."),
        sim_only: bool = typer.Option(False, "--sim-only", help="Check only what the simulator needs."),
    ) -> None:
        """Check the robot, gripper, VIVE, camera and MuJoCo rendering; print what to fix.
        Exit code 1 when something required is missing."""
        try:
            cfg = load_workcell(config, set_)
        except TeleskillError as e:
            typer.echo(f"doctor: {e}", err=True)
            raise typer.Exit(2) from e
        checks = run_checks(cfg, sim_only=sim_only)
        for c in checks:
            typer.echo(c.line())
        failed = [c for c in checks if not c.ok]
        if failed:
            typer.echo(f"{len(failed)} of {len(checks)} checks failed: fix the FAIL lines above.")
            raise typer.Exit(1)
        typer.echo(f"all {len(checks)} checks passed.")

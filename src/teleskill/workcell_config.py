"""The one-file configuration of a real workcell: UR arm, Robotiq gripper, camera, VR calibration, limits.

Load it with :func:`load_workcell` (defaults in code, then the TOML file, then ``--set key=value``
overrides such as ``robot.host=...``). ``configs/workcell.example.toml`` holds the paper's setup.

No network address or serial number lives in code: the defaults are empty, and the drivers say
"set robot.host in your workcell file" when one is needed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from teleskill.config import load_config
from teleskill.errors import ConfigError

#: OpenVR -> robot base axes permutation (robot = (vr_z, vr_x, vr_y)), applied as ``A @ R_vr @ B``.
DEFAULT_CALIBRATION_A = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
#: Fixed controller-to-tool rotation offset of the authors' setup.
DEFAULT_CALIBRATION_B = [[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]]


@dataclass
class RobotConfig:
    """The UR arm and its controller.

    Attributes:
        model: kinematic model name (``ur3``, ``ur3e``).
        host: controller address; empty until set in the workcell file.
        rtde_frequency_hz: RTDE rate [Hz]: 125 on CB-series, 500 on e-Series.
        rtde_port: RTDE port (30004).
        dashboard_port: dashboard server port (29999).
        gripper_port: Robotiq URCap socket port (63352).
        tcp_offset: TCP offset along the flange z axis [m] (the paper adds 127 mm).
        command_timeout_s: a ``speed_j`` command older than this [s] is replaced by zero velocity.
        max_joint_speed: clamp on every commanded joint speed [rad/s].
        speedj_accel: joint acceleration passed to ``speedJ`` [rad/s^2].
        watchdog_min_hz: RTDE watchdog rate [Hz]; the controller stops the arm when the host goes silent.
        control_period_s: period of the caller's loop paced by ``Robot.sync`` [s] (1/30 for 30 Hz).
        engage_margin_rad: largest joint difference [rad] accepted when teleoperation or autonomy starts.
        ramp_step_rad: joint step per control tick [rad] of the engage ramp.
    """

    model: str = "ur3"
    host: str = ""
    rtde_frequency_hz: float = 125.0
    rtde_port: int = 30004
    dashboard_port: int = 29999
    gripper_port: int = 63352
    tcp_offset: float = 0.127
    command_timeout_s: float = 0.1
    max_joint_speed: float = 1.0
    speedj_accel: float = 1.2
    watchdog_min_hz: float = 10.0
    control_period_s: float = 1.0 / 30.0
    engage_margin_rad: float = 0.8
    ramp_step_rad: float = 0.01


@dataclass
class GripperConfig:
    """The Robotiq 2F-85 driven through the URCap socket.

    Attributes:
        enabled: whether a gripper is attached.
        speed: finger speed, normalised 0..1 (raw 0..255).
        force: grip force, normalised 0..1 (raw 0..255).
        timeout_s: socket timeout of one request [s].
        activation_timeout_s: longest wait for activation to complete [s].
    """

    enabled: bool = True
    speed: float = 1.0
    force: float = 0.5
    timeout_s: float = 1.0
    activation_timeout_s: float = 5.0


@dataclass
class CameraConfig:
    """The RealSense colour camera (the paper: D435, 640x480 at 30 fps).

    Attributes:
        serial: camera serial number; empty = the first camera found.
        width: image width [px].
        height: image height [px].
        fps: frame rate [Hz].
        timeout_s: longest wait for one frame [s].
    """

    serial: str = ""
    width: int = 640
    height: int = 480
    fps: int = 30
    timeout_s: float = 1.0


@dataclass
class VRConfig:
    """The VIVE controller and its calibration to the robot base frame.

    Attributes:
        calibration_a: 3x3 rotation from the tracking frame to the robot base frame (row-major).
        calibration_b: 3x3 fixed controller-to-tool rotation (row-major); ``R_tool = A @ R_vr @ B``.
        trigger_threshold: trigger value (0..1) above which the dead-man is held.
    """

    calibration_a: list[list[float]] = field(default_factory=lambda: [r[:] for r in DEFAULT_CALIBRATION_A])
    calibration_b: list[list[float]] = field(default_factory=lambda: [r[:] for r in DEFAULT_CALIBRATION_B])
    trigger_threshold: float = 0.5


@dataclass
class LimitsConfig:
    """Optional overrides of the per-mode workspace limits (``teleskill.constraints``).

    Attributes:
        yaw: ``"paper"`` (forward gamma -45..45 deg, Table I) or ``"code"`` (the authors' -50..50 deg).
        forward: overrides for the forward mode, e.g. ``{x = [0.38, 0.53], gamma_deg = [-45, 45]}``;
            keys ``x``, ``y``, ``z`` [m] and ``alpha_deg``, ``beta_deg``, ``gamma_deg`` [deg], each ``[lo, hi]``.
        downward: the same for the downward mode.
    """

    yaw: Literal["paper", "code"] = "paper"
    forward: dict[str, list[float]] = field(default_factory=dict)
    downward: dict[str, list[float]] = field(default_factory=dict)


@dataclass
class WorkcellConfig:
    """Everything about one physical workcell, in one TOML file."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    vr: VRConfig = field(default_factory=VRConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)


_LIMIT_KEYS = ("x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg")


def _check(cfg: WorkcellConfig, source: str) -> WorkcellConfig:
    r = cfg.robot
    if r.rtde_frequency_hz <= 0 or r.command_timeout_s <= 0 or r.control_period_s <= 0:
        raise ConfigError(f"{source}: robot.rtde_frequency_hz, command_timeout_s and control_period_s must be > 0")
    if r.max_joint_speed <= 0 or r.engage_margin_rad <= 0 or r.ramp_step_rad <= 0:
        raise ConfigError(f"{source}: robot.max_joint_speed, engage_margin_rad and ramp_step_rad must be > 0")
    for name in ("speed", "force"):
        if not 0.0 <= getattr(cfg.gripper, name) <= 1.0:
            raise ConfigError(f"{source}: gripper.{name} is normalised: give a value in 0..1")
    for name in ("calibration_a", "calibration_b"):
        m = getattr(cfg.vr, name)
        if len(m) != 3 or any(len(row) != 3 for row in m):
            raise ConfigError(f"{source}: vr.{name} must be a 3x3 matrix (three rows of three numbers)")
    for mode in ("forward", "downward"):
        for key, rng in getattr(cfg.limits, mode).items():
            if key not in _LIMIT_KEYS:
                raise ConfigError(f"{source}: limits.{mode}.{key} is not a limit; valid: {list(_LIMIT_KEYS)}")
            if len(rng) != 2 or not rng[0] < rng[1]:
                raise ConfigError(f"{source}: limits.{mode}.{key} must be [lo, hi] with lo < hi, got {rng}")
    return cfg


def load_workcell(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> WorkcellConfig:
    """Load and check a workcell configuration.

    Args:
        path: TOML (or JSON) workcell file; None = defaults only.
        overrides: dotted ``key=value`` overrides, e.g. ``["robot.host=ur3.local"]``.

    Returns:
        The checked configuration. Raises :class:`teleskill.errors.ConfigError` naming the bad field.
    """
    cfg = load_config(WorkcellConfig, path, overrides)
    return _check(cfg, str(path) if path is not None else "workcell defaults")

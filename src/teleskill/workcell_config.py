"""The one-file configuration of a real workcell: UR arm, Robotiq gripper, camera, VR calibration, limits.

Load it with :func:`load_workcell` (defaults in code, then the TOML file, then ``--set key=value``
overrides such as ``robot.host=...``). ``configs/workcell.example.toml`` holds the paper's setup.
Every field is range-checked when the config is built (:class:`teleskill.config.Config`: NaN, infinity,
sign and bounds), so ``teleskill doctor`` and ``teleskill teleop`` share one validation of the file;
semantic checks that need more than one field live in each section's ``check()``.

No network address or serial number lives in code: the defaults are empty, and the drivers say
"set robot.host in your workcell file" when one is needed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from teleskill.config import Config, load_config, num
from teleskill.errors import ConfigError

#: OpenVR -> robot base axes permutation (robot = (vr_z, vr_x, vr_y)), applied as ``A @ R_vr @ B``.
DEFAULT_CALIBRATION_A = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
#: Fixed controller-to-tool rotation offset of the authors' setup.
DEFAULT_CALIBRATION_B = [[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]]
#: the keys of a per-mode limit override.
_LIMIT_KEYS = ("x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg")


@dataclass
class RobotConfig(Config):
    """The UR arm and its controller.

    Attributes:
        model: kinematic model name (``ur3``, ``ur3e``).
        host: controller address; empty until set in the workcell file.
        rtde_frequency_hz: RTDE rate [Hz]: 125 on CB-series, 500 on e-Series.
        rtde_port: RTDE port: 30004, the only one ur_rtde connects to (its interfaces take no port), so any
            other value is refused rather than silently ignored.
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
        connect_timeout_s: deadline [s] of the RTDE handshake that ``connect`` runs before ur_rtde's own
            (unbounded) connect, and of each ``teleskill doctor`` port conversation.
    """

    model: str = "ur3"
    host: str = ""
    rtde_frequency_hz: float = num(125.0, gt=0.0, le=500.0)
    rtde_port: int = num(30004, ge=1, le=65535)
    dashboard_port: int = num(29999, ge=1, le=65535)
    gripper_port: int = num(63352, ge=1, le=65535)
    tcp_offset: float = num(0.127, ge=0.0, le=1.0)
    command_timeout_s: float = num(0.1, gt=0.0, le=10.0)
    max_joint_speed: float = num(1.0, gt=0.0, le=3.2)
    speedj_accel: float = num(1.2, gt=0.0, le=40.0)
    watchdog_min_hz: float = num(10.0, gt=0.0, le=500.0)
    control_period_s: float = num(1.0 / 30.0, gt=0.0, le=1.0)
    engage_margin_rad: float = num(0.8, gt=0.0, le=6.3)
    ramp_step_rad: float = num(0.01, gt=0.0, le=0.5)
    connect_timeout_s: float = num(1.0, gt=0.0, le=60.0)

    def check(self) -> None:
        from teleskill.kinematics.ur_params import UR_PARAMS
        from teleskill.robots.ur_probe import RTDE_PORT

        if self.model not in UR_PARAMS:
            raise ConfigError(f"robot.model {self.model!r} is not a known arm; valid: {sorted(UR_PARAMS)}")
        if self.rtde_port != RTDE_PORT:
            raise ConfigError(
                f"robot.rtde_port = {self.rtde_port}: ur_rtde connects RTDE to port {RTDE_PORT} only (its "
                f"interfaces take no port); set robot.rtde_port = {RTDE_PORT}, forwarding that port to the controller "
                "if it sits behind a NAT"
            )


@dataclass
class GripperConfig(Config):
    """The Robotiq 2F-85 driven through the URCap socket.

    Attributes:
        enabled: whether a gripper is attached.
        speed: finger speed, normalised 0..1 (raw 0..255).
        force: grip force, normalised 0..1 (raw 0..255).
        timeout_s: socket timeout of one request [s].
        activation_timeout_s: longest wait for activation to complete [s].
    """

    enabled: bool = True
    speed: float = num(1.0, ge=0.0, le=1.0)
    force: float = num(0.5, ge=0.0, le=1.0)
    timeout_s: float = num(1.0, gt=0.0, le=60.0)
    activation_timeout_s: float = num(5.0, gt=0.0, le=600.0)


@dataclass
class CameraConfig(Config):
    """The RealSense colour camera (the paper: D435, 640x480 at 30 fps).

    Attributes:
        serial: camera serial number; empty = the first camera found.
        width: image width [px].
        height: image height [px].
        fps: frame rate [Hz].
        timeout_s: longest wait for one frame [s].
    """

    serial: str = ""
    width: int = num(640, ge=1, le=8192)
    height: int = num(480, ge=1, le=8192)
    fps: int = num(30, ge=1, le=1000)
    timeout_s: float = num(1.0, gt=0.0, le=60.0)


@dataclass
class VRConfig(Config):
    """The VIVE controller and its calibration to the robot base frame.

    Attributes:
        calibration_a: 3x3 rotation from the tracking frame to the robot base frame (row-major).
        calibration_b: 3x3 fixed controller-to-tool rotation (row-major); ``R_tool = A @ R_vr @ B``.
        trigger_threshold: trigger value (0..1) above which the dead-man is held.
    """

    calibration_a: list[list[float]] = num(DEFAULT_CALIBRATION_A, ge=-1.0, le=1.0)
    calibration_b: list[list[float]] = num(DEFAULT_CALIBRATION_B, ge=-1.0, le=1.0)
    trigger_threshold: float = num(0.5, ge=0.0, lt=1.0)

    def check(self) -> None:
        for name in ("calibration_a", "calibration_b"):
            m = getattr(self, name)
            if len(m) != 3 or any(len(row) != 3 for row in m):
                raise ConfigError(f"vr.{name} must be a 3x3 matrix (three rows of three numbers)")
        from teleskill.geometry.frames import VRCalibration

        try:  # a proper rotation each: finite, orthonormal, det +1 (what teleop needs)
            VRCalibration(self.calibration_a, self.calibration_b)
        except ConfigError as e:
            raise ConfigError(f"vr.calibration_a/b: {e}") from None


@dataclass
class LimitsConfig(Config):
    """Optional overrides of the per-mode workspace limits (``teleskill.constraints``).

    Attributes:
        yaw: ``"paper"`` (forward gamma -45..45 deg, Table I) or ``"code"`` (the authors' -50..50 deg).
        forward: overrides for the forward mode, e.g. ``{x = [0.38, 0.53], gamma_deg = [-45, 45]}``;
            keys ``x``, ``y``, ``z`` [m] and ``alpha_deg``, ``beta_deg``, ``gamma_deg`` [deg], each ``[lo, hi]``.
        downward: the same for the downward mode.
    """

    yaw: Literal["paper", "code"] = "paper"
    forward: dict[str, list[float]] = num({}, ge=-360.0, le=360.0)
    downward: dict[str, list[float]] = num({}, ge=-360.0, le=360.0)

    def check(self) -> None:
        for mode in ("forward", "downward"):
            for key, rng in getattr(self, mode).items():
                if key not in _LIMIT_KEYS:
                    raise ConfigError(f"limits.{mode}.{key} is not a limit; valid: {list(_LIMIT_KEYS)}")
                if len(rng) != 2 or not rng[0] < rng[1]:
                    raise ConfigError(f"limits.{mode}.{key} must be [lo, hi] with lo < hi, got {rng}")


@dataclass
class WorkcellConfig(Config):
    """Everything about one physical workcell, in one TOML file."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    vr: VRConfig = field(default_factory=VRConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)



def load_workcell(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> WorkcellConfig:
    """Load and check a workcell configuration.

    Args:
        path: TOML (or JSON) workcell file; None = defaults only.
        overrides: dotted ``key=value`` overrides, e.g. ``["robot.host=ur3.local"]``.

    Returns:
        The checked configuration. Raises :class:`teleskill.errors.ConfigError` naming the bad field.
    """
    source = str(path) if path is not None else "workcell defaults"
    try:
        return load_config(WorkcellConfig, path, overrides)
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None

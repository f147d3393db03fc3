"""The one-file configuration of a real workcell: UR arm, Robotiq gripper, camera, VR calibration, limits.

Each driver's section is declared beside its driver (``UR3Config`` in :mod:`teleskill.robots.ur_rtde_robot`,
``RobotiqConfig``, ``RealSenseConfig``, ``ViveConfig``); :class:`WorkcellConfig` composes them.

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

from teleskill.cameras.realsense import RealSenseConfig
from teleskill.config import Config, load_config, num
from teleskill.devices.vive import ViveConfig
from teleskill.errors import ConfigError
from teleskill.robots.robotiq import RobotiqConfig
from teleskill.robots.ur_rtde_robot import UR3Config

#: the keys of a per-mode limit override.
_LIMIT_KEYS = ("x", "y", "z", "alpha_deg", "beta_deg", "gamma_deg")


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
    """Everything about one physical workcell, in one TOML file: each driver's config, kept beside its driver.

    Attributes:
        robot: the UR arm (:class:`teleskill.robots.ur_rtde_robot.UR3Config`).
        gripper: the Robotiq 2F-85 (:class:`teleskill.robots.robotiq.RobotiqConfig`).
        camera: the RealSense camera (:class:`teleskill.cameras.realsense.RealSenseConfig`).
        vr: the VIVE controller, calibration and dead-man trigger (:class:`teleskill.devices.vive.ViveConfig`).
        limits: workspace limit overrides (:class:`LimitsConfig`).
    """

    robot: UR3Config = field(default_factory=UR3Config)
    gripper: RobotiqConfig = field(default_factory=RobotiqConfig)
    camera: RealSenseConfig = field(default_factory=RealSenseConfig)
    vr: ViveConfig = field(default_factory=ViveConfig)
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

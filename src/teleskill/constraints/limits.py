"""Per-mode pose limits (paper Table I) and the base joint configurations of the two modes.

Positions are TCP positions in the robot base frame [m]; angles are the plane-projected angles of
:mod:`teleskill.constraints.rotation` [deg].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from teleskill.errors import ConfigError
from teleskill.spaces import MODES


@dataclass
class ModeLimits:
    """Box and angle limits of one configuration mode.

    Attributes:
        x, y, z: TCP position range (min, max) [m], base frame.
        alpha: roll-like projected angle range (min, max) [deg], within [-180, 180].
        beta: pitch-like projected angle range (min, max) [deg], within [-90, 90].
        gamma: yaw-like projected angle range (min, max) [deg], within [-90, 90].

    ``beta`` and ``gamma`` are measured on the same tool axis; keeping both inside [-90, 90] keeps that
    axis in the half space where the three angles determine the orientation uniquely.
    """

    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]
    alpha: tuple[float, float]
    beta: tuple[float, float]
    gamma: tuple[float, float]

    def __post_init__(self) -> None:
        for name, bound in (
            ("x", None),
            ("y", None),
            ("z", None),
            ("alpha", 180.0),
            ("beta", 90.0),
            ("gamma", 90.0),
        ):
            lo, hi = (float(v) for v in getattr(self, name))
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise ConfigError(f"limit {name} = ({lo}, {hi}) must be finite with min <= max")
            if bound is not None and (lo < -bound or hi > bound):
                raise ConfigError(f"limit {name} = ({lo}, {hi}) deg must lie within [-{bound}, {bound}] deg")
            setattr(self, name, (lo, hi))

    def box(self) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """The position box ((xmin, xmax), (ymin, ymax), (zmin, zmax)) [m]."""
        return (self.x, self.y, self.z)

    def angles_deg(self) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """The angle ranges (alpha, beta, gamma) [deg]."""
        return (self.alpha, self.beta, self.gamma)


#: Paper Table I.
MODE_LIMITS: dict[str, ModeLimits] = {
    "forward": ModeLimits(x=(0.38, 0.53), y=(-0.2, 0.2), z=(0.07, 0.30), alpha=(-135.0, 135.0), beta=(-5.0, 20.0), gamma=(-45.0, 45.0)),
    "downward": ModeLimits(x=(0.20, 0.44), y=(-0.2, 0.2), z=(0.04, 0.13), alpha=(-20.0, 20.0), beta=(-40.0, 3.0), gamma=(-90.0, 90.0)),
}  # fmt: skip

#: Forward-mode gamma range used in the paper authors' code (the paper's Table I says -45..45).
FORWARD_YAW_CODE_LIMITS_DEG: tuple[float, float] = (-50.0, 50.0)

#: Base joint configurations of the modes (the authors' ModeToJoint) [deg].
MODE_BASE_JOINTS_DEG: dict[str, tuple[float, ...]] = {
    "forward": (0.0, -80.0, -115.0, -165.0, -90.0, 0.0),
    "downward": (4.0, -80.0, -115.0, -74.0, -270.0, 180.0),
}


def mode_base_joints(mode: str) -> np.ndarray:
    """Base joint configuration of ``mode`` [rad] (6,). ValueError for an unknown mode."""
    if mode not in MODES:
        raise ValueError(f"unknown configuration mode {mode!r}; expected one of {MODES}")
    return np.radians(MODE_BASE_JOINTS_DEG[mode])


def mode_limits(mode: str, yaw_limits: str = "paper") -> ModeLimits:
    """Limits of ``mode``; ``yaw_limits="code"`` swaps in the authors' forward gamma range (-50..50 deg).

    Raises:
        ValueError: unknown mode or yaw-limit choice.
    """
    if mode not in MODES:
        raise ValueError(f"unknown configuration mode {mode!r}; expected one of {MODES}")
    if yaw_limits not in ("paper", "code"):
        raise ValueError(
            f"yaw_limits must be 'paper' (Table I) or 'code' (authors' code), got {yaw_limits!r}"
        )
    lim = MODE_LIMITS[mode]
    if mode == "forward" and yaw_limits == "code":
        return ModeLimits(
            x=lim.x, y=lim.y, z=lim.z, alpha=lim.alpha, beta=lim.beta, gamma=FORWARD_YAW_CODE_LIMITS_DEG
        )
    return lim

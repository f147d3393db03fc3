"""Universal Robots' published DH parameters, joint limits and speeds (metres, radians).

Standard (distal) DH, one row per joint: ``a`` [m], ``d`` [m], ``alpha`` [rad]; ``theta`` is the joint
angle. Source: Universal Robots, "DH parameters for calculations of kinematics and dynamics".
The simulated workcell builds its UR3 from these same numbers, so sim TCP == FK exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class URParams:
    """Kinematic constants of one UR arm.

    Attributes:
        name: model name (``ur3``, ``ur3e``, ``ur5e``).
        a: DH link lengths [m], shape (6,).
        d: DH link offsets [m], shape (6,).
        alpha: DH link twists [rad], shape (6,).
        q_min, q_max: joint position limits [rad], shape (6,).
        qd_max: joint speed limits [rad/s], shape (6,).
    """

    name: str
    a: tuple[float, ...]
    d: tuple[float, ...]
    alpha: tuple[float, ...]
    q_min: tuple[float, ...]
    q_max: tuple[float, ...]
    qd_max: tuple[float, ...]

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.array(self.a), np.array(self.d), np.array(self.alpha)


_PI2 = math.pi / 2
_TWO_PI = 2 * math.pi
_ALPHA = (_PI2, 0.0, 0.0, _PI2, -_PI2, 0.0)
_LIM = (_TWO_PI,) * 6

UR_PARAMS: dict[str, URParams] = {
    "ur3": URParams(
        name="ur3",
        a=(0.0, -0.24365, -0.21325, 0.0, 0.0, 0.0),
        d=(0.1519, 0.0, 0.0, 0.11235, 0.08535, 0.0819),
        alpha=_ALPHA,
        q_min=tuple(-x for x in _LIM),
        q_max=_LIM,
        # UR3 (CB3): base/shoulder/elbow 180 deg/s, wrists 360 deg/s.
        qd_max=(math.pi, math.pi, math.pi, _TWO_PI, _TWO_PI, _TWO_PI),
    ),
    "ur3e": URParams(
        name="ur3e",
        a=(0.0, -0.24355, -0.2132, 0.0, 0.0, 0.0),
        d=(0.15185, 0.0, 0.0, 0.13105, 0.08535, 0.0921),
        alpha=_ALPHA,
        q_min=tuple(-x for x in _LIM),
        q_max=_LIM,
        qd_max=(math.pi, math.pi, math.pi, _TWO_PI, _TWO_PI, _TWO_PI),
    ),
    "ur5e": URParams(
        name="ur5e",
        a=(0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
        d=(0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
        alpha=_ALPHA,
        q_min=tuple(-x for x in _LIM),
        q_max=_LIM,
        qd_max=(math.pi, math.pi, math.pi, math.pi, math.pi, math.pi),
    ),
}

#: The paper's TCP offset along the flange z axis [m] (127 mm; Robotiq 2F-85 fingertip centre).
PAPER_TCP_OFFSET_M = 0.127

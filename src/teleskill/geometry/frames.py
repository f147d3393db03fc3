"""Calibration between the VR tracking frame and the robot base frame.

The VIVE reports controller poses in OpenVR's standing universe (y up). The teleop step maps them to the
robot base frame with two fixed rotations (the paper authors' convention):

* ``A`` (3x3) rotates tracking-frame vectors into the base frame: ``v_robot = A @ v_vr``.
  Default ``[[0,0,1],[1,0,0],[0,1,0]]``, i.e. ``robot = (vr_z, vr_x, vr_y)``.
* ``B`` (3x3) is the fixed offset from the controller body to the tool:
  ``R_target = A @ R_vr @ B``. Default ``[[-1,0,0],[0,0,-1],[0,-1,0]]``.

Both defaults are proper rotations (det +1: ``A`` is a cyclic axis permutation, ``B`` a half turn about
``(0, 1, -1)/sqrt(2)``), so ``R_target`` is always a proper rotation. The paper's "left- to right-handed
conversion" is therefore only a relabelling of axes (OpenVR itself is right-handed), not a reflection;
a reflection (det -1) would turn ``R_target`` into an improper matrix, so it is rejected.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from teleskill.errors import ConfigError
from teleskill.geometry.rotations import matrix_to_quat, quat_mul


def _default_a() -> list[list[float]]:
    return [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]


def _default_b() -> list[list[float]]:
    return [[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]]


def _check_rotation(name: str, m: ArrayLike) -> np.ndarray:
    arr = np.asarray(m, dtype=float)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"calibration {name} must be a finite 3x3 matrix, got {arr.tolist()}")
    if not np.allclose(arr @ arr.T, np.eye(3), atol=1e-6):
        raise ConfigError(
            f"calibration {name} = {arr.tolist()} is not orthonormal; give a rotation matrix "
            "(rows and columns unit length and mutually perpendicular)"
        )
    if np.linalg.det(arr) < 0.0:
        raise ConfigError(
            f"calibration {name} = {arr.tolist()} is a reflection (det -1); negate one row to make it a "
            "proper rotation (det +1), otherwise the commanded tool orientation would be improper"
        )
    return arr


@dataclass
class VRCalibration:
    """Fixed rotations from the VR tracking frame to the robot base frame.

    Attributes:
        A: tracking -> robot base rotation (3x3, rows), ``v_robot = A @ v_vr``.
        B: controller body -> tool rotation offset (3x3), ``R_target = A @ R_vr @ B``.
    """

    A: list[list[float]] = field(default_factory=_default_a)
    B: list[list[float]] = field(default_factory=_default_b)

    def __post_init__(self) -> None:
        self._a = _check_rotation("A", self.A)
        self._b = _check_rotation("B", self.B)
        self._qa = matrix_to_quat(self._a)
        self._qb = matrix_to_quat(self._b)
        self._qa_inv = matrix_to_quat(self._a.T)
        self._qb_inv = matrix_to_quat(self._b.T)
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = self._a.tolist()
        self._a_flat = (a00, a01, a02, a10, a11, a12, a20, a21, a22)

    @property
    def quat_a(self) -> np.ndarray:
        """``A`` as a unit quaternion xyzw."""
        return self._qa.copy()

    @property
    def quat_b(self) -> np.ndarray:
        """``B`` as a unit quaternion xyzw."""
        return self._qb.copy()

    def to_robot_velocity(self, v: ArrayLike) -> np.ndarray:
        """Tracking-frame linear velocity [m/s] (3,) -> base-frame velocity [m/s] (3,): ``A @ v``."""
        x, y, z = np.asarray(v, dtype=float).tolist()
        a = self._a_flat
        return np.array(
            [a[0] * x + a[1] * y + a[2] * z, a[3] * x + a[4] * y + a[5] * z, a[6] * x + a[7] * y + a[8] * z]
        )

    def from_robot_velocity(self, v: ArrayLike) -> np.ndarray:
        """Exact inverse of :meth:`to_robot_velocity`: ``A.T @ v`` [m/s] (3,)."""
        x, y, z = np.asarray(v, dtype=float).tolist()
        a = self._a_flat
        return np.array(
            [a[0] * x + a[3] * y + a[6] * z, a[1] * x + a[4] * y + a[7] * z, a[2] * x + a[5] * y + a[8] * z]
        )

    def to_robot_orientation(self, q_xyzw: ArrayLike) -> np.ndarray:
        """Controller orientation (tracking frame, xyzw) -> target tool orientation (base frame, xyzw).

        Quaternion form of ``R_target = A @ R_vr @ B``: ``q_A ⊗ q_vr ⊗ q_B``.
        """
        return quat_mul(self._qa, quat_mul(q_xyzw, self._qb))

    def from_robot_orientation(self, q_xyzw: ArrayLike) -> np.ndarray:
        """Exact inverse of :meth:`to_robot_orientation`: ``R_vr = A.T @ R_target @ B.T`` (xyzw)."""
        return quat_mul(self._qa_inv, quat_mul(q_xyzw, self._qb_inv))

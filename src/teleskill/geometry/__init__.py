"""Spatial conventions: xyzw quaternion helpers and the VR tracking -> robot base calibration."""

from teleskill.geometry.frames import VRCalibration
from teleskill.geometry.rotations import (
    axis_angle_to_quat,
    matrix_to_quat,
    normalize_quat,
    quat_angle,
    quat_conj,
    quat_mul,
    quat_slerp,
    quat_to_axis_angle,
    quat_to_matrix,
)

__all__ = [
    "VRCalibration",
    "axis_angle_to_quat",
    "matrix_to_quat",
    "normalize_quat",
    "quat_angle",
    "quat_conj",
    "quat_mul",
    "quat_slerp",
    "quat_to_axis_angle",
    "quat_to_matrix",
]

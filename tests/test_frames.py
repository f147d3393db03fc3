"""VR tracking -> robot base calibration."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleskill.errors import ConfigError
from teleskill.geometry.frames import VRCalibration
from teleskill.geometry.rotations import quat_to_matrix

quats = (
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)
    .filter(lambda v: np.linalg.norm(v) > 1e-3)
    .map(lambda v: np.asarray(v) / np.linalg.norm(v))
)
vecs = st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3).map(np.asarray)


def test_defaults_are_proper_rotations_and_map_axes():
    cal = VRCalibration()
    A, B = np.array(cal.A), np.array(cal.B)
    assert np.linalg.det(A) == pytest.approx(1.0) and np.linalg.det(B) == pytest.approx(1.0)
    # robot = (vr_z, vr_x, vr_y)
    assert np.allclose(cal.to_robot_velocity([1.0, 2.0, 3.0]), [3.0, 1.0, 2.0])


@settings(max_examples=200, deadline=None)
@given(quats, vecs)
def test_orientation_is_A_R_B_and_inverses_are_exact(q, v):
    cal = VRCalibration()
    A, B = np.array(cal.A), np.array(cal.B)
    Rt = quat_to_matrix(cal.to_robot_orientation(q))
    assert np.allclose(Rt, A @ quat_to_matrix(q) @ B, atol=1e-12)
    assert np.linalg.det(Rt) == pytest.approx(1.0, abs=1e-9)
    assert np.allclose(Rt @ Rt.T, np.eye(3), atol=1e-12)
    back = cal.from_robot_orientation(cal.to_robot_orientation(q))
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-12
    assert np.allclose(cal.from_robot_velocity(cal.to_robot_velocity(v)), v, atol=1e-12)


def test_reflection_and_non_orthonormal_rejected_with_advice():
    with pytest.raises(ConfigError, match="reflection"):
        VRCalibration(A=[[1, 0, 0], [0, 1, 0], [0, 0, -1]])
    with pytest.raises(ConfigError, match="orthonormal"):
        VRCalibration(B=[[2, 0, 0], [0, 1, 0], [0, 0, 1]])
    with pytest.raises(ConfigError, match="3x3"):
        VRCalibration(A=[[1, 0], [0, 1]])


def test_custom_calibration_is_used():
    cal = VRCalibration(A=[[1, 0, 0], [0, 1, 0], [0, 0, 1]], B=[[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    q = np.array([0.1, 0.2, 0.3, 0.9]) / np.linalg.norm([0.1, 0.2, 0.3, 0.9])
    assert np.allclose(cal.to_robot_orientation(q), q)

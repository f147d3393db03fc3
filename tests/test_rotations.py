"""Quaternion helpers (xyzw) against scipy and against each other."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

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
    rotation_about_axis,
)

quats = (
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)
    .filter(lambda v: np.linalg.norm(v) > 1e-3)
    .map(lambda v: np.asarray(v) / np.linalg.norm(v))
)


def same_rotation(a, b, tol=1e-12):
    return min(np.abs(a - b).max(), np.abs(a + b).max()) < tol


@settings(max_examples=200, deadline=None)
@given(quats, quats)
def test_quat_mul_matches_matrix_product_and_scipy(a, b):
    ab = quat_mul(a, b)
    assert np.allclose(quat_to_matrix(ab), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-12)
    ref = (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()
    assert same_rotation(ab, ref, 1e-12)
    batched = quat_mul(np.stack([a, b]), np.stack([b, a]))
    assert np.allclose(batched[0], ab, atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(quats)
def test_matrix_round_trip_single_and_batch(q):
    R = quat_to_matrix(q)
    assert np.allclose(R, Rotation.from_quat(q).as_matrix(), atol=1e-12)
    back = matrix_to_quat(R)
    assert back[3] >= 0.0 and same_rotation(back, q, 1e-12)
    batch = matrix_to_quat(np.stack([R, R]))
    assert np.allclose(batch[0], back, atol=1e-12)
    assert np.allclose(quat_to_matrix(np.stack([q, q]))[1], R, atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(quats)
def test_axis_angle_round_trip(q):
    v = quat_to_axis_angle(q)
    assert np.linalg.norm(v) <= math.pi + 1e-12
    assert np.allclose(v, Rotation.from_quat(q).as_rotvec(), atol=1e-9) or np.linalg.norm(v) > math.pi - 1e-6
    assert same_rotation(axis_angle_to_quat(v), q, 1e-12)


def test_small_angle_axis_angle_is_first_order_accurate():
    v = np.array([1e-10, -2e-10, 3e-11])
    q = axis_angle_to_quat(v)
    assert np.allclose(quat_to_axis_angle(q), v, rtol=1e-9, atol=1e-20)
    assert np.allclose(axis_angle_to_quat(np.zeros(3)), [0, 0, 0, 1])


@settings(max_examples=100, deadline=None)
@given(quats, quats)
def test_quat_angle_and_conj(a, b):
    ang = quat_angle(a, b)
    ref = (Rotation.from_quat(a) * Rotation.from_quat(b).inv()).magnitude()
    assert ang == pytest.approx(ref, abs=1e-7)
    assert quat_angle(a, -a) == pytest.approx(0.0, abs=1e-7)
    assert np.allclose(quat_mul(a, quat_conj(a)), [0, 0, 0, 1], atol=1e-12)
    assert float(quat_angle(np.stack([a]), np.stack([b]))[0]) == pytest.approx(ang, abs=1e-7)


@settings(max_examples=100, deadline=None)
@given(quats, quats, st.floats(0.0, 1.0))
def test_slerp_endpoints_and_constant_speed(a, b, t):
    assert same_rotation(quat_slerp(a, b, 0.0), a, 1e-9)
    assert same_rotation(quat_slerp(a, b, 1.0), b, 1e-9)
    total = quat_angle(a, b)
    assert quat_angle(a, quat_slerp(a, b, t)) == pytest.approx(t * total, abs=1e-6)


@pytest.mark.parametrize("bad", [[0, 0, 0, 0], [np.nan, 0, 0, 1], [np.inf, 0, 0, 1]])
def test_normalize_rejects_zero_and_non_finite(bad):
    with pytest.raises(ValueError, match="quaternion"):
        normalize_quat(bad)


def test_normalize_and_elementary_rotations():
    assert np.allclose(normalize_quat([0, 0, 0, 2]), [0, 0, 0, 1])
    for axis in range(3):
        R = rotation_about_axis(axis, 0.3)
        e = np.zeros(3)
        e[axis] = 0.3
        assert np.allclose(R, Rotation.from_rotvec(e).as_matrix(), atol=1e-15)
    with pytest.raises(ValueError):
        rotation_about_axis(3, 0.1)

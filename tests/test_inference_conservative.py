import numpy as np
import pytest

from teleskill.inference import blend_skill, scale_action, speed_factor
from teleskill.inference.conservative import rotation_angle, slerp_from_identity


def quat(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[axis * np.sin(angle / 2), np.cos(angle / 2)]


def test_blend_skill():
    z, zp = np.array([1.0, 2.0]), np.array([3.0, -2.0])
    np.testing.assert_allclose(blend_skill(z, zp, 0.25), 0.75 * z + 0.25 * zp)
    np.testing.assert_allclose(blend_skill(z, None, 0.9), z)
    np.testing.assert_allclose(blend_skill(z, zp, 0.0), z)
    with pytest.raises(ValueError):
        blend_skill(z, np.zeros(3), 0.5)


def test_slerp_scales_angle_keeps_axis():
    q = quat([1, 2, -0.5], 0.8)
    out = slerp_from_identity(2.0 * q, 0.5)  # unnormalised input
    assert np.linalg.norm(out) == pytest.approx(1.0)
    assert rotation_angle(out) == pytest.approx(0.4)
    np.testing.assert_allclose(out[:3] / np.linalg.norm(out[:3]), q[:3] / np.linalg.norm(q[:3]))
    # double cover: -q is the same rotation, short path taken
    assert rotation_angle(slerp_from_identity(-q, 0.5)) == pytest.approx(0.4)
    np.testing.assert_allclose(slerp_from_identity(np.zeros(4), 0.5), [0, 0, 0, 1])
    np.testing.assert_allclose(slerp_from_identity(q, 1.0), q, atol=1e-12)


def test_scale_action():
    a = np.r_[[0.1, -0.2, 0.05], quat([0, 0, 1], 0.6), [0.7], [0.6]]
    s = speed_factor(0.6)
    assert s == pytest.approx(1 / 1.6)
    out = scale_action(a, s)
    np.testing.assert_allclose(out[:3], a[:3] * s)
    assert rotation_angle(out[3:7]) == pytest.approx(0.6 * s)
    assert out[7] == pytest.approx(0.7 * s) and np.sign(out[7]) == np.sign(a[7])
    assert out[8] == 1.0
    a[8] = -0.3
    assert scale_action(a, s)[8] == 0.0
    a[7] = -1.0
    assert scale_action(a, s)[7] < 0
    with pytest.raises(ValueError):
        scale_action(np.zeros(7), 0.5)

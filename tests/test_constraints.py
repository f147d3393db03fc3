"""Table I limits, box clip and plane-projected rotation constraints."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleskill.constraints import (
    FORWARD_YAW_CODE_LIMITS_DEG,
    MODE_LIMITS,
    ModeLimits,
    clip_position,
    constrain_pose,
    constrain_pose_with_status,
    mode_base_joints,
    mode_limits,
    pose_angles,
)
from teleskill.errors import ConfigError
from teleskill.geometry.rotations import matrix_to_quat, quat_to_matrix, rotation_about_axis
from teleskill.kinematics import ur_model

MODES = ("forward", "downward")
TOL_DEG = 1e-6

quats = (
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)
    .filter(lambda v: np.linalg.norm(v) > 1e-3)
    .map(lambda v: np.asarray(v) / np.linalg.norm(v))
)
positions = st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3).map(np.asarray)


def paper_angles(q, mode):
    """Literal eqs. 6-23: projection matrices, arccos of the normalised dot product, conditional sign."""
    R = quat_to_matrix(q)

    def proj(c1, c2):
        P_hat = np.eye(3)[:, [c1, c2]]
        return P_hat @ np.linalg.inv(P_hat.T @ P_hat) @ P_hat.T

    def angle(v, ref, positive):
        return math.degrees(math.acos(np.dot(v, ref) / (np.linalg.norm(v) * np.linalg.norm(ref)))) * (
            1 if positive else -1
        )

    x_hat, z_hat = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    v_bg, v_a = (R[:, 2], R[:, 1]) if mode == "forward" else (R[:, 1], R[:, 2])
    v_xz, v_xy, v_yz = proj(0, 2) @ v_bg, proj(0, 1) @ v_bg, proj(1, 2) @ v_a
    beta = angle(v_xz, x_hat, v_xz[2] < 0)
    gamma = angle(v_xy, x_hat, v_xy[1] > 0)
    alpha = angle(v_yz, z_hat, v_yz[1] > 0) if mode == "forward" else angle(v_yz, -z_hat, v_yz[1] < 0)
    return alpha, beta, gamma


def assert_inside(p, q, mode, limits=None):
    lim = limits or MODE_LIMITS[mode]
    for v, (lo, hi) in zip(p, lim.box(), strict=True):
        assert lo <= v <= hi
    for v, (lo, hi) in zip(pose_angles(q, mode), lim.angles_deg(), strict=True):
        assert lo - TOL_DEG <= v <= hi + TOL_DEG
    assert np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-12


def test_table_one_and_base_joints():
    f, d = MODE_LIMITS["forward"], MODE_LIMITS["downward"]
    assert (f.x, f.y, f.z, f.alpha, f.beta, f.gamma) == (
        (0.38, 0.53),
        (-0.2, 0.2),
        (0.07, 0.3),
        (-135, 135),
        (-5, 20),
        (-45, 45),
    )
    assert (d.x, d.y, d.z, d.alpha, d.beta, d.gamma) == (
        (0.2, 0.44),
        (-0.2, 0.2),
        (0.04, 0.13),
        (-20, 20),
        (-40, 3),
        (-90, 90),
    )
    assert mode_limits("forward", "code").gamma == FORWARD_YAW_CODE_LIMITS_DEG == (-50, 50)
    assert mode_limits("downward", "code").gamma == (-90, 90)
    assert np.allclose(mode_base_joints("downward"), np.radians([4, -80, -115, -74, -270, 180]))
    with pytest.raises(ValueError):
        mode_base_joints("sideways")
    with pytest.raises(ConfigError):
        ModeLimits(x=(1, 0), y=(0, 1), z=(0, 1), alpha=(0, 1), beta=(0, 1), gamma=(0, 1))
    with pytest.raises(ConfigError, match="90"):
        ModeLimits(x=(0, 1), y=(0, 1), z=(0, 1), alpha=(0, 1), beta=(-100, 1), gamma=(0, 1))


def test_clip_position_flags():
    p, flags = clip_position([0.1, 0.0, 0.5], MODE_LIMITS["forward"])
    assert p.tolist() == [0.38, 0.0, 0.3] and flags.tolist() == [True, False, True]


def test_base_poses_measure_near_zero():
    m = ur_model("ur3", 0.127)
    for mode in MODES:
        q = matrix_to_quat(m.fk(mode_base_joints(mode))[:3, :3])
        a, b, g = pose_angles(q, mode)
        assert abs(a) < 1.5 and abs(b) < 1.5 and abs(g) < 5.0


@pytest.mark.parametrize("mode", MODES)
@settings(max_examples=150, deadline=None)
@given(q=quats)
def test_pose_angles_equal_the_paper_equations(mode, q):
    R = quat_to_matrix(q)
    cols = (R[:, 2], R[:, 1]) if mode == "forward" else (R[:, 1], R[:, 2])
    # away from degenerate projections (the paper's 0/0) and arccos's ill-conditioned ends
    if (
        min(
            np.hypot(cols[0][0], cols[0][2]),
            np.hypot(cols[0][0], cols[0][1]),
            np.hypot(cols[1][1], cols[1][2]),
        )
        < 1e-3
    ):
        return
    diff = np.subtract(pose_angles(q, mode), paper_angles(q, mode))
    assert np.all(np.abs((diff + 180.0) % 360.0 - 180.0) < 1e-5)  # +-180 is one angle


@pytest.mark.parametrize("mode", MODES)
@settings(max_examples=300, deadline=None)
@given(p=positions, q=quats)
def test_any_pose_comes_out_inside_the_limits(mode, p, q):
    p2, q2, flags = constrain_pose_with_status(p, q, mode)
    assert_inside(p2, q2, mode)
    assert len(flags) == 6
    if not any(flags[3:]):
        assert np.array_equal(q2, q)
    else:
        # clipped angles come back exactly at their clipped values
        lim = MODE_LIMITS[mode]
        expected = [
            min(max(v, lo), hi) for v, (lo, hi) in zip(pose_angles(q, mode), lim.angles_deg(), strict=True)
        ]
        got = pose_angles(q2, mode)
        for e, g_ in zip(expected, got, strict=True):
            if abs(abs(e) - 90.0) > 2e-3:  # rebuilt beta/gamma stay 1e-3 deg inside +-90
                assert g_ == pytest.approx(e, abs=TOL_DEG)


@pytest.mark.parametrize("mode", MODES)
def test_many_random_poses_inside_and_in_limit_poses_bit_identical(mode):
    rng = np.random.default_rng(7)
    unchanged = 0
    for _ in range(3000):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        p = rng.uniform(-2, 2, 3)
        p2, q2, flags = constrain_pose_with_status(p, q, mode)
        assert_inside(p2, q2, mode)
        assert [p2[i] != p[i] for i in range(3)] == list(flags[:3])
        if not any(flags[3:]):
            unchanged += 1
            assert np.array_equal(q2, q)
    assert unchanged > 0


@pytest.mark.parametrize("mode", MODES)
def test_in_limit_pose_near_base_is_returned_untouched(mode):
    m = ur_model("ur3", 0.127)
    T = m.fk(mode_base_joints(mode))
    q = matrix_to_quat(T[:3, :3])
    lim = MODE_LIMITS[mode]
    p = np.array([np.mean(lim.x), np.mean(lim.y), np.mean(lim.z)])
    p2, q2 = constrain_pose(p, q, mode)
    assert np.array_equal(p2, p) and np.array_equal(q2, q)


def test_alpha_only_clip_keeps_the_beta_gamma_axis():
    # forward: tool z along +x (beta = gamma = 0), tool y rotated about z_tool by 150 deg -> |alpha| = 150 > 135
    R = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]) @ rotation_about_axis(
        2, math.radians(150)
    )
    q = matrix_to_quat(R)
    alpha = pose_angles(q, "forward")[0]
    assert abs(alpha) == pytest.approx(150.0)
    _, q2, flags = constrain_pose_with_status([0.4, 0, 0.2], q, "forward")
    assert flags[3:] == (True, False, False)
    assert np.allclose(quat_to_matrix(q2)[:, 2], R[:, 2], atol=1e-12)
    assert pose_angles(q2, "forward")[0] == pytest.approx(math.copysign(135.0, alpha), abs=1e-9)


@pytest.mark.parametrize("mode", MODES)
def test_axis_aligned_and_degenerate_orientations_never_nan(mode):
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((-1.0, 1.0), repeat=3):
            R = np.zeros((3, 3))
            for col, (row, s) in enumerate(zip(perm, signs, strict=True)):
                R[row, col] = s
            if np.linalg.det(R) < 0:
                continue
            q = matrix_to_quat(R)
            assert np.all(np.isfinite(pose_angles(q, mode)))
            p2, q2 = constrain_pose([0.3, 0.0, 0.1], q, mode)
            assert_inside(p2, q2, mode)


def test_authors_euler_recombination_does_not_reproduce_clipped_angles():
    """Documents why the rebuild is direct: Rz(g+90)Ry(a)Rx(b+90) does not measure back to (a, b, g)."""
    a, b, g = 60.0, 20.0, 45.0
    R = (
        rotation_about_axis(2, math.radians(g + 89.9))
        @ rotation_about_axis(1, math.radians(a))
        @ rotation_about_axis(0, math.radians(b + 89.9))
    )
    measured = pose_angles(matrix_to_quat(R), "forward")
    assert max(abs(m_ - e) for m_, e in zip(measured, (a, b, g), strict=True)) > 5.0


def test_invalid_inputs_raise_value_error():
    with pytest.raises(ValueError):
        constrain_pose([np.nan, 0, 0], [0, 0, 0, 1], "forward")
    with pytest.raises(ValueError):
        constrain_pose([0, 0, 0], [0, 0, 0, 0], "forward")
    with pytest.raises(ValueError):
        pose_angles([0, 0, 0, 1], "sideways")


def _oriented(alpha, beta, gamma, mode="forward"):
    """An orientation xyzw measuring exactly (alpha, beta, gamma) [deg] (a zero-width range rebuilds it)."""
    exact = ModeLimits(x=(-1, 1), y=(-1, 1), z=(-1, 1), alpha=(alpha, alpha), beta=(beta, beta), gamma=(gamma, gamma))
    return constrain_pose_with_status([0.45, 0.0, 0.2], [0.0, 0.0, 0.0, 1.0], mode, exact)[1]


def test_forward_alpha_hysteresis_near_180_keeps_the_side_and_table_i():
    """Issue 17 s5: a hand held at alpha ~ 180 deg sends goals at +179 / -179; the plain clip flips them
    between +135 and -135 (a 90-deg jump); with the arm's alpha as reference they stay on its side."""
    p = [0.45, 0.0, 0.2]
    goals = [_oriented(179.0, 5.0, 10.0), _oriented(-179.0, 5.0, 10.0)] * 3
    assert [round(pose_angles(g, "forward")[0]) for g in goals[:2]] == [179, -179]
    plain = [pose_angles(constrain_pose(p, g, "forward")[1], "forward")[0] for g in goals]
    np.testing.assert_allclose(plain, [135.0, -135.0] * 3, atol=1e-9)  # the flip, without a reference
    lim = MODE_LIMITS["forward"]
    for ref, side in ((135.0, 135.0), (90.0, 135.0), (-135.0, -135.0), (-20.0, -135.0), (170.0, 135.0)):
        for g in goals:
            q = constrain_pose_with_status(p, g, "forward", alpha_ref_deg=ref)[1]
            a, b, c = pose_angles(q, "forward")
            assert a == pytest.approx(side, abs=1e-9), (ref, a)
            assert lim.beta[0] - 1e-9 <= b <= lim.beta[1] + 1e-9 and lim.gamma[0] - 1e-9 <= c <= lim.gamma[1] + 1e-9
            assert (b, c) == (pytest.approx(5.0, abs=1e-9), pytest.approx(10.0, abs=1e-9))
    # outside the band round ±180 deg the nearer bound wins whatever the reference (the hand turned clearly past)
    q = constrain_pose_with_status(p, _oriented(-140.0, 5.0, 10.0), "forward", alpha_ref_deg=135.0)[1]
    assert pose_angles(q, "forward")[0] == pytest.approx(-135.0, abs=1e-9)
    # inside the range nothing changes
    g = _oriented(100.0, 5.0, 10.0)
    np.testing.assert_array_equal(constrain_pose_with_status(p, g, "forward", alpha_ref_deg=-130.0)[1], g)

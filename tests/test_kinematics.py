"""UR kinematics: reference poses, FK/IK round trip on every branch, nearest branch, Jacobian."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from teleskill.kinematics import UR_PARAMS, ur_model
from teleskill.kinematics.ur_params import PAPER_TCP_OFFSET_M

joint_vectors = st.lists(st.floats(-math.pi, math.pi), min_size=6, max_size=6).map(np.asarray)


def test_reference_base_poses():
    m = ur_model("ur3", PAPER_TCP_OFFSET_M)
    fwd = m.fk(np.radians([0, -80, -115, -165, -90, 0]))
    assert np.allclose(fwd[:3, 3], [0.373, -0.112, 0.251], atol=2e-3)
    assert np.allclose(fwd[:3, 2], [1, 0, 0], atol=1e-9)
    dwn = m.fk(np.radians([4, -80, -115, -74, -270, 180]))
    assert np.allclose(dwn[:3, 3], [0.26, -0.094, 0.129], atol=2e-3)
    assert np.allclose(dwn[:3, 2], [0, 0, -1], atol=0.02)


def test_tcp_offset_moves_along_flange_z():
    q = np.array([0.3, -1.2, 1.0, -0.5, 0.7, 0.2])
    flange = ur_model("ur3").fk(q)
    tcp = ur_model("ur3", 0.127).fk(q)
    assert np.allclose(tcp[:3, 3], flange[:3, 3] + 0.127 * flange[:3, 2], atol=1e-15)
    frames = ur_model("ur3", 0.127).fk_all_frames(q)
    assert frames.shape == (7, 4, 4) and np.allclose(frames[-1], flange) and np.allclose(frames[0], np.eye(4))


@pytest.mark.parametrize("name", sorted(UR_PARAMS))
@settings(max_examples=150, deadline=None)
@given(q=joint_vectors)
def test_fk_ik_round_trip_every_branch(name, q):
    m = ur_model(name, 0.127)
    assume(abs(math.sin(q[4])) > 1e-3)
    T = m.fk(q)
    sols = m.ik_all(T)
    assert 1 <= len(sols) <= 8
    assert np.all(sols > -math.pi) and np.all(sols <= math.pi)
    for s in sols:
        assert np.abs(m.fk(s) - T).max() < 1e-9
    # the generating configuration is among the branches (modulo 2 pi)
    d = np.abs((sols - q + math.pi) % (2 * math.pi) - math.pi).max(axis=1)
    assert d.min() < 1e-6
    near = m.ik(T, q)
    assert near is not None and np.abs(near - q).max() < 1e-6


def test_ik_lifts_to_equivalents_near_reference_within_limits():
    m = ur_model("ur3", 0.127)
    q = np.radians([4, -80, -115, -74, -270, 180])  # joint 5 beyond -pi
    sol = m.ik(m.fk(q), q)
    assert np.allclose(sol, q, atol=1e-9)
    q_far = q.copy()
    q_far[5] = 6.0  # near +2pi
    sol = m.ik(m.fk(q_far), q_far)
    assert np.allclose(sol, q_far, atol=1e-9) and np.all(np.abs(sol) <= 2 * math.pi)


def test_unreachable_singular_and_non_finite_give_nothing():
    m = ur_model("ur3", 0.127)
    T = np.eye(4)
    T[:3, 3] = [2.0, 0.0, 0.5]
    assert m.ik_all(T).shape == (0, 6) and m.ik(T, np.zeros(6)) is None
    T = m.fk(np.zeros(6))  # q5 = 0: the wrist-singular branches are dropped, the others remain
    sols = m.ik_all(T)
    assert 0 < len(sols) < 8 and np.all(np.abs(np.sin(sols[:, 4])) > 1e-6)
    assert all(np.abs(m.fk(s) - T).max() < 1e-9 for s in sols)
    T[0, 3] = np.nan
    assert m.ik_all(T).shape == (0, 6) and m.ik(T, np.zeros(6)) is None
    with pytest.raises(ValueError, match="unknown UR model"):
        ur_model("ur10")


@settings(max_examples=60, deadline=None)
@given(q=joint_vectors)
def test_jacobian_matches_finite_differences(q):
    m = ur_model("ur3", 0.127)
    J = m.jacobian(q)
    h = 1e-6
    T0 = m.fk(q)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        Tp, Tm = m.fk(q + dq), m.fk(q - dq)
        v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T0[:3, :3].T  # skew(omega)
        w = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
        assert np.allclose(J[:3, i], v, atol=1e-7)
        assert np.allclose(J[3:, i], w, atol=1e-7)


def test_ik_track_tells_a_smooth_far_move_from_a_near_singular_flip():
    """ik_track follows the nearest solution along the TCP path: a far goal reached smoothly has small steps;
    a path past the wrist singularity (q5 = 0) flips wrists 1 and 3 within one 2-cm step, although the goal's
    nearest solution is only 0.5 rad away (the plain distance cannot tell these apart)."""
    from teleskill.geometry.rotations import matrix_to_quat
    from teleskill.kinematics.ur_model import ik_track

    m = ur_model("ur3", 0.127)

    def pose(q):
        T = m.fk(q)
        return tuple(T[:3, 3]), tuple(matrix_to_quat(T[:3, :3]))

    q = np.array([0.0, -1.4, -2.0, -1.6, -1.4, 0.0])
    far = q + [0.3, -0.4, 0.5, 0.6, -0.3, 0.2]  # 0.6 rad away, no singularity between
    sol, worst = ik_track(m, pose(q), pose(far), list(q), 0.02, 0.1)
    np.testing.assert_allclose(sol, far, atol=1e-9)
    assert worst < 0.25
    q = np.array([0.0, -1.4, -2.0, -1.6, 0.04, 0.0])
    flip = q + [0.0, 0.0, 0.0, 0.5, -0.08, -0.5]
    assert np.abs(m.ik(m.fk(flip), q) - q).max() < 0.51
    sol, worst = ik_track(m, pose(q), pose(flip), list(q), 0.02, 0.1)
    assert worst > 1.0
    # one step (a goal closer than step_m and step_rad) is the plain nearest solution
    near = q + [0.0, 0.0, 0.0, 0.0, 0.0, 0.01]
    sol, worst = ik_track(m, pose(q), pose(near), list(q), 0.02, 0.1)
    np.testing.assert_allclose(sol, m.ik(m.fk(near), q), atol=1e-12)
    assert worst == pytest.approx(0.01, abs=1e-9)
    assert ik_track(m, ((50.0, 0.0, 0.0), pose(q)[1]), pose(q), list(q), 0.02, 0.1) == (None, math.inf)

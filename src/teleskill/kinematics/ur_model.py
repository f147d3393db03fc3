"""Forward and analytic inverse kinematics of Universal Robots arms (standard DH, controller base frame).

Link transform (standard/distal DH): ``T_i = Rz(q_i) · Tz(d_i) · Tx(a_i) · Rx(alpha_i)``; the flange is
frame 6 and the TCP is the flange moved ``tcp_offset`` metres along the flange z axis. All arithmetic is
scalar ``math`` (a single pose is far cheaper than numpy's per-call overhead on 3x3 arrays).

Inverse kinematics (derived for the UR's geometry: three parallel axes 2-4, wrist offsets d4, d5, d6):

1. wrist point ``p5 = p_tcp - (d6 + tcp_offset) z_tcp``. Its distance along joint 1's frame z axis
   ``z1 = (sin q1, -cos q1, 0)`` must equal d4: ``r sin(q1 - psi) = d4`` -> two shoulder solutions.
2. ``cos q5 = z_tcp · z1`` -> two wrist solutions ``±acos``.
3. ``z1`` seen from the tool frame is ``(s5 c6, -s5 s6, c5)`` -> ``q6 = atan2(-(y6·z1)/s5, (x6·z1)/s5)``;
   ``|s5| < 1e-9`` is the wrist singularity (q6 undetermined): that branch is dropped.
4. joints 2-4 are a planar 2R chain in frame 1 plus the wrist sum ``q2 + q3 + q4`` read from x4 ->
   two elbow solutions ``±acos``.

Up to 8 solutions; angles are wrapped to (-pi, pi]. ``ik`` then lifts each joint to the 2*pi-equivalent
inside the joint limits closest to ``q_near`` and returns the nearest solution (Euclidean in joint space).

``ik_track`` follows that nearest solution along a straight TCP path (position lerp, orientation slerp) in
steps of at most ``step_m`` / ``step_rad``, each step seeded by the previous one: it reports the largest
joint change of one step, so a far goal reached continuously (large, smooth joint motion) is told apart
from a branch flip or a pass near a singularity (a large change within one small step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from teleskill.kinematics.ur_params import UR_PARAMS, URParams

_TWO_PI = 2.0 * math.pi
_ACOS_SLACK = 1e-10
_WRIST_SINGULAR = 1e-9
_MAX_PATH_STEPS = 1000


def _wrap(a: float) -> float:
    """Angle wrapped to (-pi, pi] [rad]."""
    a = math.fmod(a, _TWO_PI)
    if a > math.pi:
        a -= _TWO_PI
    elif a <= -math.pi:
        a += _TWO_PI
    return a


def _acos_clamped(x: float) -> float | None:
    if x > 1.0 + _ACOS_SLACK or x < -1.0 - _ACOS_SLACK:
        return None
    return math.acos(min(1.0, max(-1.0, x)))


@dataclass(frozen=True)
class URModel:
    """Kinematics of one UR arm with a TCP offset.

    Attributes:
        params: DH parameters and limits (:class:`teleskill.kinematics.ur_params.URParams`).
        tcp_offset: TCP distance from the flange along the flange z axis [m].
    """

    params: URParams
    tcp_offset: float = 0.0

    @property
    def q_min(self) -> np.ndarray:
        """Joint lower limits [rad] (6,)."""
        return np.array(self.params.q_min)

    @property
    def q_max(self) -> np.ndarray:
        """Joint upper limits [rad] (6,)."""
        return np.array(self.params.q_max)

    @property
    def qd_max(self) -> np.ndarray:
        """Joint speed limits [rad/s] (6,)."""
        return np.array(self.params.qd_max)

    # -- forward kinematics --------------------------------------------------------------------------
    def _chain(self, q: ArrayLike) -> list[tuple[float, ...]]:
        """The 7 frames base..flange as flat row-major 3x4 tuples (rotation | origin)."""
        qs = np.asarray(q, dtype=float).tolist()
        if len(qs) != 6:
            raise ValueError(f"a UR joint vector has 6 angles [rad], got {len(qs)}")
        p = self.params
        t = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
        frames = [t]
        for i in range(6):
            c, s = math.cos(qs[i]), math.sin(qs[i])
            ca, sa = math.cos(p.alpha[i]), math.sin(p.alpha[i])
            a, d = p.a[i], p.d[i]
            # DH link matrix rows: [c, -s ca, s sa, a c], [s, c ca, -c sa, a s], [0, sa, ca, d]
            l00, l01, l02, l03 = c, -s * ca, s * sa, a * c
            l10, l11, l12, l13 = s, c * ca, -c * sa, a * s
            l21, l22, l23 = sa, ca, d
            r = t
            t = (
                r[0] * l00 + r[1] * l10,
                r[0] * l01 + r[1] * l11 + r[2] * l21,
                r[0] * l02 + r[1] * l12 + r[2] * l22,
                r[0] * l03 + r[1] * l13 + r[2] * l23 + r[3],
                r[4] * l00 + r[5] * l10,
                r[4] * l01 + r[5] * l11 + r[6] * l21,
                r[4] * l02 + r[5] * l12 + r[6] * l22,
                r[4] * l03 + r[5] * l13 + r[6] * l23 + r[7],
                r[8] * l00 + r[9] * l10,
                r[8] * l01 + r[9] * l11 + r[10] * l21,
                r[8] * l02 + r[9] * l12 + r[10] * l22,
                r[8] * l03 + r[9] * l13 + r[10] * l23 + r[11],
            )
            frames.append(t)
        return frames

    def _tcp_flat(self, flange: tuple[float, ...]) -> tuple[float, ...]:
        o = self.tcp_offset
        f = flange
        return (
            f[0], f[1], f[2], f[3] + o * f[2],
            f[4], f[5], f[6], f[7] + o * f[6],
            f[8], f[9], f[10], f[11] + o * f[10],
        )  # fmt: skip

    @staticmethod
    def _to_matrix(f: tuple[float, ...]) -> np.ndarray:
        return np.array([f[0:4], f[4:8], f[8:12], (0.0, 0.0, 0.0, 1.0)])

    def fk(self, q: ArrayLike) -> np.ndarray:
        """TCP pose in the base frame.

        Args:
            q: joint angles [rad] (6,).

        Returns:
            Homogeneous transform (4, 4): rotation columns are the tool x, y, z axes; translation [m].
        """
        return self._to_matrix(self._tcp_flat(self._chain(q)[-1]))

    def fk_all_frames(self, q: ArrayLike) -> np.ndarray:
        """The 7 DH frame poses base, joint 1..5 frames, flange, each (4, 4), stacked to (7, 4, 4)."""
        return np.stack([self._to_matrix(f) for f in self._chain(q)])

    def jacobian(self, q: ArrayLike) -> np.ndarray:
        """Geometric Jacobian at the TCP, base frame.

        Args:
            q: joint angles [rad] (6,).

        Returns:
            (6, 6): rows 0-2 TCP linear velocity [m/s], rows 3-5 angular velocity [rad/s], per joint
            velocity [rad/s]: ``[v; w] = J @ qd``.
        """
        frames = self._chain(q)
        tcp = self._tcp_flat(frames[-1])
        px, py, pz = tcp[3], tcp[7], tcp[11]
        jac = np.empty((6, 6))
        for i in range(6):
            f = frames[i]
            zx, zy, zz = f[2], f[6], f[10]
            dx, dy, dz = px - f[3], py - f[7], pz - f[11]
            jac[:, i] = (zy * dz - zz * dy, zz * dx - zx * dz, zx * dy - zy * dx, zx, zy, zz)
        return jac

    # -- inverse kinematics --------------------------------------------------------------------------
    def _ik_flat(self, m: tuple[float, ...], wrap: bool = True) -> list[tuple[float, ...]]:
        """All IK solutions for a flat row-major 3x4 TCP pose ``m`` (angles wrapped unless ``wrap=False``)."""
        p = self.params
        a2, a3 = p.a[1], p.a[2]
        d1, d4, d5 = p.d[0], p.d[3], p.d[4]
        d6 = p.d[5] + self.tcp_offset
        xx, yx, zx, px, xy, yy, zy, py, xz, yz, zz, pz = m
        # 1. shoulder: wrist point p5
        p5x, p5y, p5z = px - d6 * zx, py - d6 * zy, pz - d6 * zz
        r = math.hypot(p5x, p5y)
        if r < 1e-12 or abs(d4) > r * (1.0 + _ACOS_SLACK):
            return []
        psi = math.atan2(p5y, p5x)
        phi = math.asin(max(-1.0, min(1.0, d4 / r)))
        out: list[tuple[float, ...]] = []
        for q1 in (psi + phi, psi + math.pi - phi):
            s1, c1 = math.sin(q1), math.cos(q1)
            # 2. wrist 2: cos q5 = z_tcp . z1, z1 = (s1, -c1, 0)
            t5 = _acos_clamped(zx * s1 - zy * c1)
            if t5 is None:
                continue
            x_z1 = xx * s1 - xy * c1
            y_z1 = yx * s1 - yy * c1
            for q5 in (t5, -t5):
                s5, c5 = math.sin(q5), math.cos(q5)
                if abs(s5) < _WRIST_SINGULAR:
                    continue
                # 3. wrist 3
                q6 = math.atan2(-y_z1 / s5, x_z1 / s5)
                s6, c6 = math.sin(q6), math.cos(q6)
                # x4 = c5 c6 X - c5 s6 Y - s5 Z ; z4 = -s6 X - c6 Y (X, Y, Z tool axes, base frame)
                x4x = c5 * c6 * xx - c5 * s6 * yx - s5 * zx
                x4y = c5 * c6 * xy - c5 * s6 * yy - s5 * zy
                x4z = c5 * c6 * xz - c5 * s6 * yz - s5 * zz
                z4x = -s6 * xx - c6 * yx
                z4y = -s6 * xy - c6 * yy
                z4z = -s6 * xz - c6 * yz
                q234 = math.atan2(x4z, c1 * x4x + s1 * x4y)
                # origin of frame 4 relative to frame 1's origin, in frame 1 (x1 = (c1, s1, 0), y1 = z)
                o4x, o4y, o4z = p5x - d5 * z4x, p5y - d5 * z4y, p5z - d5 * z4z - d1
                u = c1 * o4x + s1 * o4y
                v = o4z
                # 4. planar elbow
                t3 = _acos_clamped((u * u + v * v - a2 * a2 - a3 * a3) / (2.0 * a2 * a3))
                if t3 is None:
                    continue
                for q3 in (t3, -t3) if t3 > 0.0 else (t3,):
                    q2 = math.atan2(v, u) - math.atan2(a3 * math.sin(q3), a2 + a3 * math.cos(q3))
                    q4 = q234 - q2 - q3
                    if wrap:
                        out.append((_wrap(q1), _wrap(q2), _wrap(q3), _wrap(q4), _wrap(q5), _wrap(q6)))
                    else:
                        out.append((q1, q2, q3, q4, q5, q6))
        return out

    @staticmethod
    def _flat_pose(T: ArrayLike) -> tuple[float, ...] | None:
        arr = np.asarray(T, dtype=float)
        if arr.shape != (4, 4):
            raise ValueError(f"a pose must be a 4x4 homogeneous transform, got shape {arr.shape}")
        flat = tuple(arr[:3, :].ravel().tolist())
        return flat if all(math.isfinite(v) for v in flat) else None

    def ik_all(self, T: ArrayLike) -> np.ndarray:
        """Every joint solution reaching TCP pose ``T``.

        Args:
            T: TCP pose (4, 4) in the base frame (rotation assumed orthonormal).

        Returns:
            (n, 6) joint angles [rad] wrapped to (-pi, pi], n in 0..8; (0, 6) when unreachable, singular
            at the wrist, or non-finite.
        """
        flat = self._flat_pose(T)
        sols = self._ik_flat(flat) if flat is not None else []
        return np.array(sols, dtype=float).reshape(-1, 6)

    def ik(self, T: ArrayLike, q_near: ArrayLike) -> np.ndarray | None:
        """The IK solution nearest ``q_near``.

        Each joint of each solution is moved by multiples of 2*pi to the equivalent closest to
        ``q_near`` that stays inside the joint limits; the solution with the smallest Euclidean joint
        distance to ``q_near`` wins.

        Args:
            T: TCP pose (4, 4) in the base frame.
            q_near: reference joint angles [rad] (6,), usually the current joints.

        Returns:
            Joint angles [rad] (6,), or None when ``T`` is unreachable, wrist-singular or non-finite.
        """
        flat = self._flat_pose(T)
        if flat is None:
            return None
        sol = self.ik_flat_near(flat, np.asarray(q_near, dtype=float).tolist())
        return None if sol is None else np.array(sol)

    def ik_flat_near(self, m: tuple[float, ...], q_near: list[float]) -> tuple[float, ...] | None:
        """:meth:`ik` on a flat row-major 3x4 pose tuple and a list ``q_near`` (the teleop hot path)."""
        lo, hi = self.params.q_min, self.params.q_max
        best = None
        best_d = math.inf
        for sol in self._ik_flat(m, wrap=False):
            lifted = []
            dist = 0.0
            for s, ref, lo_j, hi_j in zip(sol, q_near, lo, hi, strict=True):
                c = s + _TWO_PI * round((ref - s) / _TWO_PI)
                if c > hi_j:
                    c -= _TWO_PI
                elif c < lo_j:
                    c += _TWO_PI
                lifted.append(c)
                dist += (c - ref) * (c - ref)
                if dist >= best_d:
                    break
            else:
                best_d, best = dist, tuple(lifted)
        return best


def pose_flat(px: float, py: float, pz: float, qx: float, qy: float, qz: float, qw: float) -> tuple[float, ...]:
    """Flat row-major 3x4 pose of position [m] and unit quaternion xyzw."""
    xx, yy, zz = 2.0 * qx * qx, 2.0 * qy * qy, 2.0 * qz * qz
    xy, xz, yz = 2.0 * qx * qy, 2.0 * qx * qz, 2.0 * qy * qz
    wx, wy, wz = 2.0 * qw * qx, 2.0 * qw * qy, 2.0 * qw * qz
    return (
        1.0 - yy - zz, xy - wz, xz + wy, px,
        xy + wz, 1.0 - xx - zz, yz - wx, py,
        xz - wy, yz + wx, 1.0 - xx - yy, pz,
    )  # fmt: skip


def ik_track(
    model: URModel,
    start: tuple[tuple[float, ...], tuple[float, ...]],
    goal: tuple[tuple[float, ...], tuple[float, ...]],
    q_near: list[float],
    step_m: float,
    step_rad: float,
) -> tuple[tuple[float, ...] | None, float]:
    """Follow the IK solution nearest ``q_near`` along the straight TCP path from ``start`` to ``goal``.

    Args:
        model: the arm.
        start, goal: ``(position [m] (3,), unit quaternion xyzw (4,))`` in the base frame; ``start`` is the
            pose of ``q_near`` (the current TCP).
        q_near: joint angles [rad] (6,) at ``start``.
        step_m, step_rad: largest TCP translation [m] / rotation [rad] of one path step (> 0).

    Returns:
        ``(q_goal, max_step_rad)``: the joints [rad] reached at ``goal`` by tracking, and the largest change
        of one joint within one step [rad]; ``(None, inf)`` when a pose on the path has no IK solution or the
        path needs more than 1000 steps (a start pose metres from the goal is no arm's TCP). A
        path of one step (a goal closer than ``step_m`` and ``step_rad``) is :meth:`URModel.ik_flat_near`.
    """
    (p0, q0), (p1, q1) = start, goal
    dx, dy, dz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    dot = q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3]
    sign = 1.0 if dot >= 0.0 else -1.0  # the shorter arc
    theta = math.acos(min(1.0, abs(dot)))  # half the rotation angle
    steps = max(1.0, math.sqrt(dx * dx + dy * dy + dz * dz) / step_m, 2.0 * theta / step_rad)
    if not steps <= _MAX_PATH_STEPS:  # a start pose metres away (or non-finite) is no arm's TCP
        return None, math.inf
    n = math.ceil(steps)
    s_theta = math.sin(theta)
    q_prev = list(q_near)
    worst = 0.0
    for k in range(1, n + 1):
        f = k / n
        if k == n:
            pose = pose_flat(*p1, *q1)
        else:
            if s_theta < 1e-9:
                w0, w1 = 1.0 - f, f
            else:
                w0, w1 = math.sin((1.0 - f) * theta) / s_theta, math.sin(f * theta) / s_theta
            qi = [w0 * a + w1 * sign * b for a, b in zip(q0, q1, strict=True)]
            ni = math.sqrt(sum(c * c for c in qi))
            pose = pose_flat(p0[0] + f * dx, p0[1] + f * dy, p0[2] + f * dz, *(c / ni for c in qi))
        sol = model.ik_flat_near(pose, q_prev)
        if sol is None:
            return None, math.inf
        worst = max(worst, max(abs(a - b) for a, b in zip(sol, q_prev, strict=True)))
        q_prev = list(sol)
    return tuple(q_prev), worst


def ur_model(name: str, tcp_offset: float = 0.0) -> URModel:
    """Kinematic model of UR arm ``name`` (``ur3``, ``ur3e``, ``ur5e``) with a TCP offset [m] along flange z.

    Raises:
        ValueError: for an unknown model name.
    """
    key = name.lower()
    if key not in UR_PARAMS:
        raise ValueError(f"unknown UR model {name!r}; choose one of {sorted(UR_PARAMS)}")
    if not math.isfinite(tcp_offset):
        raise ValueError(f"tcp_offset must be a finite distance in metres, got {tcp_offset}")
    return URModel(params=UR_PARAMS[key], tcp_offset=float(tcp_offset))

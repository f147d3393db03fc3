"""Plane-projected rotation constraints (paper eqs. 6-23) and the full pose constraint.

**Measuring.** A tool axis (a column of the TCP rotation matrix, base frame) is projected on a base
plane with ``P = Â(ÂᵀÂ)⁻¹Âᵀ``; the angle to a reference axis is the arccos of the normalised dot
product, signed by the conditional sign function ``C(cond) = +1 if cond else -1``:

=========  =====================================  ======================================
angle      forward                                downward
=========  =====================================  ======================================
beta       tool z on XZ vs +X, + when z < 0       tool y on XZ vs +X, + when z < 0
gamma      tool z on XY vs +X, + when y > 0       tool y on XY vs +X, + when y > 0
alpha      tool y on YZ vs +Z, + when y > 0       tool z on YZ vs -Z, + when y < 0
=========  =====================================  ======================================

For a projection ``(par, perp)`` (component along the reference axis, the other in-plane component)
``arccos(par / |(par, perp)|) == atan2(|perp|, par)``; the atan2 form is used because arccos loses
precision near 0 and 180 deg. A zero-length projection (the tool axis normal to the plane) has no
defined angle in the paper (0/0); here it measures 0 deg.

**Rebuilding.** When an angle is outside its range it is clipped (delta function) and an orientation is
constructed directly from the three clipped angles, so that measuring it gives back exactly those angles.
Call ``v`` the axis carrying beta and gamma (forward: tool z; downward: tool y) and ``u`` the one
carrying alpha (forward: tool y; downward: tool z). With beta, gamma in (-90, 90) deg:

* ``v = normalise(cos b cos g, cos b sin g, -sin b cos g)`` (then ``atan2(-v_z, v_x) = b`` and
  ``atan2(v_y, v_x) = g``, and ``v_x > 0``);
* ``u = normalise(-(n·v)/v_x, n_y, n_z)`` with ``n = (0, sin a, cos a)`` forward,
  ``n = (0, -sin a, -cos a)`` downward: the unique unit vector perpendicular to ``v`` whose YZ
  projection points along ``n`` (so it measures alpha = ``a``);
* the third axis completes a right-handed frame (``x = y × z``).

Because these three angles determine any orientation with ``v_x > 0`` uniquely, an in-range pose is
returned untouched (bit-identical), and a pose with only alpha out of range keeps its ``v`` axis. The
beta/gamma used for rebuilding are kept ``REBUILD_MARGIN_DEG`` inside ±90 deg so ``v_x`` stays away from
0 (where beta is ill-conditioned); every rebuilt pose still measures inside the limits.

**Alpha hysteresis.** Alpha's range does not wrap (forward -135..135 deg), so the bound a goal alpha
outside it is clipped to flips where the goal crosses ±180 deg: a hand held there would send goals that
alternate between +135 and -135 deg (a 90-deg jump of the goal orientation) from tick to tick. Given the
alpha the arm is at now (``alpha_ref_deg``: the TCP's, where the previous constrained goals brought it), a
goal alpha outside the range and within :data:`ALPHA_HYSTERESIS_DEG` of ±180 deg is clipped to the bound
on the side of that reference instead, so the constrained goal keeps its side until the hand turns back
clearly past the flip. Either bound is a limit, so the constrained goal stays inside Table I.

The authors' code recombines ``R = Rz(gamma + base_z) · Ry(alpha + base_y) · Rx(beta + base_x)``
with base rpy forward (89.9, 0, 89.9) deg, downward (179.9, 0, 89.9) deg. The projected angles are not
Euler angles, so that recombination does not measure back to the clipped angles in general (e.g.
(alpha, beta, gamma) = (60, 20, 45) deg measures back as about (60.1, 11.0, 27.5) deg in both modes;
``tests/test_constraints.py`` checks this); it is not used.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from teleskill.constraints.limits import MODE_LIMITS, ModeLimits
from teleskill.constraints.position import clip_scalar
from teleskill.geometry.rotations import _matrix_to_quat_scalar
from teleskill.spaces import MODES

#: Order of the clip flags returned by :func:`constrain_pose_with_status`.
CLIP_NAMES: tuple[str, ...] = ("x", "y", "z", "alpha", "beta", "gamma")

#: Rebuilt beta/gamma stay this far inside ±90 deg [deg].
REBUILD_MARGIN_DEG = 1e-3

#: A goal alpha outside its range and within this of ±180 deg is clipped to the reference's side [deg].
ALPHA_HYSTERESIS_DEG = 30.0

_RAD2DEG = 180.0 / math.pi
_DEG2RAD = math.pi / 180.0


def _signed_angle(par: float, perp: float, positive: bool) -> float:
    """Paper's ``C(cond) * arccos(par / |(par, perp)|)`` [rad]; 0 for a zero-length projection."""
    if par == 0.0 and perp == 0.0:
        return 0.0
    a = math.atan2(abs(perp), par)
    return a if positive else -a


def _quat_to_axes(qx: float, qy: float, qz: float, qw: float) -> tuple[float, ...]:
    """Rotation matrix entries (row-major, 9) of a unit xyzw quaternion."""
    xx, yy, zz = 2.0 * qx * qx, 2.0 * qy * qy, 2.0 * qz * qz
    xy, xz, yz = 2.0 * qx * qy, 2.0 * qx * qz, 2.0 * qy * qz
    wx, wy, wz = 2.0 * qw * qx, 2.0 * qw * qy, 2.0 * qw * qz
    return (
        1.0 - yy - zz, xy - wz, xz + wy,
        xy + wz, 1.0 - xx - zz, yz - wx,
        xz - wy, yz + wx, 1.0 - xx - yy,
    )  # fmt: skip


def _angles_rad(m: tuple[float, ...], forward: bool) -> tuple[float, float, float]:
    """(alpha, beta, gamma) [rad] from row-major rotation entries ``m``."""
    # columns: tool y = (m[1], m[4], m[7]), tool z = (m[2], m[5], m[8])
    if forward:
        vx, vy, vz = m[2], m[5], m[8]
        uy, uz = m[4], m[7]
        alpha = _signed_angle(uz, uy, uy > 0.0)
    else:
        vx, vy, vz = m[1], m[4], m[7]
        uy, uz = m[5], m[8]
        alpha = _signed_angle(-uz, uy, uy < 0.0)
    beta = _signed_angle(vx, vz, vz < 0.0)
    gamma = _signed_angle(vx, vy, vy > 0.0)
    return alpha, beta, gamma


def _check_mode(mode: str) -> bool:
    if mode not in MODES:
        raise ValueError(f"unknown configuration mode {mode!r}; expected one of {MODES}")
    return mode == "forward"


def _unit_quat(q: ArrayLike) -> tuple[float, float, float, float]:
    qx, qy, qz, qw = np.asarray(q, dtype=float).tolist()
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"orientation {[qx, qy, qz, qw]} is not a finite non-zero xyzw quaternion")
    return qx / n, qy / n, qz / n, qw / n


def pose_angles(quat_xyzw: ArrayLike, mode: str) -> tuple[float, float, float]:
    """The plane-projected angles of a TCP orientation, exactly as the paper measures them.

    Args:
        quat_xyzw: TCP orientation, base frame, quaternion xyzw (4,) (normalised here).
        mode: ``"forward"`` or ``"downward"``.

    Returns:
        ``(alpha, beta, gamma)`` [deg], each in [-180, 180].

    Raises:
        ValueError: unknown mode, or a zero/non-finite quaternion.
    """
    forward = _check_mode(mode)
    a, b, g = _angles_rad(_quat_to_axes(*_unit_quat(quat_xyzw)), forward)
    return a * _RAD2DEG, b * _RAD2DEG, g * _RAD2DEG


def _rebuild(alpha: float, beta: float, gamma: float, forward: bool) -> tuple[float, ...]:
    """Row-major rotation entries whose projected angles are (alpha, beta, gamma) [rad]."""
    cb, sb = math.cos(beta), math.sin(beta)
    cg, sg = math.cos(gamma), math.sin(gamma)
    vx, vy, vz = cb * cg, cb * sg, -sb * cg
    n = math.sqrt(vx * vx + vy * vy + vz * vz)
    vx, vy, vz = vx / n, vy / n, vz / n
    ny, nz = math.sin(alpha), math.cos(alpha)
    if not forward:
        ny, nz = -ny, -nz
    ux = -(ny * vy + nz * vz) / vx
    n = math.sqrt(ux * ux + ny * ny + nz * nz)
    ux, uy, uz = ux / n, ny / n, nz / n
    if forward:  # tool y = u, tool z = v, tool x = y × z
        yx, yy, yz, zx, zy, zz = ux, uy, uz, vx, vy, vz
    else:  # tool y = v, tool z = u
        yx, yy, yz, zx, zy, zz = vx, vy, vz, ux, uy, uz
    xx, xy, xz = yy * zz - yz * zy, yz * zx - yx * zz, yx * zy - yy * zx
    return (xx, yx, zx, xy, yy, zy, xz, yz, zz)


def alpha_deg_flat(q: tuple[float, float, float, float], forward: bool) -> float:
    """Alpha [deg] of a unit xyzw quaternion tuple (the teleop hot path; :func:`pose_angles` in general)."""
    return _angles_rad(_quat_to_axes(*q), forward)[0] * _RAD2DEG


def _on_high_side(ref: float, lo: float, hi: float) -> bool:
    """Whether angle ``ref`` [deg] is on ``hi``'s side of the range [lo, hi]: inside it, the upper half;
    outside it, nearer ``hi`` than ``lo`` around the circle."""
    if lo <= ref <= hi:
        return ref >= 0.5 * (lo + hi)
    return (ref - hi) % 360.0 <= (lo - ref) % 360.0


def clip_alpha(alpha_deg: float, lo: float, hi: float, alpha_ref_deg: float | None = None) -> float:
    """Alpha [deg] clipped to [lo, hi], with the hysteresis near ±180 deg (module docstring) when the
    reference ``alpha_ref_deg`` [deg] (the arm's alpha now) is given."""
    c = clip_scalar(alpha_deg, lo, hi)
    if alpha_ref_deg is not None and c != alpha_deg and abs(alpha_deg) >= 180.0 - ALPHA_HYSTERESIS_DEG:
        c = hi if _on_high_side(alpha_ref_deg, lo, hi) else lo
    return c


def constrain_orientation_flat(
    q: tuple[float, float, float, float], forward: bool, limits: ModeLimits, alpha_ref_deg: float | None = None
) -> tuple[tuple[float, float, float, float], tuple[bool, bool, bool]]:
    """Rotation constraint on a unit xyzw quaternion tuple (the teleop hot path).

    Args:
        alpha_ref_deg: the arm's alpha now [deg] (the TCP's), for the alpha hysteresis; None: plain clip.

    Returns:
        ``(q_out, (alpha_clipped, beta_clipped, gamma_clipped))``; ``q_out is q`` when nothing was clipped.
    """
    a, b, g = _angles_rad(_quat_to_axes(*q), forward)
    a_deg, b_deg, g_deg = a * _RAD2DEG, b * _RAD2DEG, g * _RAD2DEG
    (a_lo, a_hi), (b_lo, b_hi), (g_lo, g_hi) = limits.alpha, limits.beta, limits.gamma
    ca, cb, cg = (
        clip_alpha(a_deg, a_lo, a_hi, alpha_ref_deg),
        clip_scalar(b_deg, b_lo, b_hi),
        clip_scalar(g_deg, g_lo, g_hi),
    )
    flags = (ca != a_deg, cb != b_deg, cg != g_deg)
    if not (flags[0] or flags[1] or flags[2]):
        return q, flags
    edge = 90.0 - REBUILD_MARGIN_DEG
    cb = clip_scalar(cb, -edge, edge)
    cg = clip_scalar(cg, -edge, edge)
    m = _rebuild(ca * _DEG2RAD, cb * _DEG2RAD, cg * _DEG2RAD, forward)
    out = _matrix_to_quat_scalar(*m)
    if out[0] * q[0] + out[1] * q[1] + out[2] * q[2] + out[3] * q[3] < 0.0:
        out = (-out[0], -out[1], -out[2], -out[3])
    return out, flags


def constrain_pose_with_status(
    position: ArrayLike, quat_xyzw: ArrayLike, mode: str, limits: ModeLimits | None = None,
    alpha_ref_deg: float | None = None,
) -> tuple[np.ndarray, np.ndarray, tuple[bool, ...]]:
    """Apply the box and rotation constraints of ``mode`` to a goal TCP pose.

    Args:
        position: goal TCP position [m] (3,), base frame.
        quat_xyzw: goal TCP orientation, base frame, quaternion xyzw (4,).
        mode: ``"forward"`` or ``"downward"``.
        limits: override of ``MODE_LIMITS[mode]``.
        alpha_ref_deg: the arm's alpha now [deg], for the alpha hysteresis near ±180 deg (module
            docstring); None: plain clip.

    Returns:
        ``(position, quat_xyzw, clipped)``: the constrained position [m] (3,), the constrained
        orientation xyzw (4,) (the input, normalised, when no angle was clipped) and 6 bools in
        :data:`CLIP_NAMES` order (x, y, z, alpha, beta, gamma).

    Raises:
        ValueError: unknown mode, non-finite position, or a zero/non-finite quaternion.
    """
    forward = _check_mode(mode)
    lim = MODE_LIMITS[mode] if limits is None else limits
    px, py, pz = np.asarray(position, dtype=float).tolist()
    if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
        raise ValueError(f"goal position {[px, py, pz]} is not finite")
    (x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi) = lim.x, lim.y, lim.z
    cx, cy, cz = clip_scalar(px, x_lo, x_hi), clip_scalar(py, y_lo, y_hi), clip_scalar(pz, z_lo, z_hi)
    q_in = np.asarray(quat_xyzw, dtype=float)
    q_unit = _unit_quat(q_in)
    q, rot_flags = constrain_orientation_flat(q_unit, forward, lim, alpha_ref_deg)
    if q is q_unit and abs(float(q_in @ q_in) - 1.0) < 1e-12:
        q_out = np.array(q_in)  # untouched: bit-identical to the input
    else:
        q_out = np.array(q)
    return np.array([cx, cy, cz]), q_out, (cx != px, cy != py, cz != pz, *rot_flags)


def constrain_pose(
    position: ArrayLike, quat_xyzw: ArrayLike, mode: str, limits: ModeLimits | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`constrain_pose_with_status` without the flags: ``(position [m] (3,), quat_xyzw (4,))``."""
    p, q, _ = constrain_pose_with_status(position, quat_xyzw, mode, limits)
    return p, q

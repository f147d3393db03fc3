"""The pure math of conservative skill inference (paper equation 26, with rotation done right).

``z_hat_t = (1 - xi_hat) * z_t + xi_hat * z_{t-1}`` blends the new skill towards the previously
executed one; each decoded action is slowed by ``s = 1 / (1 + xi_hat)`` (so never below half speed).

The paper scales the whole 9-d action by ``s``. A quaternion cannot be scaled (the authors' code
renormalised it afterwards, which undid the scaling), so here the rotation step is *slerped* from the
identity: ``slerp(identity, dquat, s)`` keeps the rotation axis and multiplies the rotation angle by
``s``. The gripper command stays sign-based (``grip >= 0`` close, ``< 0`` open); its recorded value is
multiplied by ``s`` which keeps the sign, so a grasp is never weakened. ``mode_change`` is not scaled:
it is quantised to -1 / 0 / +1 with a dead band.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from teleskill.spaces import ACTION_DIM, ACTION_SLICES

_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def speed_factor(xi_hat: float) -> float:
    """``s = 1 / (1 + xi_hat)``, in (0.5, 1] for ``xi_hat`` in [0, 1)."""
    return 1.0 / (1.0 + float(xi_hat))


def blend_skill(z_t: npt.ArrayLike, z_prev: npt.ArrayLike | None, xi_hat: float) -> np.ndarray:
    """Conservative skill: ``(1 - xi_hat) * z_t + xi_hat * z_prev``.

    Args:
        z_t: the new skill embedding, shape (nz,).
        z_prev: the previous skill, shape (nz,), or None at the first skill of an episode (then ``z_t``
            is returned). The policy passes the previous decision's own skill before blending
            (``InferenceConfig.blend_with="predicted"``) or the executed, blended one (``"executed"``).
        xi_hat: normalised uncertainty in [0, 1].

    Returns:
        The blended skill, shape (nz,), float64.
    """
    z = np.asarray(z_t, dtype=np.float64)
    if z_prev is None:
        return z.copy()
    zp = np.asarray(z_prev, dtype=np.float64)
    if zp.shape != z.shape:
        raise ValueError(f"z_prev shape {zp.shape} differs from z_t shape {z.shape}")
    return (1.0 - xi_hat) * z + xi_hat * zp


def slerp_from_identity(quat: npt.ArrayLike, s: float) -> np.ndarray:
    """``slerp(identity, q, s)``: the rotation of ``q`` (xyzw) about the same axis by ``s`` times its angle.

    ``q`` is normalised first and taken on the short path (``w >= 0``); a zero or non-finite
    quaternion gives the identity.

    Args:
        quat: rotation quaternion xyzw, shape (4,), any norm.
        s: interpolation fraction, 0 = identity, 1 = ``q``.

    Returns:
        Unit quaternion xyzw, shape (4,).
    """
    q = np.asarray(quat, dtype=np.float64)
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n < 1e-12:
        return _IDENTITY.copy()
    q = q / n
    if q[3] < 0.0:
        q = -q
    v = q[:3]
    sin_half = float(np.linalg.norm(v))
    if sin_half < 1e-15:
        return _IDENTITY.copy()
    half = np.arctan2(sin_half, q[3])  # half the rotation angle, in [0, pi/2]
    out = np.empty(4)
    out[:3] = v / sin_half * np.sin(s * half)
    out[3] = np.cos(s * half)
    return out


def rotation_angle(quat: npt.ArrayLike) -> float:
    """Rotation angle [rad] in [0, pi] of a quaternion xyzw (any non-zero norm)."""
    q = np.asarray(quat, dtype=np.float64)
    q = q / np.linalg.norm(q)
    return float(2.0 * np.arctan2(np.linalg.norm(q[:3]), abs(q[3])))


def scale_action(action9: npt.ArrayLike, s: float, mode_deadband: float = 0.5) -> np.ndarray:
    """Slow one decoded action down by the speed factor ``s``.

    Args:
        action9: decoded action (9,): ``dpos`` TCP velocity [m/s] base frame (3), ``dquat`` xyzw (4),
            ``grip`` (1), ``mode_change`` (1).
        s: speed factor in (0, 1].
        mode_deadband: ``|mode_change|`` below this becomes 0; otherwise its sign (+1 / -1).

    Returns:
        The executed action (9,): ``dpos * s``, ``slerp(identity, dquat, s)``, ``grip * s`` (same sign,
        so the executor's sign-based grip command is unchanged), quantised ``mode_change``.
    """
    a = np.asarray(action9, dtype=np.float64)
    if a.shape != (ACTION_DIM,):
        raise ValueError(f"action must have shape ({ACTION_DIM},), got {a.shape}")
    out = np.empty(ACTION_DIM)
    out[ACTION_SLICES["dpos"]] = a[ACTION_SLICES["dpos"]] * s
    out[ACTION_SLICES["dquat"]] = slerp_from_identity(a[ACTION_SLICES["dquat"]], s)
    out[ACTION_SLICES["grip"]] = a[ACTION_SLICES["grip"]] * s
    m = float(a[ACTION_SLICES["mode_change"]][0])
    out[ACTION_SLICES["mode_change"]] = np.sign(m) if abs(m) >= mode_deadband else 0.0
    return out

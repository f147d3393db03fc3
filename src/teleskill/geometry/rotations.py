"""Quaternion and rotation helpers. Quaternions are **xyzw** (scalar last) everywhere.

Every function accepts one quaternion ``(4,)`` / rotation ``(3, 3)`` / rotation vector ``(3,)``, or a
batch with the component axis last (``(..., 4)``, ``(..., 3, 3)``, ``(..., 3)``). Single inputs take a
plain-``math`` path (a few hundred nanoseconds, used by the teleop tick); batches are vectorised numpy.
Rotation matrices map vectors from the rotated (body) frame to the reference frame: ``v_ref = R @ v_body``.
The Hamilton product is used: ``quat_mul(a, b)`` is the rotation ``b`` followed by ``a``, so
``quat_to_matrix(quat_mul(a, b)) == quat_to_matrix(a) @ quat_to_matrix(b)``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

_SMALL_ANGLE = 1e-8


def _single(x: np.ndarray, n: int) -> bool:
    return x.ndim == 1 and x.shape[0] == n


def normalize_quat(q: ArrayLike) -> np.ndarray:
    """Unit quaternion(s) ``q / |q|``, xyzw.

    Args:
        q: quaternion(s) xyzw, shape (4,) or (..., 4).

    Returns:
        Unit quaternion(s), same shape.

    Raises:
        ValueError: if any quaternion has zero norm or non-finite components.
    """
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise ValueError(f"a quaternion needs 4 components (xyzw), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"quaternion has non-finite components: {q}; check the source of the orientation")
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ValueError("quaternion has zero norm; an orientation must be a non-zero xyzw quaternion")
    return q / n


def quat_mul(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of xyzw quaternions (rotation ``b`` first, then ``a``).

    Args:
        a, b: quaternions xyzw, shape (4,) or broadcastable (..., 4).

    Returns:
        The product, xyzw, shape (4,) or the broadcast shape.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if _single(a, 4) and _single(b, 4):
        ax, ay, az, aw = a.tolist()
        bx, by, bz, bw = b.tolist()
        return np.array(
            [
                aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw,
                aw * bw - ax * bx - ay * by - az * bz,
            ]
        )
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conj(q: ArrayLike) -> np.ndarray:
    """Conjugate ``(-x, -y, -z, w)`` (the inverse of a unit quaternion), shape (4,) or (..., 4)."""
    q = np.array(q, dtype=float)
    q[..., :3] *= -1.0
    return q


def quat_to_matrix(q: ArrayLike) -> np.ndarray:
    """Rotation matrix of xyzw quaternion(s) (normalised first, so any non-zero quaternion works).

    Args:
        q: quaternion(s) xyzw, shape (4,) or (..., 4).

    Returns:
        Rotation matrix, shape (3, 3) or (..., 3, 3).
    """
    q = np.asarray(q, dtype=float)
    if _single(q, 4):
        x, y, z, w = q.tolist()
        n2 = x * x + y * y + z * z + w * w
        s = 2.0 / n2 if n2 > 0.0 else 0.0
        xx, yy, zz = s * x * x, s * y * y, s * z * z
        xy, xz, yz = s * x * y, s * x * z, s * y * z
        wx, wy, wz = s * w * x, s * w * y, s * w * z
        return np.array(
            [
                [1.0 - yy - zz, xy - wz, xz + wy],
                [xy + wz, 1.0 - xx - zz, yz - wx],
                [xz - wy, yz + wx, 1.0 - xx - yy],
            ]
        )
    x, y, z, w = np.moveaxis(q, -1, 0)
    n2 = x * x + y * y + z * z + w * w
    s = np.where(n2 > 0.0, 2.0 / np.where(n2 > 0.0, n2, 1.0), 0.0)
    rows = [
        [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
        [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)],
        [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_quat(R: ArrayLike) -> np.ndarray:
    """Unit xyzw quaternion of rotation matrix(es), with ``w >= 0`` (Shepperd's method).

    Args:
        R: rotation matrix, shape (3, 3) or (..., 3, 3); assumed orthonormal with det +1.

    Returns:
        Quaternion xyzw, shape (4,) or (..., 4).

    Raises:
        ValueError: if ``R`` has non-finite entries.
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"a rotation matrix must be 3x3, got shape {R.shape}")
    if not np.all(np.isfinite(R)):
        raise ValueError("rotation matrix has non-finite entries; check the pose that produced it")
    if R.ndim == 2:
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = R.tolist()
        return np.array(_matrix_to_quat_scalar(m00, m01, m02, m10, m11, m12, m20, m21, m22))
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    q = np.where(q[:, 3:4] < 0.0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def _matrix_to_quat_scalar(
    m00: float, m01: float, m02: float, m10: float, m11: float, m12: float, m20: float, m21: float, m22: float
) -> tuple[float, float, float, float]:
    """Shepperd's method on the 9 entries of a rotation matrix; unit xyzw with ``w >= 0``."""
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        x, y, z, w = (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 1e-300))
        x, y, z, w = 0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s
    elif m11 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m11 - m00 - m22, 1e-300))
        x, y, z, w = (m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 + m22 - m00 - m11, 1e-300))
        x, y, z, w = (m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if w < 0.0:
        n = -n
    return x / n, y / n, z / n, w / n


def axis_angle_to_quat(axis_angle_vec: ArrayLike) -> np.ndarray:
    """Quaternion xyzw of a rotation vector (axis times angle [rad]), shape (3,) or (..., 3) -> (..., 4)."""
    v = np.asarray(axis_angle_vec, dtype=float)
    if v.shape[-1:] != (3,):
        raise ValueError(f"a rotation vector needs 3 components, got shape {v.shape}")
    theta = np.linalg.norm(v, axis=-1, keepdims=True)
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    # sin(theta/2)/theta -> 1/2 as theta -> 0.
    k = np.where(small, 0.5 - theta**2 / 48.0, np.sin(0.5 * safe) / safe)
    q = np.concatenate([v * k, np.cos(0.5 * theta)], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_to_axis_angle(q: ArrayLike) -> np.ndarray:
    """Rotation vector (axis times angle [rad], angle in [0, pi]) of xyzw quaternion(s) -> (3,) or (..., 3)."""
    q = normalize_quat(q)
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    vec = q[..., :3]
    s = np.linalg.norm(vec, axis=-1, keepdims=True)
    w = q[..., 3:4]
    theta = 2.0 * np.arctan2(s, w)
    small = s < 1e-12
    # near identity (|xyz| ~ 0, so w ~ 1): theta / sin(theta / 2) -> 2 / w
    k = np.where(small, 2.0 / np.where(small, w, 1.0), theta / np.where(small, 1.0, s))
    return vec * k


def quat_angle(a: ArrayLike, b: ArrayLike) -> np.ndarray | float:
    """Geodesic angle [rad] in [0, pi] between orientations ``a`` and ``b`` (xyzw; sign-invariant).

    Returns a float for single quaternions, an array of shape (...) for batches.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if _single(a, 4) and _single(b, 4):
        ax, ay, az, aw = a.tolist()
        bx, by, bz, bw = b.tolist()
        na = math.sqrt(ax * ax + ay * ay + az * az + aw * aw)
        nb = math.sqrt(bx * bx + by * by + bz * bz + bw * bw)
        # relative rotation a ⊗ conj(b)
        x = -aw * bx + ax * bw - ay * bz + az * by
        y = -aw * by + ax * bz + ay * bw - az * bx
        z = -aw * bz - ax * by + ay * bx + az * bw
        w = aw * bw + ax * bx + ay * by + az * bz
        return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w)) if na * nb > 0.0 else math.nan
    rel = quat_mul(normalize_quat(a), quat_conj(normalize_quat(b)))
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., :3], axis=-1), np.abs(rel[..., 3]))


def quat_slerp(a: ArrayLike, b: ArrayLike, t: float) -> np.ndarray:
    """Spherical linear interpolation from ``a`` (t = 0) to ``b`` (t = 1) along the shorter arc.

    Args:
        a, b: unit quaternions xyzw, shape (4,) or broadcastable (..., 4).
        t: interpolation parameter (usually in [0, 1]).

    Returns:
        Unit quaternion(s) xyzw.
    """
    a = normalize_quat(a)
    b = normalize_quat(b)
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0.0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    near = theta < 1e-6
    st = np.where(near, 1.0, np.sin(theta))
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / st)
    wb = np.where(near, t, np.sin(t * theta) / st)
    q = wa * a + wb * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def rotation_about_axis(axis: int, angle: float) -> np.ndarray:
    """Elementary rotation matrix (3, 3) about base axis ``axis`` (0 = x, 1 = y, 2 = z) by ``angle`` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    if axis == 0:
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == 1:
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    if axis == 2:
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    raise ValueError(f"axis must be 0 (x), 1 (y) or 2 (z), got {axis}")

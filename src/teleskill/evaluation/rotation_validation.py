"""Rotation-constraint validation (the paper's Fig. 5): operator orientations against the constrained TCP.

For each configuration mode a synthetic operator wrist motion starts at the mode's nominal TCP
orientation (forward kinematics of the mode's base joints) and rotates about the base-frame x, then y,
then z axis, ``amplitude_deg * sin(2 pi t / segment_s)`` each, one segment per axis (or any list of
xyzw orientations, e.g. from recorded episodes). Every orientation is constrained with
:func:`teleskill.constraints.constrain_pose`; the plane-projected angles (alpha, beta, gamma) [deg] of
input and output are compared with the Table I limits. ``max_violation_deg`` is how far any constrained
angle lies outside its limit (0 means the constraint holds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teleskill.config import Config, num

ANGLES = ("alpha", "beta", "gamma")


@dataclass
class RotationSweepConfig(Config):
    """The synthetic operator motion.

    Attributes:
        amplitude_deg: rotation amplitude about each axis [deg].
        segment_s: duration of the sweep about one axis [s].
        rate_hz: samples per second [Hz].
    """

    amplitude_deg: float = num(150.0, ge=0.0, le=360.0)
    segment_s: float = num(4.0, gt=0.0, le=3600.0)
    rate_hz: float = num(30.0, gt=0.0, le=1000.0)


def nominal_orientation(mode: str) -> np.ndarray:
    """The TCP orientation at the mode's base joint configuration, quaternion xyzw (4,), base frame."""
    from teleskill.constraints import mode_base_joints
    from teleskill.geometry.rotations import matrix_to_quat
    from teleskill.kinematics.ur_model import ur_model

    T = ur_model("ur3").fk(np.asarray(mode_base_joints(mode), dtype=float))
    return matrix_to_quat(T[:3, :3])


def sweep_orientations(mode: str, cfg: RotationSweepConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(t [s] (N,), quats xyzw (N, 4))`` of the synthetic operator motion of ``mode``."""
    from teleskill.geometry.rotations import axis_angle_to_quat, quat_mul

    cfg = cfg or RotationSweepConfig()
    q0 = nominal_orientation(mode)
    n = int(round(cfg.segment_s * cfg.rate_hz))
    ts, qs = [], []
    for axis in range(3):
        for i in range(n):
            t = i / cfg.rate_hz
            theta = np.radians(cfg.amplitude_deg) * np.sin(2.0 * np.pi * t / cfg.segment_s)
            v = np.zeros(3)
            v[axis] = theta
            qs.append(quat_mul(axis_angle_to_quat(v), q0))
            ts.append(axis * cfg.segment_s + t)
    return np.asarray(ts), np.asarray(qs)


def validate_mode(mode: str, quats: np.ndarray, t: np.ndarray | None = None) -> dict:
    """Constrain each orientation of ``quats`` (N, 4) xyzw in ``mode`` and compare the angles.

    Returns:
        ``{"mode", "t", "input": {angle: [deg]}, "constrained": {angle: [deg]}, "limits": {angle: (lo, hi)},
        "max_violation_deg", "clipped_fraction"}``.
    """
    from teleskill.constraints import MODE_LIMITS, constrain_pose, pose_angles

    lim = MODE_LIMITS[mode]
    lims = dict(zip(ANGLES, lim.angles_deg(), strict=True))
    pos = np.array([np.mean(lim.x), np.mean(lim.y), np.mean(lim.z)])
    inp = np.array([pose_angles(q, mode) for q in quats])
    out = np.array([pose_angles(constrain_pose(pos, q, mode)[1], mode) for q in quats])
    viol = 0.0
    for j, name in enumerate(ANGLES):
        lo, hi = lims[name]
        viol = max(viol, float(np.max(np.maximum(lo - out[:, j], out[:, j] - hi))))
    clipped = np.any(np.abs(inp - out) > 1e-6, axis=1)
    return {
        "mode": mode,
        "t": (np.arange(len(quats)) if t is None else np.asarray(t)).tolist(),
        "input": {a: inp[:, j].tolist() for j, a in enumerate(ANGLES)},
        "constrained": {a: out[:, j].tolist() for j, a in enumerate(ANGLES)},
        "limits": {a: list(v) for a, v in lims.items()},
        "max_violation_deg": max(viol, 0.0),
        "clipped_fraction": float(clipped.mean()) if len(clipped) else 0.0,
    }


def rotation_validation(cfg: RotationSweepConfig | None = None) -> dict:
    """Run the sweep in both modes: ``{"config", "modes": {mode: validate_mode(...)}}``."""
    from dataclasses import asdict

    from teleskill.spaces import MODES

    cfg = cfg or RotationSweepConfig()
    modes = {}
    for mode in MODES:
        t, q = sweep_orientations(mode, cfg)
        modes[mode] = validate_mode(mode, q, t)
    return {"config": asdict(cfg), "modes": modes}

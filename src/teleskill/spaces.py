"""The paper's state and action vectors: layout, names and helpers (no I/O).

State (16): ``q`` joint angles [rad] (6), ``tcp_pos`` base frame [m] (3), ``tcp_quat`` xyzw (4),
``gripper`` opening normalised 0 = closed .. 1 = open (1), ``mode`` one-hot ``[forward, downward]`` (2).

Action (9): ``dpos`` commanded TCP linear velocity in the base frame [m/s] (3) (the executor's goal is
``tcp_pos + dpos * position_lookahead_s``, :mod:`teleskill.teleop.execute`),
``dquat`` rotation action xyzw, ``q_act = q_vr (x) conj(q_tcp)`` (4), ``grip`` +1 close / -1 open (1),
``mode_change`` +1 switch to downward, -1 switch to forward, 0 none (1).
"""

from __future__ import annotations

import numpy as np

MODES: tuple[str, str] = ("forward", "downward")
STATE_DIM = 16
ACTION_DIM = 9

STATE_SLICES = {
    "q": slice(0, 6),
    "tcp_pos": slice(6, 9),
    "tcp_quat": slice(9, 13),
    "gripper": slice(13, 14),
    "mode": slice(14, 16),
}
ACTION_SLICES = {
    "dpos": slice(0, 3),
    "dquat": slice(3, 7),
    "grip": slice(7, 8),
    "mode_change": slice(8, 9),
}
STATE_NAMES = [f"q{i}" for i in range(6)] + ["x", "y", "z", "qx", "qy", "qz", "qw", "gripper", "mode_fwd", "mode_dwd"]
ACTION_NAMES = ["dx", "dy", "dz", "dqx", "dqy", "dqz", "dqw", "grip", "mode_change"]


def mode_one_hot(mode: str) -> np.ndarray:
    """``[1, 0]`` for ``forward``, ``[0, 1]`` for ``downward``; ValueError otherwise."""
    if mode not in MODES:
        raise ValueError(f"unknown configuration mode {mode!r}; expected one of {MODES}")
    out = np.zeros(2)
    out[MODES.index(mode)] = 1.0
    return out


def mode_from_one_hot(v: np.ndarray) -> str:
    """Inverse of :func:`mode_one_hot` (argmax)."""
    return MODES[int(np.argmax(np.asarray(v)[:2]))]


def start_action() -> np.ndarray:
    """The "previous action" before an episode's first tick: zero motion, identity rotation, gripper open
    (``grip`` -1), no mode change (the history input of a prior with ``prior_history="prev_action"``)."""
    a = null_action()
    a[7] = -1.0
    return a


def null_action() -> np.ndarray:
    """The episode-end action of Algorithm 1: zero step, identity rotation, no grip/mode change."""
    a = np.zeros(ACTION_DIM)
    a[6] = 1.0
    return a

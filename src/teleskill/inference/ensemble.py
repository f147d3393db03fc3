"""Temporal ensembling of overlapping skill chunks (ACT-style), the pure math.

With a receding horizon (``InferenceConfig.execute_steps`` = E < H) each decision decodes H actions but only the
first E run; the H - E actions the previous decision planned for the same ticks are thrown away. Temporal
ensembling keeps them: the action executed at step j of the new chunk is the weighted mean of the new chunk's
step j and the previous chunk's prediction for that tick, so a chunk decoded from a stale image is corrected by
the newer one and the newer one is smoothed by the older (ACT averages every chunk that covers a tick; with E =
H / 2 exactly one older chunk does).

Per action part (see :mod:`teleskill.spaces`): ``dpos`` [m/s] and ``grip`` are averaged linearly (the gripper
command stays sign-based downstream); ``dquat`` (xyzw) is averaged on the same hemisphere and renormalised (a
weighted chordal mean, exact enough for the few-degree per-tick rotations of a skill); ``mode_change`` is never
mixed: it stays the new chunk's, so a configuration switch is neither doubled nor halved.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from teleskill.spaces import ACTION_DIM, ACTION_SLICES


def ensemble_chunks(new: npt.ArrayLike, old_tail: npt.ArrayLike | None, old_weight: float) -> np.ndarray:
    """The new chunk with its first steps mixed with what the previous chunk planned for the same ticks.

    Args:
        new: the newly decoded actions (H, 9), denormalised.
        old_tail: the previous chunk's not-yet-executed actions (M, 9), M >= 0, step 0 = the tick of ``new[0]``;
            None or M = 0: nothing to mix.
        old_weight: weight of the older prediction, in [0, 1): 0 returns ``new`` unchanged, 0.5 the plain mean.

    Returns:
        (H, 9) actions: rows ``0 .. min(M, H) - 1`` mixed, the rest ``new``'s.

    Raises:
        ValueError: wrong shapes, or ``old_weight`` outside [0, 1).
    """
    a = np.array(new, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != ACTION_DIM:
        raise ValueError(f"new must have shape (H, {ACTION_DIM}), got {a.shape}")
    if not 0.0 <= old_weight < 1.0:
        raise ValueError(f"old_weight = {old_weight}: must be in [0, 1)")
    if old_tail is None or old_weight == 0.0:
        return a
    old = np.asarray(old_tail, dtype=np.float64)
    if old.ndim != 2 or old.shape[1] != ACTION_DIM:
        raise ValueError(f"old_tail must have shape (M, {ACTION_DIM}), got {old.shape}")
    n = min(len(old), len(a))
    if n == 0:
        return a
    w = float(old_weight)
    for part in ("dpos", "grip"):
        sl = ACTION_SLICES[part]
        a[:n, sl] = (1.0 - w) * a[:n, sl] + w * old[:n, sl]
    q_sl = ACTION_SLICES["dquat"]
    q_new, q_old = a[:n, q_sl], old[:n, q_sl]
    sign = np.where(np.sum(q_new * q_old, axis=1, keepdims=True) < 0.0, -1.0, 1.0)  # same hemisphere
    q = (1.0 - w) * q_new + w * sign * q_old
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    a[:n, q_sl] = np.where(norm > 1e-12, q / np.maximum(norm, 1e-12), q_new)
    return a

"""Per-decision uncertainty measures from one skill decision's K MC-dropout passes (pure numpy, no I/O).

Inputs of one decision: the K prior passes ``mu``, ``log_std`` (K, nz) and, for the measures in the
robot's own space, the K sampled skills decoded to action chunks, of which only the TCP velocity part
``dpos`` (K, H, 3) [m/s, base frame] is used. Names (``InferenceConfig.measure``):

``det_std``       the paper's ``xi``: std of the K covariance determinants (:func:`skill_uncertainty`);
``logdet_std``    std of the K log-determinants [nats];
``mean_spread``   epistemic spread of the means, ``tr Cov_k[mu_k] / tr E_k[Sigma_k]`` (law of total
                  variance: the between-pass part over the within-pass part; dimensionless);
``mixture_mi``    mutual information between the dropout mask and z of the K-component Gaussian mixture,
                  through the moment-matched **upper bound** ``1/2 log det(E[Sigma] + Cov[mu]) - mean_k 1/2
                  log det Sigma_k`` [nats] (a Gaussian has the largest entropy for a given covariance);
``tcp_spread``    the K decoded chunks integrated to TCP paths ``p_kh = dt * sum_{i<=h} dpos_ki``; their
                  RMS distance from the mean path, averaged over the H steps [m];
``chunk_shift``   temporal consistency (as in Sentinel's STAC): energy distance between this decision's K
                  predicted TCP velocities and the previous decision's, over the steps both predicted
                  (the previous chunk's last step against this one's first when they do not overlap),
                  averaged [m/s]; 0 at the first decision of an episode;
``rot_spread``    the K decoded chunks' rotation actions ``dquat`` (xyzw, the goal offset of the TCP
                  orientation) as rotation vectors; their RMS distance from the mean, averaged over the H steps
                  [rad] (where a pour tips the bottle);
``grip_spread``   the K decoded chunks' gripper commands (``grip``, +1 close / -1 open, clipped to [-1, 1]):
                  their standard deviation over K, averaged over the H steps (0 = every sample agrees, 1 =
                  half of them open while half close; where a held bottle is let go);
``rnd``           novelty of [image feature, state] from random network distillation
                  (:mod:`teleskill.inference.novelty`), not computed here;
``state_knn``     novelty of the normalised state alone: mean distance to its k nearest demonstration
                  states (:mod:`teleskill.inference.state_novelty`), not computed here;
``grip_knn``      the same for the gripper opening alone (same module);
``state_grip_knn`` the larger of ``state_knn`` and ``grip_knn``, each over the largest novelty a held-out
                  demonstration shows (leave-one-episode-out; same module).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy.spatial.distance import cdist

from teleskill.inference.uncertainty import logdet_spread, skill_uncertainty

#: the paper's measure (``InferenceConfig.measure = "auto"`` without a calibration that selected another).
PAPER_MEASURE = "det_std"
#: every measure name, the paper's first.
MEASURES: tuple[str, ...] = ("det_std", "logdet_std", "mean_spread", "mixture_mi", "tcp_spread", "chunk_shift",
                             "rot_spread", "grip_spread", "rnd", "state_knn", "grip_knn", "state_grip_knn")
#: the measures of the state kNN beside a checkpoint (``teleskill novelty``).
STATE_KNN_MEASURES: tuple[str, ...] = ("state_knn", "grip_knn", "state_grip_knn")
#: the measures that need the K decoded chunks.
DECODED_MEASURES: tuple[str, ...] = ("tcp_spread", "chunk_shift", "rot_spread", "grip_spread")


def check_measure(name: str) -> str:
    """``name`` if it is a known measure, else ValueError listing them."""
    if name not in MEASURES:
        raise ValueError(f"unknown uncertainty measure {name!r}; use one of {', '.join(MEASURES)}")
    return name


def _moments(mu: npt.ArrayLike, log_std: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(mu, dtype=np.float64)
    ls = np.asarray(log_std, dtype=np.float64)
    if m.ndim != 2 or m.shape != ls.shape or m.shape[0] < 1:
        raise ValueError(f"mu and log_std must both be (K, nz) with K >= 1, got {m.shape} and {ls.shape}")
    if not (np.isfinite(m).all() and np.isfinite(ls).all()):
        raise ValueError("mu / log_std contain NaN or inf: the skill prior produced an invalid output")
    return m, ls


def mean_spread(mu: npt.ArrayLike, log_std: npt.ArrayLike) -> float:
    """``tr Cov_k[mu_k] / tr E_k[diag sigma_k^2]`` (ddof 0), >= 0; 0 when the K means agree."""
    m, ls = _moments(mu, log_std)
    between = float(m.var(axis=0).sum())
    within = float(np.exp(2.0 * ls).mean(axis=0).sum())
    return between / within if within > 0.0 else (0.0 if between == 0.0 else math.inf)


def mixture_mi(mu: npt.ArrayLike, log_std: npt.ArrayLike) -> float:
    """Moment-matched upper bound on the mixture's mutual information [nats], >= 0.

    ``1/2 log det(E_k[Sigma_k] + Cov_k[mu_k]) - mean_k 1/2 log det Sigma_k`` with diagonal ``Sigma_k`` and
    the full (ddof 0) covariance of the means.
    """
    m, ls = _moments(mu, log_std)
    cov = np.cov(m, rowvar=False, ddof=0) if m.shape[0] > 1 else np.zeros((m.shape[1], m.shape[1]))
    total = np.diag(np.exp(2.0 * ls).mean(axis=0)) + np.atleast_2d(cov)
    sign, logdet_total = np.linalg.slogdet(total)
    if sign <= 0:
        return math.inf
    mean_logdet = float((2.0 * ls.sum(axis=1)).mean())
    return max(0.5 * (float(logdet_total) - mean_logdet), 0.0)


def tcp_paths(dpos: npt.ArrayLike, dt: float) -> np.ndarray:
    """TCP displacement paths [m] (K, H, 3) of K decoded velocity chunks ``dpos`` (K, H, 3) [m/s]."""
    d = np.asarray(dpos, dtype=np.float64)
    if d.ndim != 3 or d.shape[2] != 3:
        raise ValueError(f"dpos must be (K, H, 3), got {d.shape}")
    return np.cumsum(d, axis=1) * float(dt)


def tcp_spread(dpos: npt.ArrayLike, dt: float) -> float:
    """RMS distance [m] of the K decoded TCP paths from their mean path, averaged over the H steps."""
    p = tcp_paths(dpos, dt)
    dev = p - p.mean(axis=0, keepdims=True)
    return float(np.sqrt((dev**2).sum(axis=2).mean(axis=0)).mean())


def rot_spread(dquat: npt.ArrayLike) -> float:
    """RMS distance [rad] of the K decoded rotation actions (K, H, 4) xyzw, as rotation vectors, from their
    mean, averaged over the H steps. A non-unit quaternion is normalised; NaN when one is zero or non-finite
    (the executor holds on such an action; a NaN measure that drives CSI holds the robot still)."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(dquat, dtype=np.float64)
    if q.ndim != 3 or q.shape[2] != 4:
        raise ValueError(f"dquat must be (K, H, 4) xyzw, got {q.shape}")
    norm = np.linalg.norm(q, axis=2, keepdims=True)
    if not (np.isfinite(q).all() and (norm > 1e-9).all()):
        return math.nan
    rv = Rotation.from_quat((q / norm).reshape(-1, 4)).as_rotvec().reshape(q.shape[0], q.shape[1], 3)
    dev = rv - rv.mean(axis=0, keepdims=True)
    return float(np.sqrt((dev**2).sum(axis=2).mean(axis=0)).mean())


def grip_spread(grip: npt.ArrayLike) -> float:
    """Standard deviation over the K samples of the decoded gripper command (K, H) (+1 close / -1 open,
    clipped to [-1, 1]), averaged over the H steps; in [0, 1]."""
    g = np.asarray(grip, dtype=np.float64)
    if g.ndim == 3 and g.shape[2] == 1:
        g = g[..., 0]
    if g.ndim != 2:
        raise ValueError(f"grip must be (K, H), got {g.shape}")
    return float(np.clip(g, -1.0, 1.0).std(axis=0).mean())


def energy_distance(x: npt.ArrayLike, y: npt.ArrayLike) -> float:
    """Energy distance ``2 E|X-Y| - E|X-X'| - E|Y-Y'|`` (>= 0) between samples x (N, d) and y (M, d)."""
    a = np.asarray(x, dtype=np.float64)
    b = np.asarray(y, dtype=np.float64)
    return max(2.0 * float(cdist(a, b).mean()) - float(cdist(a, a).mean()) - float(cdist(b, b).mean()), 0.0)


def chunk_shift(dpos: npt.ArrayLike, prev_dpos: npt.ArrayLike | None, executed: int) -> float:
    """Temporal consistency: how far this decision's chunk departs from the previous decision's [m/s].

    Args:
        dpos: this decision's K predicted TCP velocity chunks (K, H, 3) [m/s].
        prev_dpos: the previous decision's (K', H, 3), or None (first decision: returns 0).
        executed: ticks of the previous chunk executed before this decision (0..H).

    Returns:
        The energy distance of the two sample sets at each overlapping step (previous step
        ``executed + i`` against this step ``i``), averaged; without overlap (``executed >= H``), the
        previous chunk's last step against this chunk's first.
    """
    d = np.asarray(dpos, dtype=np.float64)
    if prev_dpos is None:
        return 0.0
    p = np.asarray(prev_dpos, dtype=np.float64)
    h = d.shape[1]
    if p.shape[1:] != d.shape[1:]:
        raise ValueError(f"previous chunk {p.shape} and this chunk {d.shape} differ in shape")
    n_overlap = h - int(executed)
    if n_overlap <= 0:
        return energy_distance(p[:, -1], d[:, 0])
    return float(np.mean([energy_distance(p[:, executed + i], d[:, i]) for i in range(n_overlap)]))


def prior_measures(mu: npt.ArrayLike, log_std: npt.ArrayLike) -> dict[str, float]:
    """The measures of the prior's K passes alone: det_std, logdet_std, mean_spread, mixture_mi."""
    ls = np.asarray(log_std, dtype=np.float64)
    return {"det_std": skill_uncertainty(ls), "logdet_std": logdet_spread(ls),
            "mean_spread": mean_spread(mu, ls), "mixture_mi": mixture_mi(mu, ls)}


def running_score(times: npt.ArrayLike, scores: npt.ArrayLike, window_s: float) -> np.ndarray:
    """Mean of the decision scores in ``(t - window_s, t]`` at every decision time ``t``, shape (N,).

    ``window_s <= 0`` returns the scores themselves. NaN scores are left out of the means (NaN where a
    window holds none).
    """
    t = np.asarray(times, dtype=np.float64)
    s = np.asarray(scores, dtype=np.float64)
    if t.shape != s.shape:
        raise ValueError(f"times {t.shape} and scores {s.shape} differ in shape")
    if window_s <= 0.0:
        return s.copy()
    out = np.full(s.shape, np.nan)
    for i in range(s.size):
        w = s[(t > t[i] - window_s) & (t <= t[i])]
        w = w[np.isfinite(w)]
        if w.size:
            out[i] = float(w.mean())
    return out


def decision_series(decisions: list[dict], measure: str, window_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``(times [s], scores)`` of logged skill decisions (dicts with ``time`` and the measures by name) under
    ``measure``; the running mean over ``window_s`` (:func:`running_score`) when > 0. A missing value is NaN."""
    t = np.array([float(d["time"]) for d in decisions], dtype=float)
    s = np.array([float(d.get(measure, math.nan)) for d in decisions], dtype=float)
    return t, running_score(t, s, window_s) if window_s > 0 else s


def quantile_normalise(xi: float, values: npt.ArrayLike, probs: npt.ArrayLike, floor: float) -> float:
    """``xi_hat`` from an empirical CDF ``F`` of held-out scores: ``(F(xi) - floor) / (1 - floor)`` in [0, 1).

    Args:
        xi: the score of this decision (NaN: maximal caution).
        values: increasing score quantiles of the held-out decisions.
        probs: their probabilities (increasing, in [0, 1]).
        floor: the probability below which ``xi_hat`` is 0 (e.g. 0.5: the median held-out decision runs
            at full speed), in [0, 1).

    Returns:
        ``xi_hat`` in [0, 1), the largest value strictly below 1 at or above the held-out maximum.
    """
    top = float(np.nextafter(1.0, 0.0))
    if not xi >= -math.inf:  # NaN
        return top
    f = float(np.interp(xi, np.asarray(values, dtype=np.float64), np.asarray(probs, dtype=np.float64)))
    return min(max((f - floor) / (1.0 - floor), 0.0), top)

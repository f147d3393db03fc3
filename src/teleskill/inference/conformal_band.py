"""A time-varying one-sided conformal band on the running uncertainty score (FAIL-Detect style, issue 16).

A single threshold on the running score must sit above the highest score *any* successful episode reaches
at *any* time, so it is set by the loudest phase of a successful episode (for the paper's ``det_std``: the
first second, before the skill prior has settled). A band lets the threshold follow the phase: high where
successful episodes are loud, low where they are quiet, with the same episode-level guarantee.

Fit on the running scores of successful calibration episodes, in time bins of ``bin_s`` seconds since the
episode start:

* per episode and bin, the bin's highest running score ``v_ib``;
* per bin, the mean ``m_b`` and the standard deviation ``s_b`` over the episodes that reached it (``s_b``
  floored at ``scale_floor`` x the spread of all ``v_ib``, so a bin where every success is equally quiet
  does not make a tiny difference an alarm); bins that fewer than ``min_episodes`` episodes reached are
  pooled with every later bin into one last bin;
* per episode, its normalised excess ``e_i = max_b (v_ib - m_b) / s_b``;
* ``q``: the split-conformal ``ceil((n + 1)(1 - alpha))``-th smallest ``e_i`` (:func:`conformal_rank`; with a
  ``confidence``, the training-conditional rank);
* the band: ``threshold_b = m_b + q s_b``; after the last bin, the last bin's threshold;
* tolerance to timing (``shift_bins``, default :data:`DEFAULT_SHIFT_BINS`): each bin takes the largest threshold of
  the bins within ``shift_bins`` of it. A phase that comes one bin later than in every calibration success (a grasp
  a little late) would otherwise meet a quiet bin's low threshold. On the twentieth session's pick-and-place rollouts
  the plain band raised false alarms on 6.7-24 % of fresh successes, 16 of 21 of them at one bin edge; the tolerant
  one raised 0-3.4 % (docs/uncertainty.md). The thresholds only rise, so the guarantee below still holds.

A fresh successful episode whose bins are exchangeable with the calibration episodes' crosses the band
with probability <= alpha, up to the slack of estimating ``m_b`` and ``s_b`` on the same episodes
(report the false-alarm rate measured on fresh successes). :func:`conformal_threshold`, the split-conformal
quantile both the band and the single threshold use, lives here too. Pure math, no I/O.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy.ndimage import maximum_filter1d

#: bins of timing a band tolerates by default (:func:`fit_band`); 0 = the plain band
DEFAULT_SHIFT_BINS = 1


def conformal_rank(n: int, alpha: float, confidence: float = 0.0) -> int:
    """The rank k (1-based) of the calibration score that split conformal takes as its threshold among n.

    ``confidence`` = 0: ``ceil((n + 1)(1 - alpha))``, so that a fresh exchangeable episode exceeds it with probability
    <= alpha *on average over calibration draws* (marginal). The rate a given calibration delivers varies from draw to
    draw: for continuous scores it is Beta(n + 1 - k, k) distributed (Vovk 2012, training-conditional conformal),
    with a standard deviation of about sqrt(alpha / n), 2.6 points at n = 71 and alpha = 0.05.

    ``confidence`` = delta in (0, 1): the smallest k whose delivered rate is <= alpha with probability >= delta over
    calibration draws (``scipy.stats.beta.cdf(alpha, n + 1 - k, k) >= delta``): a stated false-alarm rate that holds
    for this calibration, not only on average, at the cost of a higher threshold.

    Raises:
        ValueError: alpha or confidence outside their ranges, or n too small for them (the message says how many
            episodes are needed).
    """
    from scipy.stats import beta

    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if not 0.0 <= confidence < 1.0:
        raise ValueError(f"confidence must be in [0, 1) (0 = marginal), got {confidence}")
    if confidence == 0.0:
        k = math.ceil((n + 1) * (1.0 - alpha))
        if k > n:
            raise ValueError(f"alpha = {alpha} needs at least {math.ceil(1.0 / alpha) - 1} successful calibration "
                             f"episodes, got {n}; run more calibration rollouts or raise alpha")
        return k
    ks = np.arange(1, n + 1)
    ok = np.flatnonzero(beta.cdf(alpha, n + 1 - ks, ks) >= confidence) if n > 0 else np.zeros(0, dtype=int)
    if ok.size == 0:
        need = math.ceil(math.log(1.0 - confidence) / math.log(1.0 - alpha))
        raise ValueError(f"alpha = {alpha} at confidence {confidence} needs at least {need} successful calibration "
                         f"episodes, got {n}; run more calibration rollouts, raise alpha or lower the confidence")
    return int(ks[ok[0]])


def false_alarm_bound(n: int, k: int, level: float = 0.9) -> float:
    """The false-alarm rate on fresh exchangeable episodes that a threshold at rank ``k`` of ``n`` continuous
    calibration scores stays below with probability ``level`` over calibration draws (the ``level`` quantile of
    Beta(n + 1 - k, k))."""
    from scipy.stats import beta

    return float(beta.ppf(level, n + 1 - k, k))


def conformal_threshold(episode_scores: npt.ArrayLike, alpha: float, confidence: float = 0.0) -> float:
    """Split-conformal threshold: the :func:`conformal_rank`-th smallest of n calibration episodes' maximal running
    scores (``ceil((n + 1)(1 - alpha))``-th by default), so that a fresh successful episode exceeds it with
    probability <= alpha (with ``confidence``: for this calibration, with that probability over draws).

    Raises:
        ValueError: alpha outside (0, 1), non-finite scores, or too few episodes for alpha (and confidence).
    """
    s = np.sort(np.asarray(episode_scores, dtype=np.float64).ravel())
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if s.size == 0 or not np.isfinite(s).all():
        raise ValueError("need finite running scores of at least one successful calibration episode")
    return float(s[conformal_rank(s.size, alpha, confidence) - 1])


def _bin_maxima(times: np.ndarray, scores: np.ndarray, bin_s: float, n_bins: int) -> np.ndarray:
    """(n_bins,) highest finite score per time bin; NaN where the episode has none; the last bin takes every
    later time."""
    out = np.full(n_bins, np.nan)
    ok = np.isfinite(scores) & np.isfinite(times)
    b = np.minimum(np.floor(np.maximum(times[ok], 0.0) / bin_s).astype(int), n_bins - 1)
    for i, v in zip(b, scores[ok], strict=True):
        out[i] = v if not np.isfinite(out[i]) else max(out[i], v)
    return out


def fit_band(episodes: list[tuple[npt.ArrayLike, npt.ArrayLike]], alpha: float, bin_s: float = 1.0,
             min_episodes: int = 10, scale_floor: float = 0.05, shift_bins: int = DEFAULT_SHIFT_BINS,
             confidence: float = 0.0) -> dict:
    """Fit the band on successful calibration episodes.

    Args:
        episodes: per successful episode, ``(times [s] since its start, running scores)`` of its decisions.
        alpha: target false-alarm rate on successful episodes, in (0, 1).
        bin_s: width of a time bin [s].
        min_episodes: a bin fewer episodes reached is pooled with every later bin.
        scale_floor: ``s_b`` is at least this fraction of the standard deviation of every bin maximum.
        shift_bins: each bin's threshold is the largest within this many bins of it (0 = the plain band).
        confidence: :func:`conformal_rank`'s (0 = marginal).

    Returns:
        ``{"bin_s", "times_s" (bin starts), "mean", "scale", "q", "threshold" (per bin), "episodes_per_bin",
        "alpha", "shift_bins", "confidence"}``, JSON-ready.

    Raises:
        ValueError: bad arguments, no finite score, or fewer episodes than alpha needs.
    """
    if not bin_s > 0.0 or min_episodes < 1 or not 0.0 <= scale_floor or shift_bins < 0:
        raise ValueError(f"bin_s must be > 0, min_episodes >= 1, scale_floor >= 0, shift_bins >= 0 (got {bin_s}, "
                         f"{min_episodes}, {scale_floor}, {shift_bins})")
    eps = [(np.asarray(t, dtype=np.float64).ravel(), np.asarray(s, dtype=np.float64).ravel()) for t, s in episodes]
    eps = [(t, s) for t, s in eps if t.size == s.size and np.isfinite(s).any()]
    if not eps:
        raise ValueError("need at least one successful calibration episode with a finite running score")
    t_end = max(float(np.nanmax(t[np.isfinite(s)])) for t, s in eps)
    n_bins = int(math.floor(max(t_end, 0.0) / bin_s)) + 1
    v = np.stack([_bin_maxima(t, s, bin_s, n_bins) for t, s in eps])  # (episodes, bins)
    reached = np.isfinite(v).sum(0)
    last = int(np.flatnonzero(reached >= min(min_episodes, len(eps)))[-1]) + 1 if (reached > 0).any() else 1
    if last < n_bins:  # pool the sparse tail into one last bin
        tail = np.nanmax(np.where(np.isfinite(v[:, last - 1:]), v[:, last - 1:], -np.inf), axis=1)
        v = np.concatenate([v[:, :last - 1], np.where(np.isfinite(tail), tail, np.nan)[:, None]], axis=1)
    reached = np.isfinite(v).sum(0)
    mean = np.array([np.nanmean(c) if n else np.nan for c, n in zip(v.T, reached, strict=True)])
    sd = np.array([np.nanstd(c, ddof=1) if n > 1 else 0.0 for c, n in zip(v.T, reached, strict=True)])
    floor = scale_floor * float(np.nanstd(v)) if np.isfinite(v).sum() > 1 else 0.0
    scale = np.maximum(np.nan_to_num(sd), max(floor, 1e-300))
    excess = np.nanmax((v - mean) / scale, axis=1)
    q = conformal_threshold(excess, alpha, confidence)
    k = int(shift_bins)
    thr = maximum_filter1d(mean + q * scale, size=2 * k + 1, mode="nearest")  # the largest within k bins
    return {"bin_s": float(bin_s), "times_s": (np.arange(v.shape[1]) * bin_s).tolist(), "mean": mean.tolist(),
            "scale": scale.tolist(), "q": float(q), "threshold": thr.tolist(),
            "episodes_per_bin": reached.astype(int).tolist(), "alpha": float(alpha), "shift_bins": k,
            "confidence": float(confidence)}


def band_threshold(band: dict, t_s: float | npt.ArrayLike) -> float | np.ndarray:
    """The band's threshold at time(s) ``t_s`` [s] since the episode start (the last bin's after its end)."""
    thr = np.asarray(band["threshold"], dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    i = np.clip(np.floor(np.maximum(t, 0.0) / float(band["bin_s"])).astype(int), 0, thr.size - 1)
    out = thr[i]
    return float(out) if out.ndim == 0 else out

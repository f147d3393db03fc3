"""ROC curves, rank AUROC and cluster-bootstrap intervals (pure numpy/scipy, no I/O).

Scores are grouped by episode; the bootstrap resamples whole episodes (decisions of one episode are
not independent), recomputing the AUROC on each resample.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy.stats import rankdata


def auroc(scores: npt.ArrayLike, labels: npt.ArrayLike) -> float:
    """Area under the ROC curve (Mann-Whitney, ties count one half); NaN with one class only."""
    s = np.asarray(scores, dtype=np.float64).ravel()
    y = np.asarray(labels, dtype=bool).ravel()
    if s.shape != y.shape:
        raise ValueError(f"scores {s.shape} and labels {y.shape} differ in shape")
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return math.nan
    s = np.where(np.isnan(s), -np.inf, s)  # a missing score ranks lowest
    r = rankdata(s)
    return float((r[y].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def roc_curve(scores: npt.ArrayLike, labels: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """False- and true-positive rates (each (M,), from (0, 0) to (1, 1)) over every distinct threshold."""
    s = np.asarray(scores, dtype=np.float64).ravel()
    y = np.asarray(labels, dtype=bool).ravel()
    s = np.where(np.isnan(s), -np.inf, s)
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    last = np.r_[np.flatnonzero(np.diff(s) != 0), s.size - 1] if s.size else np.zeros(0, dtype=int)
    tp = np.cumsum(y)[last]
    fp = np.cumsum(~y)[last]
    n_pos, n_neg = max(int(y.sum()), 1), max(int((~y).sum()), 1)
    return np.r_[0.0, fp / n_neg], np.r_[0.0, tp / n_pos]


def bootstrap_auroc(groups: list[tuple[np.ndarray, np.ndarray]], n_boot: int = 1000, seed: int = 0,
                    level: float = 0.95) -> tuple[float, float, float]:
    """AUROC of the pooled groups and its percentile interval over ``n_boot`` resamples of the groups.

    Args:
        groups: one ``(scores (n_i,), labels (n_i,))`` per episode.
        n_boot: resamples.
        seed: seed of the resampling.
        level: interval coverage.

    Returns:
        ``(auroc, low, high)`` (NaN where a resample or the data hold one class only).
    """
    if not groups:
        return math.nan, math.nan, math.nan
    s_all = np.concatenate([g[0] for g in groups]).astype(np.float64)
    y_all = np.concatenate([g[1] for g in groups]).astype(bool)
    point = auroc(s_all, y_all)
    if math.isnan(point) or n_boot < 1:
        return point, math.nan, math.nan
    sizes = np.array([len(g[0]) for g in groups])
    starts = np.r_[0, np.cumsum(sizes)[:-1]]
    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(n_boot):
        pick = rng.integers(0, len(groups), len(groups))
        idx = np.concatenate([np.arange(starts[i], starts[i] + sizes[i]) for i in pick])
        a = auroc(s_all[idx], y_all[idx])
        if not math.isnan(a):
            vals.append(a)
    if not vals:
        return point, math.nan, math.nan
    lo, hi = np.quantile(vals, [(1 - level) / 2, 1 - (1 - level) / 2])
    return point, float(lo), float(hi)

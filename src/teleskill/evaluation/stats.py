"""Statistics for evaluation reports (pure numpy, no I/O)."""

from __future__ import annotations

import math

import numpy as np

#: two-sided 95 % normal quantile
Z95 = 1.959963984540054


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion.

    Args:
        successes: number of successes k (0 <= k <= n).
        trials: number of trials n (>= 0).
        z: normal quantile (default 95 % two-sided).

    Returns:
        (low, high) in [0, 1]; (0, 1) when ``trials`` is 0.
    """
    if trials < 0 or successes < 0 or successes > trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes}/{trials}")
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    z2 = z * z
    denom = 1.0 + z2 / trials
    centre = (p + z2 / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials * trials)) / denom
    low = 0.0 if successes == 0 else max(0.0, centre - half)  # exact bounds: no 1e-17 above 0 at k = 0
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


def auroc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve of ``scores`` for binary ``labels`` (ties count one half).

    Returns NaN when only one class is present.
    """
    s = np.asarray(scores, dtype=float).ravel()
    y = np.asarray(labels, dtype=bool).ravel()
    if s.shape != y.shape:
        raise ValueError(f"scores {s.shape} and labels {y.shape} differ in shape")
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    # Mann-Whitney U with average ranks for ties
    order = np.argsort(s, kind="mergesort")
    ranks = np.empty(len(s))
    sorted_s = s[order]
    i = 0
    while i < len(s):
        j = i
        while j + 1 < len(s) and sorted_s[j + 1] == sorted_s[i]:
            j += 1
        ranks[order[i : j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    u = ranks[y].sum() - n_pos * (n_pos + 1) / 2.0
    return float(u / (n_pos * n_neg))


def median_ratio(values: np.ndarray, mask_high: np.ndarray) -> float:
    """Median of ``values`` where ``mask_high`` divided by the median where not (NaN if either is empty
    or the low median is zero). Used for 'TCP speed at high-uncertainty moments relative to low'."""
    v = np.asarray(values, dtype=float)
    m = np.asarray(mask_high, dtype=bool)
    if m.sum() == 0 or (~m).sum() == 0:
        return float("nan")
    lo = float(np.median(v[~m]))
    if lo == 0.0:
        return float("nan")
    return float(np.median(v[m]) / lo)

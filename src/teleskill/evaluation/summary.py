"""Summary statistics of one evaluation arm (pure numpy over :class:`TrialResult` records).

"High uncertainty" moments are robot-controlled ticks whose ``xi_hat`` is above a threshold: a fixed
``threshold`` when one is given (> 0), otherwise the ``quantile`` (default 80th percentile) of all
robot-tick ``xi_hat`` values of the arm, pooled over its trials. The slow-down is
``1 - median(TCP speed | high) / median(TCP speed | not high)`` over robot ticks, where the TCP speed of a
tick is the speed its command produced (``tcp_speed[i]``, from tick i to i + 1).

That figure mixes CSI's caution with the task: where the uncertainty is high in phases the operator moves
fast through anyway (pouring's transport), it is negative even though CSI slowed every one of those ticks.
:func:`net_slowdown` takes the CSI-off arm's ratio, on the same seeds and weights, as the reference.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from teleskill.evaluation.results import ArmSummary, TrialResult
from teleskill.evaluation.stats import median_ratio, wilson_interval


def robot_tick_arrays(trials: list[TrialResult]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pooled ``(xi_hat, tcp_speed [m/s], speed_factor)`` over the robot-controlled ticks with a finite
    ``xi_hat`` that have a following tick (so a measured speed), each (N,)."""
    xs, vs, sfs = [], [], []
    for t in trials:
        n = len(t.tcp_speed)
        xh = np.asarray(t.xi_hat[:n], dtype=float)
        robot = np.array([a == "robot" for a in t.actor[:n]], dtype=bool) & np.isfinite(xh)
        xs.append(xh[robot])
        vs.append(np.asarray(t.tcp_speed, dtype=float)[robot])
        sfs.append(np.asarray(t.speed_factor[:n], dtype=float)[robot])
    if not xs:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    return np.concatenate(xs), np.concatenate(vs), np.concatenate(sfs)


def high_uncertainty_threshold(xi_hat: np.ndarray, threshold: float, quantile: float) -> tuple[float, str]:
    """The xi_hat threshold of "high uncertainty" and the rule that chose it."""
    if threshold > 0.0:
        return float(threshold), f"xi_hat > {threshold:g} (fixed)"
    if xi_hat.size == 0:
        return math.nan, f"xi_hat > {quantile:.0%} quantile of the arm's robot ticks (no robot ticks)"
    return float(np.quantile(xi_hat, quantile)), f"xi_hat > {quantile:.0%} quantile of the arm's robot ticks"


def net_slowdown(ratio_on: float, ratio_off: float) -> float:
    """CSI's own slow-down at high xi_hat, net of the task's phases: ``1 - ratio_on / ratio_off``.

    Args:
        ratio_on: ``speed_ratio_high_low`` of the CSI-on arm (median TCP speed at its high-xi_hat robot ticks
            over that at its other robot ticks).
        ratio_off: the same ratio of the CSI-off arm on the same seeds and weights, with "high" read on the
            same uncertainty measure (CSI off still computes it; it only does not act on it).
    Returns:
        The fraction by which CSI on is slower at high uncertainty than the same policy is there without CSI
        (0.4 = 40 % slower; negative = faster), or NaN if either ratio is missing or ``ratio_off`` is not > 0.
    """
    if not (math.isfinite(ratio_on) and math.isfinite(ratio_off)) or ratio_off <= 0.0:
        return math.nan
    return 1.0 - ratio_on / ratio_off


def summary_ratio(summary: dict | None) -> float:
    """``speed_ratio_high_low`` of an arm summary read back from JSON (NaN where it is missing or null)."""
    r = (summary or {}).get("speed_ratio_high_low")
    return math.nan if r is None else float(r)


def summarise(trials: list[TrialResult], threshold: float = 0.0, quantile: float = 0.8) -> ArmSummary:
    """Statistics of one arm.

    Args:
        trials: the arm's trials.
        threshold: fixed high-uncertainty xi_hat threshold (> 0), or 0 to use ``quantile``.
        quantile: quantile of the pooled robot-tick xi_hat used as threshold when ``threshold`` is 0.
    """
    n = len(trials)
    k = sum(bool(t.success) for t in trials)
    kinds = Counter(e["kind"] for t in trials for e in t.safety_events)
    need = [t for t in trials if t.transition_needed]
    ok = sum(bool(t.transition_ok) for t in need)
    xh, v, sf = robot_tick_arrays(trials)
    thr, rule = high_uncertainty_threshold(xh, threshold, quantile)
    high = xh > thr if math.isfinite(thr) else np.zeros(xh.shape, dtype=bool)
    ratio = median_ratio(v, high)
    return ArmSummary(
        trials=n,
        successes=k,
        success_rate=k / n if n else math.nan,
        success_ci95=wilson_interval(k, n),
        failure_taxonomy=dict(Counter(t.failure or "unknown" for t in trials if not t.success)),
        safety_events_per_trial=sum(kinds.values()) / n if n else math.nan,
        safety_event_kinds=dict(kinds),
        divergences=sum(t.diverged for t in trials),
        takeovers_per_trial=sum(t.takeovers for t in trials) / n if n else math.nan,
        help_requests_per_trial=sum(t.help_requests for t in trials) / n if n else math.nan,
        transitions_needed=len(need),
        transitions_ok=ok,
        transition_rate=ok / len(need) if need else math.nan,
        transition_ci95=wilson_interval(ok, len(need)),
        median_duration_s=float(np.median([t.duration_s for t in trials])) if n else math.nan,
        high_uncertainty={"rule": rule, "threshold": thr, "high_ticks": int(high.sum()), "robot_ticks": int(xh.size)},
        speed_ratio_high_low=ratio,
        slowdown=1.0 - ratio if math.isfinite(ratio) else math.nan,
        median_speed_factor=float(np.median(sf)) if sf.size else math.nan,
        median_xi_hat=float(np.median(xh)) if xh.size else math.nan,
    )

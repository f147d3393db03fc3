"""Check conformal help requests on fresh rollouts, and how their false-alarm rate depends on the number of
calibration successes (``teleskill diagnose help-requests`` / ``teleskill diagnose calibration-size``).

A calibration's stated rate (alpha) holds on average over calibration draws; what one calibration delivers is
measured here on rollouts it never saw. Help requests are scored offline from the scores the rollouts logged per
decision (:func:`teleskill.evaluation.uncertainty_quality.operating_point`), so the rollouts can be run with help
requests off and one set of them scores any number of calibrations.
"""

from __future__ import annotations

import math

import numpy as np

from teleskill.evaluation.results import TrialResult

#: the issue-16 targets a check reports against: false alarms within alpha + this, median lead at least this [s]
FALSE_ALARM_SLACK = 0.03
MIN_LEAD_S = 0.5


def check_help_requests(trials: list[TrialResult], calibration: dict, measures: list[str] | None = None) -> list[dict]:
    """Each calibrated measure's single threshold and band, scored on ``trials`` (fresh rollouts).

    Args:
        trials: rollouts with per-decision scores (``TrialResult.decisions``), none of them calibration rollouts.
        calibration: a ``calibration.json`` (``conformal.<measure>`` entries).
        measures: the measures to check (None: every calibrated one that the rollouts logged).

    Returns:
        Per measure and operating point (``threshold``, ``band``): the calibration facts (``alpha``,
        ``n_calibration_episodes``, ``false_alarm_90pct``), the operating point, and whether the false-alarm rate is
        within alpha + :data:`FALSE_ALARM_SLACK` and the median lead at least :data:`MIN_LEAD_S`.

    Raises:
        ValueError: no conformal entry to check, or a named measure without one.
    """
    from teleskill.evaluation.uncertainty_quality import operating_point

    entries = (calibration or {}).get("conformal", {})
    if not entries:
        raise ValueError("the calibration has no conformal entries: run teleskill calibrate --alpha first")
    logged = {k for t in trials for d in t.decisions for k in d}
    names = measures or [m for m in entries if m in logged]
    missing = [m for m in names if m not in entries]
    if missing:
        raise ValueError(f"no conformal entry for {missing}; calibrated: {sorted(entries)}")
    rows = []
    for m in names:
        e = entries[m]
        window = float(e.get("score_window_s", 0.0))
        for key in ("threshold", "band"):
            if not e.get(key):
                continue
            op = operating_point(trials, m, e[key], window)
            alpha = float(e.get("alpha", math.nan))
            rows.append({"measure": m, "operating_point": key, "alpha": alpha,
                         "n_calibration_episodes": e.get("n_calibration_episodes"),
                         "false_alarm_90pct": e.get("false_alarm_90pct"), **op,
                         "false_alarms_met": bool(op["false_alarm_rate"] <= alpha + FALSE_ALARM_SLACK),
                         "lead_met": bool(op["median_lead_s"] >= MIN_LEAD_S)})
    return rows


def format_help_check(rows: list[dict]) -> str:
    """A markdown table of :func:`check_help_requests`."""
    def pct(x: float | None) -> str:
        return "–" if x is None or x != x else f"{100 * x:.1f} %"

    lines = ["| measure | operating point | calibration successes (bound, p 0.9) | detected before onset | "
             "false alarms on fresh successes [Wilson 95 %] | median lead [s] | targets (false alarms, lead) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lo, hi = r["false_alarm_ci95"]
        lead = r["median_lead_s"]
        lines.append(f"| {r['measure']} | {r['operating_point']} | {r['n_calibration_episodes']} "
                     f"({pct(r['false_alarm_90pct'])}) | {r['detected']}/{r['failures_with_onset']} | "
                     f"{r['false_alarms']}/{r['successes']} = {pct(r['false_alarm_rate'])} [{pct(lo)}, {pct(hi)}] | "
                     f"{'–' if lead != lead else f'{lead:.2f}'} | "
                     f"{'met' if r['false_alarms_met'] else 'missed'}, {'met' if r['lead_met'] else 'missed'} |")
    return "\n".join(lines)


def calibration_size_curve(cal_trials: list[TrialResult], fresh_trials: list[TrialResult], measure: str,
                           alpha: float = 0.05, window_s: float = 0.0, band_bin_s: float = 1.0,
                           sizes: tuple[int, ...] = (45, 70, 100, 150, 200), draws: int = 60, seed: int = 0,
                           confidence: float = 0.0) -> dict:
    """The false-alarm rate and lead a calibration of n successes delivers on fresh rollouts, against n.

    For each n, ``draws`` random subsets of n of the calibration successes (without replacement) are calibrated
    (:func:`teleskill.inference.calibrate.conformal_thresholds`) and scored on ``fresh_trials``. The subsets come
    from one finite pool, so near the pool's size they overlap and their spread understates the spread of
    independent calibrations.

    Returns:
        ``{"measure", "alpha", "confidence", "pool_successes", "fresh_successes", "sizes", "threshold": {...},
        "band": {...}}``; per operating point, per size: the mean and the 10th / 90th percentiles of the delivered
        false-alarm rate and of the median lead [s].

    Raises:
        ValueError: no size fits the calibration pool, or ``draws`` < 1.
    """
    from teleskill.evaluation.uncertainty_quality import operating_point
    from teleskill.inference.calibrate import conformal_thresholds

    pool = [t for t in cal_trials if t.success and t.decisions]
    sizes = tuple(int(n) for n in sizes if int(n) <= len(pool))
    if not sizes or draws < 1:
        raise ValueError(f"need draws >= 1 and a size <= the {len(pool)} calibration successes (got {draws})")
    rng = np.random.default_rng(seed)
    out: dict = {"measure": measure, "alpha": alpha, "confidence": confidence, "pool_successes": len(pool),
                 "fresh_successes": sum(bool(t.success) for t in fresh_trials), "sizes": list(sizes)}
    for key in ("threshold", "band"):
        out[key] = {"false_alarm_mean": [], "false_alarm_q10": [], "false_alarm_q90": [], "lead_mean_s": [],
                    "lead_q10_s": [], "lead_q90_s": []}
    for n in sizes:
        fa: dict[str, list[float]] = {"threshold": [], "band": []}
        lead: dict[str, list[float]] = {"threshold": [], "band": []}
        for _ in range(draws):
            sub = [pool[i] for i in rng.choice(len(pool), n, replace=False)]
            e = conformal_thresholds(sub, measure, alpha, window_s, band_bin_s, confidence)
            for key in ("threshold", "band"):
                if e.get(key) is None:
                    continue
                op = operating_point(fresh_trials, measure, e[key], window_s)
                fa[key].append(op["false_alarm_rate"])
                lead[key].append(op["median_lead_s"])
        for key in ("threshold", "band"):
            f, ld = np.asarray(fa[key], float), np.asarray(lead[key], float)
            ld = ld[np.isfinite(ld)]
            o = out[key]
            o["false_alarm_mean"].append(float(np.mean(f)) if f.size else math.nan)
            o["false_alarm_q10"].append(float(np.quantile(f, 0.1)) if f.size else math.nan)
            o["false_alarm_q90"].append(float(np.quantile(f, 0.9)) if f.size else math.nan)
            o["lead_mean_s"].append(float(np.mean(ld)) if ld.size else math.nan)
            o["lead_q10_s"].append(float(np.quantile(ld, 0.1)) if ld.size else math.nan)
            o["lead_q90_s"].append(float(np.quantile(ld, 0.9)) if ld.size else math.nan)
    return out

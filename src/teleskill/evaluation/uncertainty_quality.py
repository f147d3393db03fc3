"""How well ``xi_hat`` predicts trouble: per-tick labels from trial traces and their AUROC.

Only robot-controlled ticks with a finite ``xi_hat`` are scored. A tick at simulation time ``t`` is
labelled positive for

* ``failure``: a safety event, or the end of an episode that ended in a failure other than the time
  cap, falls in ``(t, t + horizon_s]``;
* ``takeover``: the supervisor takes over in ``(t, t + horizon_s]`` (its hazard prediction as a label).

In-distribution vs disturbed: every robot tick of static trials is a negative, every robot tick of
dynamic trials (target moved during the episode) a positive.
"""

from __future__ import annotations

import math

import numpy as np

from teleskill.evaluation.results import TrialResult
from teleskill.evaluation.stats import auroc


def _robot_ticks(trial: TrialResult) -> tuple[np.ndarray, np.ndarray]:
    """``(times [s], xi_hat)`` of the trial's scored ticks."""
    n = min(len(trial.tick_time), len(trial.xi_hat), len(trial.actor))
    t = np.asarray(trial.tick_time[:n], dtype=float)
    x = np.asarray(trial.xi_hat[:n], dtype=float)
    keep = np.array([a == "robot" for a in trial.actor[:n]], dtype=bool) & np.isfinite(x)
    return t[keep], x[keep]


def trouble_times(trial: TrialResult, kind: str) -> list[float]:
    """Times [s] of the trial's ``failure`` (safety events, failed end) or ``takeover`` moments."""
    if kind == "takeover":
        return [float(e["time"]) for e in trial.events if e.get("kind") == "takeover"]
    if kind != "failure":
        raise ValueError(f"unknown label kind {kind!r}; use 'failure' or 'takeover'")
    out = [float(e["time"]) for e in trial.safety_events if math.isfinite(float(e.get("time", math.nan)))]
    if not trial.success and trial.failure not in (None, "timeout") and trial.tick_time:
        out.append(float(trial.tick_time[-1]))
    return out


def tick_labels(trial: TrialResult, kind: str = "failure", horizon_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(xi_hat, label)`` per scored tick of one trial, each (N,)."""
    t, x = _robot_ticks(trial)
    lab = np.zeros(t.shape, dtype=bool)
    for te in trouble_times(trial, kind):
        lab |= (te > t) & (te <= t + horizon_s)
    return x, lab


def predictive_auroc(trials: list[TrialResult], kind: str = "failure", horizon_s: float = 1.0) -> dict:
    """AUROC of xi_hat for "``kind`` within the next ``horizon_s``" over the pooled ticks of ``trials``.

    Returns:
        ``{"auroc", "positives", "negatives", "label", "horizon_s"}`` (``auroc`` NaN with one class only).
    """
    xs, ys = [], []
    for tr in trials:
        x, y = tick_labels(tr, kind, horizon_s)
        xs.append(x)
        ys.append(y)
    x = np.concatenate(xs) if xs else np.zeros(0)
    y = np.concatenate(ys) if ys else np.zeros(0, dtype=bool)
    return {"auroc": auroc(x, y) if x.size else math.nan, "positives": int(y.sum()), "negatives": int((~y).sum()),
            "label": f"{kind} within the next {horizon_s:g} s", "horizon_s": horizon_s}


def shift_auroc(static: list[TrialResult], dynamic: list[TrialResult]) -> dict:
    """AUROC of xi_hat for telling robot ticks of dynamic (disturbed) trials from static ones."""
    xs = [_robot_ticks(t)[1] for t in static]
    xd = [_robot_ticks(t)[1] for t in dynamic]
    a = np.concatenate(xs) if xs else np.zeros(0)
    b = np.concatenate(xd) if xd else np.zeros(0)
    scores = np.concatenate([a, b])
    labels = np.concatenate([np.zeros(a.size, dtype=bool), np.ones(b.size, dtype=bool)])
    return {"auroc": auroc(scores, labels) if scores.size else math.nan, "positives": int(b.size),
            "negatives": int(a.size), "label": "dynamic (disturbed) vs static tick"}


# -- every measure, per skill decision (issue 16) ------------------------------------------------------


def decision_scores(trial: TrialResult, measure: str, window_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``(times [s], scores)`` of a trial's skill decisions under ``measure`` (running mean over ``window_s``
    when > 0; see :func:`teleskill.inference.measures.running_score`)."""
    from teleskill.inference.measures import decision_series

    return decision_series(trial.decisions, measure, window_s)


def decision_labels(trial: TrialResult, measure: str, kind: str, horizon_s: float,
                    window_s: float = 0.0, lead_s: float = 0.0) -> tuple[np.ndarray, np.ndarray] | None:
    """Scores and labels of a trial's decisions for "``kind`` within ``horizon_s``", or None when the trial
    does not take part.

    ``failure``: positive when the trial's onset (:func:`teleskill.evaluation.onsets.trial_onset`) falls in
    ``(t + lead_s, t + lead_s + horizon_s]``; decisions later than ``lead_s`` before the onset are left out (with
    ``lead_s`` > 0 a measure scores only by what it sees that far ahead: foresight, not a failure as it happens);
    ``timeout_no_event`` trials (no onset) are left out. ``takeover``: positive when a takeover falls in
    ``(t, t + horizon_s]`` (``lead_s`` must be 0); only trials with a supervisor's takeover or without failure take
    part (all of them: a trial without a takeover is all negatives).
    """
    from teleskill.evaluation.onsets import takeover_times, trial_onset

    t, s = decision_scores(trial, measure, window_s)
    if kind == "failure":
        on = trial_onset(trial)
        if on.label == "timeout_no_event":
            return None
        if on.time_s is None:
            return s, np.zeros(s.shape, dtype=bool)
        keep = t < on.time_s - lead_s
        return s[keep], (on.time_s <= t[keep] + lead_s + horizon_s)
    if kind == "takeover":
        if lead_s:
            raise ValueError("lead_s applies to failure labels only")
        lab = np.zeros(t.shape, dtype=bool)
        for te in takeover_times(trial):
            lab |= (te > t) & (te <= t + horizon_s)
        return s, lab
    raise ValueError(f"unknown label kind {kind!r}; use 'failure' or 'takeover'")


def measure_auroc(trials: list[TrialResult], measure: str, kind: str, horizon_s: float, n_boot: int = 1000,
                  seed: int = 0, lead_s: float = 0.0) -> dict:
    """Pooled per-decision AUROC of ``measure`` for "``kind`` within ``horizon_s``" (failure: starting ``lead_s``
    ahead, :func:`decision_labels`) with a 95 % episode-bootstrap interval: ``{"auroc", "ci95", "positives",
    "negatives", "episodes"}``."""
    from teleskill.evaluation.roc import bootstrap_auroc

    groups = [g for g in (decision_labels(tr, measure, kind, horizon_s, lead_s=lead_s) for tr in trials)
              if g is not None and g[0].size]
    a, lo, hi = bootstrap_auroc(groups, n_boot, seed)
    pos = int(sum(g[1].sum() for g in groups))
    neg = int(sum((~g[1]).sum() for g in groups))
    return {"auroc": a, "ci95": (lo, hi), "positives": pos, "negatives": neg, "episodes": len(groups)}


def eventual_failure_auroc(trials: list[TrialResult], measure: str, first_s: float = 3.0, n_boot: int = 1000,
                           seed: int = 0) -> dict:
    """AUROC of the mean ``measure`` over an episode's decisions in its first ``first_s`` seconds for "the
    episode fails" (every non-success), with a bootstrap interval over episodes."""
    from teleskill.evaluation.roc import bootstrap_auroc

    groups = []
    for tr in trials:
        t, s = decision_scores(tr, measure)
        early = s[(t <= first_s) & np.isfinite(s)]
        if early.size:
            groups.append((np.array([early.mean()]), np.array([not tr.success])))
    a, lo, hi = bootstrap_auroc(groups, n_boot, seed)
    pos = int(sum(bool(g[1][0]) for g in groups))
    return {"auroc": a, "ci95": (lo, hi), "positives": pos, "negatives": len(groups) - pos, "episodes": len(groups)}


def first_alarm(trial: TrialResult, measure: str, threshold: float | dict, window_s: float) -> float | None:
    """Time [s] of the first decision whose running score exceeds ``threshold`` (a number, or a time-varying
    band of :func:`teleskill.inference.conformal_band.fit_band`), or None."""
    from teleskill.inference.conformal_band import band_threshold

    t, r = decision_scores(trial, measure, window_s)
    thr = band_threshold(threshold, t) if isinstance(threshold, dict) else threshold
    above = np.flatnonzero(r > thr)
    return float(t[above[0]]) if above.size else None


def operating_point(trials: list[TrialResult], measure: str, threshold: float | dict, window_s: float) -> dict:
    """Help requests at a threshold (a number or a time-varying band) on the running score, per episode.

    * detection rate: failed trials with an onset whose first alarm came at or before the onset;
    * false-alarm rate: successful trials with any alarm (Wilson 95 % interval);
    * lead time: onset - first alarm of the detected trials [s] (median);
    * ``timeout_no_event`` trials with an alarm are counted separately.
    """
    from teleskill.evaluation.onsets import trial_onset
    from teleskill.evaluation.stats import wilson_interval

    det = n_fail = fa = n_succ = nt_alarm = nt = 0
    leads: list[float] = []
    for tr in trials:
        on = trial_onset(tr)
        alarm = first_alarm(tr, measure, threshold, window_s)
        if on.label == "success":
            n_succ += 1
            fa += alarm is not None
        elif on.label == "timeout_no_event":
            nt += 1
            nt_alarm += alarm is not None
        else:
            n_fail += 1
            if alarm is not None and on.time_s is not None and alarm <= on.time_s:
                det += 1
                leads.append(on.time_s - alarm)
    return {
        "threshold": threshold if not isinstance(threshold, dict) else "band", "window_s": window_s,
        "detected": det, "failures_with_onset": n_fail, "detection_rate": det / n_fail if n_fail else math.nan,
        "detection_ci95": wilson_interval(det, n_fail),
        "false_alarms": fa, "successes": n_succ, "false_alarm_rate": fa / n_succ if n_succ else math.nan,
        "false_alarm_ci95": wilson_interval(fa, n_succ),
        "median_lead_s": float(np.median(leads)) if leads else math.nan,
        "timeouts_no_event": nt, "timeouts_no_event_alarmed": nt_alarm,
    }


def lead_key(horizon_s: float, lead_s: float) -> str:
    """The results key of "failure within ``horizon_s`` starting ``lead_s`` ahead" (``failure_1s_after_0.5s``)."""
    return f"failure_{horizon_s:g}s_after_{lead_s:g}s"


def measure_rows(trials: list[TrialResult], horizons_s: tuple[float, ...] = (1.0, 3.0), early_s: float = 3.0,
                 n_boot: int = 1000, seed: int = 0, lead_s: float = 0.0) -> list[dict]:
    """Per logged measure (the paper's first): AUROC for failure within each horizon, for failure within the first
    horizon starting ``lead_s`` ahead (``failure_1s_after_0.5s``; only when ``lead_s`` > 0) and for eventual
    failure from the first ``early_s`` seconds, with bootstrap intervals."""
    from teleskill.inference.measures import MEASURES

    seen = {k for t in trials for d in t.decisions for k, v in d.items() if isinstance(v, float) and math.isfinite(v)}
    rows = []
    for m in (m for m in MEASURES if m in seen):
        row: dict = {"measure": m}
        for h in horizons_s:
            row[f"failure_{h:g}s"] = measure_auroc(trials, m, "failure", h, n_boot, seed)
        if lead_s > 0 and horizons_s:
            row[lead_key(horizons_s[0], lead_s)] = measure_auroc(trials, m, "failure", horizons_s[0], n_boot, seed,
                                                                lead_s)
        row[f"eventual_first_{early_s:g}s"] = eventual_failure_auroc(trials, m, early_s, n_boot, seed)
        rows.append(row)
    return rows

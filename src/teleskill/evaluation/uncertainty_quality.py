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

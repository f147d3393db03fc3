"""Failure onsets, per-measure AUROC with bootstrap intervals and the conformal operating point, on
hand-built trials with known answers."""

import math

import numpy as np
import pytest

from teleskill.evaluation.onsets import onset_table, trial_onset
from teleskill.evaluation.results import EvalResult, TrialResult
from teleskill.evaluation.roc import auroc, bootstrap_auroc, roc_curve
from teleskill.evaluation.uncertainty_quality import (
    decision_labels,
    eventual_failure_auroc,
    measure_auroc,
    operating_point,
)
from teleskill.inference.calibrate import conformal_entry


def trial(seed, success, scores, failure=None, onsets=None, safety=(), takeovers=(), dt=0.5):
    n = len(scores)
    decisions = [{"time": dt * i, "xi_hat": 0.0, "score": s, "m": s, "flat": 1.0} for i, s in enumerate(scores)]
    return TrialResult(
        index=seed, seed=seed, task="pick_place", start_mode="downward", required_mode="downward",
        transition_needed=False, transition_ok=None, success=success, failure=failure, diverged=bool(safety),
        safety_events=[{"kind": k, "time": t, "detail": ""} for k, t in safety], duration_s=n * dt, steps=n,
        robot_steps=n, correction_steps=0, takeovers=len(takeovers), handbacks=0, help_requests=0,
        mode_sequence=["downward"], events=[{"kind": "takeover", "time": t, "reason": "hazard"} for t in takeovers],
        tick_time=[dt * (i + 1) for i in range(n)], xi=[0.0] * n, xi_hat=[0.0] * n, speed_factor=[1.0] * n,
        tcp_speed=[0.0] * (n - 1), actor=["robot"] * n, onsets=dict(onsets or {}), decisions=decisions,
    )


def test_onset_labels_first_event_and_timeouts():
    drop = trial(1, False, [0] * 8, "fruit_dropped", {"grasp_missed": 1.2, "fruit_dropped": 2.5})
    assert (trial_onset(drop).label, trial_onset(drop).time_s, trial_onset(drop).cause) == ("failure", 1.2, "grasp_missed")
    coll = trial(2, False, [0] * 8, "timeout", {"grasp_missed": 3.0}, safety=[("object_collision", 2.0)])
    assert (trial_onset(coll).label, trial_onset(coll).time_s, trial_onset(coll).cause) == (
        "timeout_with_event", 2.0, "object_collision")
    quiet = trial(3, False, [0] * 8, "timeout")
    assert trial_onset(quiet).label == "timeout_no_event" and trial_onset(quiet).time_s is None
    ok = trial(4, True, [0] * 8, onsets={"grasp_missed": 1.0}, takeovers=(0.7,))
    on = trial_onset(ok)
    assert (on.label, on.time_s, on.takeover_s, on.takeover_reason) == ("success", None, 0.7, "hazard")
    table = onset_table([drop, coll, quiet, ok])
    assert table["labels"] == {"failure": 1, "timeout_with_event": 1, "timeout_no_event": 1, "success": 1}
    assert table["causes"] == {"grasp_missed": 1, "object_collision": 1}
    # the JSON round trip keeps onsets and decisions (NaN -> null -> NaN)
    drop.decisions[0]["m"] = math.nan
    back = EvalResult.from_dict({"trials": [drop.__dict__], "summary": _summary(), "config": {}, "software": {},
                                 "wall_s": 0.0, "trials_per_minute": 0.0})
    assert back.trials[0].onsets == drop.onsets and math.isnan(back.trials[0].decisions[0]["m"])


def _summary():
    from dataclasses import asdict

    from teleskill.evaluation.summary import summarise

    return asdict(summarise([trial(0, True, [0.0, 0.0])]))


def test_auroc_roc_and_bootstrap():
    s = np.array([0.1, 0.2, 0.3, 0.4, 0.4])
    y = np.array([0, 0, 1, 1, 0], dtype=bool)
    assert auroc(s, y) == pytest.approx((1 + 1 + 0 + 1 + 1 + 0.5) / 6)  # 0.3 loses to the negative 0.4
    fpr, tpr = roc_curve(s, y)
    assert fpr[0] == tpr[0] == 0.0 and fpr[-1] == tpr[-1] == 1.0
    assert np.trapezoid(tpr, fpr) == pytest.approx(auroc(s, y))
    groups = [(np.array([1.0, 2.0]), np.array([False, True])), (np.array([0.5, 3.0]), np.array([False, True]))] * 5
    a, lo, hi = bootstrap_auroc(groups, n_boot=200)
    assert a == lo == hi == 1.0
    assert math.isnan(auroc(s, np.zeros(5, dtype=bool)))


def test_failure_labels_skip_after_onset_and_operating_point():
    # the score rises 1 s before the onset at 3.0 s in failures; successes stay low
    fails = [trial(10 + i, False, [0, 0, 0, 0, 5, 5, 5, 5], "fruit_dropped", {"fruit_dropped": 3.0}) for i in range(4)]
    succ = [trial(20 + i, True, [0, 0, 0, 0, 1, 0, 0, 0]) for i in range(4)]
    s, y = decision_labels(fails[0], "m", "failure", 1.0)
    assert s.size == 6 and y.tolist() == [False, False, False, False, True, True]  # t = 2.0, 2.5 precede 3.0
    r = measure_auroc(fails + succ, "m", "failure", 1.0, n_boot=50)
    assert r["auroc"] == 1.0 and r["positives"] == 8
    assert measure_auroc(fails + succ, "flat", "failure", 1.0, n_boot=0)["auroc"] == 0.5  # constant: chance
    op = operating_point(fails + succ, "m", threshold=2.0, window_s=0.0)
    assert (op["detected"], op["failures_with_onset"], op["false_alarms"], op["successes"]) == (4, 4, 0, 4)
    assert op["median_lead_s"] == pytest.approx(1.0)
    ev = eventual_failure_auroc(fails + succ, "m", first_s=1.5, n_boot=0)
    assert ev["episodes"] == 8 and ev["auroc"] == 0.5  # the first 1.5 s look alike
    assert eventual_failure_auroc(fails + succ, "m", first_s=2.0, n_boot=0)["auroc"] == 1.0
    take = trial(30, True, [0, 0, 3, 0], takeovers=(1.2,))
    s, y = decision_labels(take, "m", "takeover", 1.0)
    assert y.tolist() == [False, True, True, False]


def test_a_lead_scores_only_what_a_measure_sees_that_far_ahead():
    # "late" rises 0.5 s before the onset at 3.0 s (as the failure happens), "early" 1.5 s before it
    def fail(i):
        return trial(10 + i, False, [0, 0, 0, 2, 2, 5, 5, 5], "grasp_missed", {"grasp_missed": 3.0})
    trials = [fail(i) for i in range(4)] + [trial(20 + i, True, [0, 0, 0, 0, 1, 0, 0, 0]) for i in range(4)]
    for tr in trials:
        for d in tr.decisions:
            d["late"], d["early"] = (d["m"], 0.0) if d["time"] >= 2.5 else (0.0, d["m"])
    s, y = decision_labels(trials[0], "m", "failure", 1.0, lead_s=0.5)
    assert s.size == 5 and y.tolist() == [False, False, False, True, True]  # onset in (t + 0.5, t + 1.5]; t >= 2.5 out
    assert measure_auroc(trials, "late", "failure", 1.0, n_boot=0)["auroc"] == 0.75  # it sees the failure happen
    assert measure_auroc(trials, "late", "failure", 1.0, n_boot=0, lead_s=0.5)["auroc"] == 0.5  # but not ahead
    assert measure_auroc(trials, "early", "failure", 1.0, n_boot=0, lead_s=0.5)["auroc"] == 1.0
    with pytest.raises(ValueError, match="failure labels only"):
        decision_labels(trials[0], "m", "takeover", 1.0, lead_s=0.5)


def test_conformal_entry_from_successes_only():
    succ = [trial(40 + i, True, list(np.linspace(0, 1 + 0.1 * i, 6))) for i in range(20)]
    fail = [trial(60, False, [9.0] * 6, "timeout")]
    e = conformal_entry(succ + fail, "m", alpha=0.05, window_s=0.0)
    assert e["n_calibration_episodes"] == 20 and 60 not in e["seeds"]
    assert e["threshold"] == pytest.approx(1 + 0.1 * 19)  # ceil(21 * 0.95) = 20th of 20 maxima
    assert e["values"][-1] == pytest.approx(2.9) and e["probs"][-1] == 1.0


def test_the_xi_hat_floor_defaults_agree():
    from teleskill.evaluation.uncertainty_experiment import UncertaintyExperimentConfig
    from teleskill.inference.calibrate import DEFAULT_FLOOR_QUANTILE

    succ = [trial(40 + i, True, list(np.linspace(0, 1 + 0.1 * i, 6))) for i in range(20)]
    assert DEFAULT_FLOOR_QUANTILE == 0.9
    assert UncertaintyExperimentConfig().floor_quantile == DEFAULT_FLOOR_QUANTILE
    assert conformal_entry(succ, "m", alpha=0.05, window_s=0.0)["floor_quantile"] == DEFAULT_FLOOR_QUANTILE

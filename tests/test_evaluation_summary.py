"""Arm summary and uncertainty-quality labels on hand-built trials with known answers."""

import math

import numpy as np
import pytest

from teleskill.evaluation.results import TrialResult
from teleskill.evaluation.summary import net_slowdown, summarise
from teleskill.evaluation.uncertainty_quality import predictive_auroc, shift_auroc, tick_labels


def trial(index, success, xi_hat, speed, failure=None, safety=(), events=(), needed=False, ok=None, dt=0.1):
    n = len(xi_hat)
    return TrialResult(
        index=index, seed=100 + index, task="pick_place", start_mode="forward", required_mode="downward",
        transition_needed=needed, transition_ok=ok, success=success, failure=failure, diverged=bool(safety),
        safety_events=[{"kind": k, "time": t, "detail": ""} for k, t in safety], duration_s=n * dt, steps=n,
        robot_steps=n, correction_steps=0, takeovers=sum(e[0] == "takeover" for e in events), handbacks=0,
        help_requests=0, mode_sequence=["forward"], events=[{"kind": k, "time": t, "reason": ""} for k, t in events],
        tick_time=[dt * (i + 1) for i in range(n)], xi=list(xi_hat), xi_hat=list(xi_hat),
        speed_factor=[1 / (1 + x) for x in xi_hat], tcp_speed=list(speed[: n - 1]), actor=["robot"] * n,
    )


def test_counts_wilson_taxonomy_transitions():
    ts = [trial(0, True, [0.1] * 5, [0.1] * 5), trial(1, False, [0.1] * 5, [0.1] * 5, failure="timeout"),
          trial(2, False, [0.1] * 5, [0.1] * 5, failure="estop: self_collision", safety=[("self_collision", 0.3)],
                needed=True, ok=False),
          trial(3, True, [0.1] * 5, [0.1] * 5, needed=True, ok=True)]
    s = summarise(ts)
    assert (s.trials, s.successes, s.success_rate) == (4, 2, 0.5)
    assert s.success_ci95 == pytest.approx((0.15004, 0.84996), abs=1e-4)
    assert s.failure_taxonomy == {"timeout": 1, "estop: self_collision": 1}
    assert s.divergences == 1 and s.safety_events_per_trial == 0.25 and s.safety_event_kinds == {"self_collision": 1}
    assert (s.transitions_needed, s.transitions_ok, s.transition_rate) == (2, 1, 0.5)


def test_slowdown_at_high_uncertainty_quantile_and_fixed_threshold():
    # 10 ticks: the two most uncertain ones move at half speed -> slow-down 50 %
    xi = [0.0, 0.1, 0.2, 0.1, 0.0, 0.9, 0.8, 0.1, 0.0, 0.1, 0.0]
    v = [0.2, 0.2, 0.2, 0.2, 0.2, 0.1, 0.1, 0.2, 0.2, 0.2]
    s = summarise([trial(0, True, xi, v)])
    assert s.high_uncertainty["high_ticks"] == 2 and "80%" in s.high_uncertainty["rule"]
    assert s.speed_ratio_high_low == pytest.approx(0.5) and s.slowdown == pytest.approx(0.5)
    fixed = summarise([trial(0, True, xi, v)], threshold=0.85)
    assert fixed.high_uncertainty["high_ticks"] == 1 and fixed.slowdown == pytest.approx(0.5)
    flat = summarise([trial(0, True, [0.0] * 11, [0.2] * 10)])
    assert math.isnan(flat.slowdown)  # no tick above the quantile: undefined, not zero


def test_net_slowdown_takes_the_task_phase_out():
    # the uncertain ticks are a fast phase (transport at 0.4 m/s against 0.2 m/s elsewhere): without CSI they are
    # twice as fast; CSI slows them to 0.3 m/s, so the raw figure is negative although CSI slowed them by 25 %
    xi = [0.0, 0.1, 0.2, 0.1, 0.0, 0.9, 0.8, 0.1, 0.0, 0.1, 0.0]
    off = summarise([trial(0, True, xi, [0.2] * 5 + [0.4, 0.4] + [0.2] * 3)])
    on = summarise([trial(0, True, xi, [0.2] * 5 + [0.3, 0.3] + [0.2] * 3)])
    assert off.slowdown == pytest.approx(-1.0) and on.slowdown == pytest.approx(-0.5)
    assert net_slowdown(on.speed_ratio_high_low, off.speed_ratio_high_low) == pytest.approx(0.25)
    assert net_slowdown(0.6, 1.0) == pytest.approx(0.4) and net_slowdown(1.2, 1.0) == pytest.approx(-0.2)
    for bad in ((math.nan, 1.0), (0.5, math.nan), (0.5, 0.0)):
        assert math.isnan(net_slowdown(*bad))


def test_failure_labels_within_one_second():
    xi = [0.1] * 30  # ticks at 0.1 .. 3.0 s
    t = trial(0, False, xi, [0.1] * 30, failure="estop: joint_limit", safety=[("joint_limit", 2.0)])
    _, lab = tick_labels(t, "failure", 1.0)
    times = np.array(t.tick_time)
    expect = ((2.0 > times) & (2.0 <= times + 1.0)) | ((3.0 > times) & (3.0 <= times + 1.0))
    assert np.array_equal(lab, expect) and lab.sum() == 20
    timeout = trial(1, False, xi, [0.1] * 30, failure="timeout")
    assert not tick_labels(timeout, "failure", 1.0)[1].any()


def test_auroc_separates_when_xi_hat_rises_before_trouble():
    xi = [0.1] * 20 + [0.8] * 10
    t = trial(0, False, xi, [0.1] * 30, events=[("takeover", 3.05)])
    r = predictive_auroc([t], "takeover", 1.0)
    assert r["auroc"] == pytest.approx(1.0) and r["positives"] == 10
    static = [trial(0, True, [0.1, 0.2, 0.3], [0.1] * 3)]
    dynamic = [trial(1, True, [0.2, 0.4, 0.5], [0.1] * 3)]
    r = shift_auroc(static, dynamic)
    assert r["auroc"] == pytest.approx(7.5 / 9) and (r["positives"], r["negatives"]) == (3, 3)

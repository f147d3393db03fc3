"""The time-varying conformal band on the running score: its guarantee on fresh successes, what it catches
that a single threshold cannot, and its edges (sparse tail, errors)."""

import numpy as np
import pytest

from teleskill.inference.calibrate import conformal_threshold
from teleskill.inference.conformal_band import band_threshold, fit_band

DT = 1.0 / 3.0  # one skill decision every H = 10 ticks at 30 Hz


def success(rng, n=30):
    """Loud for the first second (the prior settling), quiet afterwards, with episode-to-episode spread."""
    t = np.arange(n) * DT
    s = np.where(t < 1.0, 10.0, 1.0) * (1.0 + 0.1 * rng.standard_normal(n)) + 0.2 * rng.standard_normal()
    return t, s


def test_band_follows_the_phase_and_catches_a_quiet_phase_rise():
    rng = np.random.default_rng(0)
    cal = [success(rng) for _ in range(60)]
    band = fit_band(cal, alpha=0.05, bin_s=1.0)
    scalar = conformal_threshold([s.max() for _, s in cal], 0.05)
    assert band_threshold(band, 0.5) > 8.0 and band_threshold(band, 5.0) < 3.0 < scalar
    t, s = success(rng)
    s[t >= 5.0] = 5.0  # a failure building up at 5 s: half the loud start, five times the quiet phase
    first = t[np.flatnonzero(s > band_threshold(band, t))[0]]
    assert first == pytest.approx(5.0) and not (s > scalar).any()


def test_false_alarms_on_fresh_successes_stay_near_alpha():
    rng = np.random.default_rng(1)
    cal = [success(rng) for _ in range(100)]
    band = fit_band(cal, alpha=0.1, bin_s=1.0, shift_bins=0)
    fresh = [success(rng) for _ in range(2000)]
    rate = np.mean([(s > band_threshold(band, t)).any() for t, s in fresh])
    assert 0.03 < rate < 0.14  # alpha 0.1, up to the slack of fitting mean and scale on the same episodes
    tolerant = fit_band(cal, alpha=0.1, bin_s=1.0)  # the default tolerates a bin of timing: its thresholds only rise
    assert tolerant["shift_bins"] == 1 and np.all(np.array(tolerant["threshold"]) >= np.array(band["threshold"]))
    assert np.mean([(s > band_threshold(tolerant, t)).any() for t, s in fresh]) <= rate


def test_the_default_band_tolerates_a_phase_one_bin_late():
    rng = np.random.default_rng(4)
    cal = [success(rng) for _ in range(60)]
    plain, tolerant = fit_band(cal, alpha=0.05, shift_bins=0), fit_band(cal, alpha=0.05)
    t, s = success(rng)
    s = np.where(t < 2.0, 10.0, 1.0)  # the loud first second lasts one bin longer than in any calibration success
    assert (s > band_threshold(plain, t)).any() and not (s > band_threshold(tolerant, t)).any()
    late = np.where(t >= 5.0, 5.0, s)  # and a real rise in the quiet phase still crosses it
    assert t[np.flatnonzero(late > band_threshold(tolerant, t))[0]] == pytest.approx(5.0)


def test_sparse_tail_is_pooled_and_held_after_the_end():
    rng = np.random.default_rng(2)
    cal = [success(rng, n=30) for _ in range(25)] + [success(rng, n=60) for _ in range(3)]  # 10 s and 20 s long
    band = fit_band(cal, alpha=0.05, bin_s=1.0, min_episodes=10)
    assert len(band["threshold"]) == 10 and band["episodes_per_bin"][-1] == 28  # 10 s .. 20 s went into the last bin
    assert band_threshold(band, 100.0) == band["threshold"][-1]
    assert np.allclose(band_threshold(band, np.array([0.0, 0.99, 1.0])), [band["threshold"][0]] * 2 + [band["threshold"][1]])


def test_refuses_what_it_cannot_calibrate():
    rng = np.random.default_rng(3)
    with pytest.raises(ValueError, match="alpha = 0.01 needs"):
        fit_band([success(rng) for _ in range(20)], alpha=0.01)
    with pytest.raises(ValueError, match="bin_s"):
        fit_band([success(rng)], alpha=0.5, bin_s=0.0)
    with pytest.raises(ValueError, match="finite"):
        fit_band([(np.arange(3.0), np.full(3, np.nan))], alpha=0.5)


def test_the_training_conditional_rank_keeps_false_alarms_below_alpha_for_most_calibrations():
    from teleskill.inference.conformal_band import conformal_rank, false_alarm_bound

    n, alpha = 250, 0.05
    marginal, conditional = conformal_rank(n, alpha), conformal_rank(n, alpha, confidence=0.9)
    assert marginal == 239 and marginal < conditional <= n
    rng = np.random.default_rng(0)
    draws = rng.random((4000, n))  # continuous exchangeable scores; a fresh episode's score is U(0, 1)
    srt = np.sort(draws, axis=1)
    far_marginal = 1.0 - srt[:, marginal - 1]  # the delivered false-alarm rate of each calibration draw
    far_conditional = 1.0 - srt[:, conditional - 1]
    assert far_marginal.mean() == pytest.approx(alpha, abs=0.005)  # marginal: alpha on average ...
    assert 0.3 < (far_marginal > alpha).mean() < 0.6  # ... and above it for many a draw
    assert (far_conditional <= alpha).mean() >= 0.89  # conditional: below alpha for 90 % of draws
    assert (far_conditional <= alpha).mean() < 0.95  # and the smallest rank that does so
    assert false_alarm_bound(n, marginal) == pytest.approx(np.quantile(far_marginal, 0.9), abs=0.004)
    with pytest.raises(ValueError, match="at least 45"):
        conformal_rank(44, alpha, confidence=0.9)
    assert conformal_rank(45, alpha, confidence=0.9) == 45
    with pytest.raises(ValueError, match="confidence"):
        conformal_rank(100, alpha, confidence=1.0)

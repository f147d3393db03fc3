"""Checking a conformal calibration on fresh rollouts (``teleskill diagnose help-requests``) and how what it delivers
depends on the number of calibration successes (``teleskill diagnose calibration-size``)."""

import json
from dataclasses import asdict

import numpy as np
import pytest
from typer.testing import CliRunner

from teleskill.cli import app
from teleskill.evaluation.help_check import calibration_size_curve, check_help_requests, format_help_check
from teleskill.evaluation.results import EvalResult, TrialResult, write_json
from teleskill.evaluation.summary import summarise
from teleskill.inference.calibrate import CALIBRATION_FILE, conformal_entry, write_conformal
from teleskill.skills.checkpoint import save_checkpoint
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN


def trial(seed: int, success: bool, peak: float, rng: np.random.Generator, n: int = 12) -> TrialResult:
    """A 6 s trial with one decision per 0.5 s; the score is noise, plus ``peak`` from 4 s on; a failure drops the
    fruit at 5 s."""
    dec = [{"time": 0.5 * j, "xi_hat": 0.0, "score": 0.0,
            "tcp_spread": float(rng.uniform(0, 1)) + (peak if 0.5 * j >= 4.0 else 0.0)} for j in range(n)]
    return TrialResult(
        index=seed, seed=seed, task="pick_place", start_mode="downward", required_mode="downward",
        transition_needed=False, transition_ok=None, success=success, failure=None if success else "fruit_dropped",
        diverged=False, safety_events=[], duration_s=6.0, steps=n, robot_steps=n, correction_steps=0, takeovers=0,
        handbacks=0, help_requests=0, mode_sequence=["downward"], events=[], tick_time=[0.5 * (j + 1) for j in range(n)],
        xi=[0.0] * n, xi_hat=[0.0] * n, speed_factor=[1.0] * n, tcp_speed=[0.0] * (n - 1), actor=["robot"] * n,
        onsets={} if success else {"fruit_dropped": 5.0}, decisions=dec)


def pool(first_seed: int, successes: int, failures: int, seed: int) -> list[TrialResult]:
    rng = np.random.default_rng(seed)
    return ([trial(first_seed + i, True, 0.0, rng) for i in range(successes)]
            + [trial(first_seed + successes + i, False, 5.0, rng) for i in range(failures)])


def test_a_check_on_fresh_rollouts_scores_both_operating_points_against_the_targets():
    cal = pool(0, 100, 10, seed=0)
    entry = conformal_entry(cal, "tcp_spread", 0.05, 0.0)
    fresh = pool(1000, 400, 40, seed=1)
    rows = check_help_requests(fresh, {"conformal": {"tcp_spread": entry}})
    assert [r["operating_point"] for r in rows] == ["threshold", "band"]
    thr = rows[0]
    # the successes' maxima are the max of 12 U(0, 1): a fresh one exceeds the 96th-ranked of 100 with p ~ 5 %
    assert thr["successes"] == 400 and 0.01 <= thr["false_alarm_rate"] <= 0.10
    assert thr["detected"] == 40 and thr["median_lead_s"] == pytest.approx(1.0)  # the score jumps at 4 s, drop at 5 s
    assert thr["n_calibration_episodes"] == 100 and thr["false_alarm_90pct"] == entry["false_alarm_90pct"]
    assert thr["lead_met"] and thr["false_alarms_met"] == (thr["false_alarm_rate"] <= 0.08)
    table = format_help_check(rows)
    assert "| tcp_spread | threshold | 100 (" in table and f"{thr['false_alarms']}/400" in table
    with pytest.raises(ValueError, match="no conformal entries"):
        check_help_requests(fresh, {"eps": 1.0})
    with pytest.raises(ValueError, match="no conformal entry for"):
        check_help_requests(fresh, {"conformal": {"tcp_spread": entry}}, ["grip_knn"])


def test_few_calibration_successes_deliver_a_rate_that_varies_more_from_draw_to_draw():
    cal = pool(0, 300, 0, seed=2)
    fresh = pool(5000, 600, 20, seed=3)
    curve = calibration_size_curve(cal, fresh, "tcp_spread", sizes=(40, 150, 400), draws=40, seed=0)
    assert curve["sizes"] == [40, 150]  # 400 exceeds the 300 calibration successes
    fa = curve["threshold"]
    spread = [hi - lo for lo, hi in zip(fa["false_alarm_q10"], fa["false_alarm_q90"], strict=True)]
    assert spread[0] > spread[1] > 0  # fewer successes, a wider range of delivered rates
    assert all(0.0 <= m <= 0.12 for m in fa["false_alarm_mean"])
    assert len(curve["band"]["lead_mean_s"]) == 2 and curve["fresh_successes"] == 600
    with pytest.raises(ValueError, match="calibration successes"):
        calibration_size_curve(cal[:20], fresh, "tcp_spread", sizes=(40,))


def _write(path, trials):
    return write_json(path, asdict(EvalResult(config={}, software={}, trials=trials, summary=summarise(trials),
                                              wall_s=1.0, trials_per_minute=1.0)))


def test_the_diagnose_verbs_check_a_checkpoint_and_refuse_overlapping_seeds(tmp_path):
    cal, fresh = pool(0, 60, 5, seed=0), pool(1000, 80, 8, seed=1)
    ckpt = save_checkpoint(tmp_path / "ckpt", HSN(HSNConfig(horizon=4, nz=6, image_size=(16, 16), feature_dim=8,
                                                            prior_hidden=16, prior_layers=1, decoder_hidden=16,
                                                            decoder_layers=1, encoder_rnn_hidden=8)).eval())
    write_conformal(ckpt, {"tcp_spread": conformal_entry(cal, "tcp_spread", 0.05, 0.0)})
    cal_file, fresh_file = _write(tmp_path / "cal.json", cal), _write(tmp_path / "fresh.json", fresh)
    out = CliRunner().invoke(app, ["diagnose", "help-requests", "--policy", str(ckpt), "--rollouts", str(fresh_file),
                                   "--out", str(tmp_path / "check")])
    assert out.exit_code == 0, out.output
    last = json.loads(out.output.strip().splitlines()[-1])
    assert last["tcp_spread/threshold"]["detected"] == 8 and "88 fresh rollouts, 80 successes" in out.output
    assert (tmp_path / "check" / "help_check.md").read_text().startswith("| measure |")
    (ckpt / CALIBRATION_FILE).unlink()
    out = CliRunner().invoke(app, ["diagnose", "help-requests", "--policy", str(ckpt), "--rollouts", str(fresh_file)])
    assert out.exit_code == 1 and "run teleskill calibrate --alpha first" in out.output
    args = ["diagnose", "calibration-size", "--calibration", str(cal_file), "--measure", "tcp_spread", "--sizes",
            "45,60", "--draws", "5", "--out", str(tmp_path / "size")]
    out = CliRunner().invoke(app, [*args, "--fresh", str(fresh_file)])
    assert out.exit_code == 0, out.output
    assert (tmp_path / "size" / "calibration_size.png").exists()
    assert json.loads(out.output.strip().splitlines()[-1])["sizes"] == [45, 60]
    out = CliRunner().invoke(app, [*args, "--fresh", str(cal_file)])
    assert out.exit_code == 1 and "seeds are in both" in out.output

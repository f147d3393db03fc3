"""``teleskill experiment uncertainty`` end to end on a tiny checkpoint: every arm runs, every measure is
logged per decision in the trial traces, the report is written, and a second run resumes."""

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from teleskill.cli import app
from teleskill.evaluation.results import EvalResult, read_json
from teleskill.inference.measures import MEASURES
from teleskill.skills.checkpoint import save_checkpoint
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN

TINY = HSNConfig(horizon=4, nz=6, image_size=(32, 32), feature_dim=8, prior_hidden=32, prior_layers=2,
                 decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16)


def test_tiny_uncertainty_experiment_and_resume(tmp_path):
    torch.manual_seed(1)
    model = HSN(TINY)
    std = np.ones(9)
    std[:3] = 0.05
    model.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), std)
    ckpt = save_checkpoint(tmp_path / "ckpt", model.eval())
    out = tmp_path / "exp"
    args = ["experiment", "uncertainty", "--out", str(out), "--set", f"policy={ckpt}", "--set", "workers=1",
            "--set", 'eval_set=["max_duration_s=0.5", "record_size=[32, 32]", "inference.k=8", "progress=false"]',
            "--set", "calibration.trials=1", "--set", "report.trials=1", "--set", "delay.trials=1",
            "--set", "delay.delays_s=[0.3]", "--set", "n_boot=10"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output.strip().splitlines()[-1])
    assert summary["winner"] == "det_std"  # no success, no onset: the paper's measure stays
    arms = sorted(p.name for p in (out / "arms").iterdir())
    assert arms == ["cal_dynamic", "cal_static", "delay_0.3s_csi_off", "delay_0.3s_csi_on", "rep_det_std_dynamic",
                    "rep_det_std_eps_dynamic", "rep_det_std_eps_static", "rep_det_std_static", "rep_off_dynamic",
                    "rep_off_static"]
    trial = EvalResult.from_dict(read_json(out / "arms" / "rep_det_std_static" / "results.json")).trials[0]
    assert trial.decisions and set(MEASURES) <= set(trial.decisions[0]) and "time" in trial.decisions[0]
    assert (out / "report.md").read_text().startswith("# Uncertainty measures")
    # the winner's CSI-on arms and the delay's CSI-on arms carry CSI's slow-down net of their CSI-off arm; the
    # paper-eps arm has no like-for-like reference (CSI off logs the winner's xi_hat)
    rows = {r["arm"]: r for r in json.loads((out / "results.json").read_text())["csi"]}
    assert {"slowdown_net_of_off"} <= set(rows["csi_on_det_std_static"])
    assert rows["csi_on_det_std_eps_static"]["slowdown_net_of_off"] is None
    assert rows["csi_off_static"]["slowdown_net_of_off"] is None
    assert "net of CSI off" in (out / "report.md").read_text()
    off = EvalResult.from_dict(read_json(out / "arms" / "rep_off_static" / "results.json")).trials
    assert rows["csi_off_static"]["trials_with_safety_event"] == sum(1 for t in off if t.safety_events)
    assert "trials with a safety event" in (out / "report.md").read_text()
    ms = json.loads((out / "results.json").read_text())["measures"]
    assert ms and all("failure_1s_after_0.5s" in r for r in ms)  # foresight: the default lead_s = 0.5
    assert "failure_1s_after_0.5s" in (out / "report.md").read_text()
    assert (out / "roc_failure_lead.png").exists() and "roc_failure_lead.png" in (out / "report.md").read_text()
    assert (out / "policy" / "model.safetensors").exists() and not (tmp_path / "ckpt" / "calibration.json").exists()
    stamp = (out / "arms" / "cal_static" / "results.json").stat().st_mtime
    assert CliRunner().invoke(app, args).exit_code == 0
    assert (out / "arms" / "cal_static" / "results.json").stat().st_mtime == stamp  # reused, not re-run


def test_the_csi_table_counts_trials_with_a_safety_event_beside_the_events():
    from teleskill.evaluation.uncertainty_report import _events

    assert _events({"trials_with_safety_event": 2, "safety_event_kinds": {"object_collision": 141, "over_speed": 1}}) \
        == "2 (object_collision x 141, over_speed x 1)"
    assert _events({"trials_with_safety_event": 0, "safety_event_kinds": {}}) == "0"
    assert _events({}) == "–"  # a results.json written before the column


def test_the_report_says_how_many_successes_set_the_thresholds_and_the_rate_they_hold():
    from teleskill.evaluation.uncertainty_report import _calibration_size

    res = {"selection": {"winner": "grip_knn"},
           "calibration": {"episodes": {"grip_knn": 50}, "false_alarm_90pct": {"grip_knn": 0.2}},
           "calibration_deployed": {"episodes": {"grip_knn": 71}, "false_alarm_90pct": {"grip_knn": 0.0732}}}
    line = _calibration_size(res, {"confidence": 0.0})[0]
    assert "from 71 successful calibration rollouts (marginal" in line and "below 7.3 %" in line  # the deployed ones
    del res["calibration_deployed"]
    assert "from 50" in _calibration_size(res, {"confidence": 0.9})[0] and "confidence 0.9" in \
        _calibration_size(res, {"confidence": 0.9})[0]
    assert _calibration_size({"selection": {"winner": "rnd"}, "calibration": {"episodes": {}}}, {}) == []


def test_the_csi_table_nets_the_slow_down_at_xi_hat_above_half_of_csi_off():
    from teleskill.evaluation.results import TrialResult
    from teleskill.evaluation.uncertainty_experiment import UncertaintyExperiment

    def trial(seed, xi_hat, speed):
        n = len(xi_hat)
        return TrialResult(
            index=seed, seed=seed, task="pick_place", start_mode="downward", required_mode="downward",
            transition_needed=False, transition_ok=None, success=True, failure=None, diverged=False, safety_events=[],
            duration_s=n / 30, steps=n, robot_steps=n, correction_steps=0, takeovers=0, handbacks=0, help_requests=0,
            mode_sequence=["downward"], events=[], tick_time=[(i + 1) / 30 for i in range(n)], xi=list(xi_hat),
            xi_hat=list(xi_hat), speed_factor=[1 / (1 + x) for x in xi_hat], tcp_speed=list(speed[: n - 1]),
            actor=["robot"] * n, decisions=[{"time": 0.0, "xi_hat": float(xi_hat[0])}])

    # most ticks at xi_hat = 0 or 1 (a grasp that missed): the top-20 % rule has no "high" ticks, xi_hat > 0.5 has;
    # there the arm moves at 0.1 m/s with CSI and at 0.2 m/s without it, 0.2 m/s elsewhere in both: net 50 %
    xi = [0.0] * 8 + [1.0] * 3
    arms = {"on": [trial(1, xi, [0.2] * 8 + [0.1] * 2)], "off": [trial(1, xi, [0.2] * 10)]}
    rows = {r["arm"]: r for r in UncertaintyExperiment.csi_table(None, arms, {"on": "off"})}
    assert rows["on"]["slowdown_net_of_off_xi_hat_above_0.5"] == pytest.approx(0.5)
    assert rows["off"]["slowdown_net_of_off_xi_hat_above_0.5"] is None

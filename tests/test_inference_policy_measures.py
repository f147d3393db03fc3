"""Every measure per skill decision in the policy, the conformal calibration and RND beside a checkpoint."""

import json
import math

import numpy as np
import pytest
import torch

from teleskill.errors import CheckpointError
from teleskill.inference import ConservativeSkillPolicy, InferenceConfig
from teleskill.inference.calibrate import CALIBRATION_FILE, write_conformal
from teleskill.inference.measures import MEASURES
from teleskill.inference.novelty import RNDConfig, fit_rnd, save_rnd
from teleskill.skills.checkpoint import save_checkpoint
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN

H = 4
TINY = HSNConfig(horizon=H, nz=6, image_size=(16, 16), feature_dim=8, prior_hidden=32, prior_layers=2,
                 decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16)


def make_model():
    torch.manual_seed(0)
    model = HSN(TINY)
    std = np.ones(9)
    std[:3] = 0.05
    model.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), std)
    return model.eval()


def obs(seed=0):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 255, size=(24, 32, 3), dtype=np.uint8), rng.normal(0, 0.5, size=16)


def test_every_measure_logged_and_the_chosen_one_drives_xi():
    image, state = obs()
    for measure in ("det_std", "tcp_spread", "mixture_mi", "grip_spread"):
        policy = ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, measure=measure, score_window_s=1.0))
        steps = [policy.act(image, state) for _ in range(2 * H)]
        first, second = steps[0], steps[H]
        assert set(first.measures) == set(MEASURES) and math.isnan(first.measures["rnd"])
        assert first.xi == first.measures[measure] and second.xi == second.measures[measure]
        assert first.measures["chunk_shift"] == 0.0 < second.measures["chunk_shift"]  # no previous chunk at first
        assert all(first.measures[m] > 0 for m in ("det_std", "mean_spread", "mixture_mi", "tcp_spread",
                                                   "rot_spread", "grip_spread"))
        assert steps[1].measures == first.measures  # the skill's decision, carried over its ticks
        assert second.score == pytest.approx(np.mean([first.xi, second.xi]))  # both inside the 1 s window
        assert "measures" in first.timing_ms
    policy = ConservativeSkillPolicy(make_model(), InferenceConfig(k=16))  # the default window, 0 s: its own score
    steps = [policy.act(image, state) for _ in range(2 * H)]
    assert steps[H].score == steps[H].xi != steps[0].xi


def test_rnd_measure_needs_its_model_and_is_refused_for_other_weights(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", make_model())
    with pytest.raises(CheckpointError, match="teleskill novelty"):
        ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=8, measure="rnd"))
    rnd, facts = fit_rnd(torch.randn(64, 8), torch.randn(64, 16), RNDConfig(steps=20, hidden=16, embed_dim=4))
    meta = json.loads((ckpt / "config.json").read_text())
    save_rnd(ckpt, rnd, RNDConfig(steps=20, hidden=16, embed_dim=4), facts, meta["sha256"])
    policy = ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=8, measure="rnd"))
    step = policy.act(*obs())
    assert step.xi == step.measures["rnd"] > 0.0
    save_rnd(ckpt, rnd, RNDConfig(steps=20, hidden=16, embed_dim=4), facts, "0" * 64)
    with pytest.raises(CheckpointError, match="other policy weights"):
        ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=8))


def test_conformal_calibration_sets_xi_hat_map_and_help_threshold(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", make_model())
    probe = ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, measure="tcp_spread"))
    xi = probe.act(*obs()).xi
    entry = {"measure": "tcp_spread", "alpha": 0.05, "threshold": xi / 2, "n_calibration_episodes": 20,
             "score_window_s": 1.0, "floor_quantile": 0.5, "values": [0.0, xi / 2, xi * 2], "probs": [0.0, 0.5, 1.0]}
    write_conformal(ckpt, {"tcp_spread": entry})
    policy = ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=16, measure="tcp_spread"))
    steps = [policy.act(*obs()) for _ in range(3)]
    assert steps[0].xi == pytest.approx(xi)
    # F(xi) = 0.5 + 0.5 * (xi - xi/2) / (2 xi - xi/2) = 2/3; xi_hat = (2/3 - 0.5) / 0.5 = 1/3
    assert steps[0].xi_hat == pytest.approx(1.0 / 3.0)
    assert not steps[0].help_requested and steps[2].help_requested  # running score above the threshold
    # det_std has no conformal entry and the file no eps for it: refused with a clear message
    with pytest.raises(CheckpointError, match="calibrates measure"):
        ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=16, measure="det_std"))
    data = json.loads((ckpt / CALIBRATION_FILE).read_text())
    data["conformal"]["tcp_spread"]["values"] = [1.0, 0.5, 2.0]
    (ckpt / CALIBRATION_FILE).write_text(json.dumps(data))
    with pytest.raises(CheckpointError, match="corrupt"):
        ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=16, measure="tcp_spread"))


def test_help_requests_follow_the_conformal_band(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", make_model())
    xi = ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, measure="tcp_spread")).act(*obs()).xi
    band = {"bin_s": 1.0, "times_s": [0.0, 1.0], "threshold": [10 * xi, xi / 2], "alpha": 0.05}
    entry = {"measure": "tcp_spread", "alpha": 0.05, "threshold": 10 * xi, "band": band, "n_calibration_episodes": 20,
             "score_window_s": 1.0, "floor_quantile": 0.5, "values": [0.0, xi / 2, xi * 2], "probs": [0.0, 0.5, 1.0]}
    write_conformal(ckpt, {"tcp_spread": entry})
    hz = 10.0  # one decision every H = 4 ticks: 0.4 s
    for help_band, first in ((True, 1.1), (False, None)):  # the monitor latches on its second tick above
        policy = ConservativeSkillPolicy.from_checkpoint(
            ckpt, cfg=InferenceConfig(k=16, measure="tcp_spread", help_band=help_band), control_hz=hz)
        flags = [policy.act(*obs()).help_requested for _ in range(20)]
        when = flags.index(True) / hz if any(flags) else None
        assert when == first  # the band: quiet for its loud first second, then the low threshold; off: 10 xi only
    data = json.loads((ckpt / CALIBRATION_FILE).read_text())
    data["conformal"]["tcp_spread"]["band"]["threshold"] = [float("nan"), 1.0]
    (ckpt / CALIBRATION_FILE).write_text(json.dumps(data))
    with pytest.raises(CheckpointError, match="invalid band"):
        ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=16, measure="tcp_spread"))


def _rollouts_file(path):
    """A results.json of 20 successes and 5 failures whose tcp_spread rises 1 s before a drop."""
    from dataclasses import asdict

    from teleskill.evaluation.results import EvalResult, TrialResult, write_json
    from teleskill.evaluation.summary import summarise

    rng = np.random.default_rng(0)
    trials = []
    for i in range(25):
        fail = i >= 20
        n = 12
        dec = []
        for j in range(n):
            d = {"time": 0.5 * j, "xi_hat": 0.0, "score": 0.0, **{m: float(rng.uniform(0, 1)) for m in MEASURES}}
            if fail and j >= 8:
                d["tcp_spread"] = 5.0
            dec.append(d)
        trials.append(TrialResult(
            index=i, seed=500 + i, task="pick_place", start_mode="downward", required_mode="downward",
            transition_needed=False, transition_ok=None, success=not fail, failure="fruit_dropped" if fail else None,
            diverged=False, safety_events=[], duration_s=6.0, steps=n, robot_steps=n, correction_steps=0, takeovers=0,
            handbacks=0, help_requests=0, mode_sequence=["downward"], events=[], tick_time=[0.5 * (j + 1) for j in range(n)],
            xi=[0.0] * n, xi_hat=[0.0] * n, speed_factor=[1.0] * n, tcp_speed=[0.0] * (n - 1), actor=["robot"] * n,
            onsets={"fruit_dropped": 5.0} if fail else {}, decisions=dec))
    res = EvalResult(config={}, software={}, trials=trials, summary=summarise(trials), wall_s=1.0, trials_per_minute=1.0)
    return write_json(path, asdict(res))


def test_calibrate_alpha_from_rollouts_selects_and_auto_uses_it(tmp_path):
    from typer.testing import CliRunner

    from teleskill.cli import app

    ckpt = save_checkpoint(tmp_path / "ckpt", make_model())
    assert ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=8)).cfg.measure == "det_std"
    rollouts = _rollouts_file(tmp_path / "results.json")
    out = CliRunner().invoke(app, ["calibrate", "--policy", str(ckpt), "--alpha", "0.05", "--rollouts", str(rollouts),
                                   "--measures", "det_std,tcp_spread,mixture_mi"])
    assert out.exit_code == 0, out.output
    data = json.loads((ckpt / CALIBRATION_FILE).read_text())
    assert sorted(data["conformal"]) == ["det_std", "mixture_mi", "tcp_spread"]
    e = data["conformal"]["tcp_spread"]
    assert e["alpha"] == 0.05 and e["n_calibration_episodes"] == 20 and e["measure"] == "tcp_spread"
    assert e["confidence"] == 0.0 and e["false_alarm_90pct"] == pytest.approx(1 - 0.1 ** (1 / 20))  # rank 20 of 20
    assert "below 10.9 % with probability 0.9" in out.output
    assert "warning: only 20 successful calibration rollouts" in out.output  # too few for a stable rate
    assert data["selected_measure"] == "tcp_spread" and data["selection"]["auroc"]["tcp_spread"] == 1.0
    auto = ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=8))
    assert auto.cfg.measure == "tcp_spread" and auto.conformal["threshold"] == e["threshold"]
    paper = ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=8), overrides=["measure=det_std"])
    assert paper.cfg.measure == "det_std" and paper.conformal["measure"] == "det_std"  # one --set away
    assert e["band"] and len(e["band"]["threshold"]) == 6 and e["band"]["episodes_per_bin"][0] == 20  # 12 decisions, 0.5 s

    # re-calibrate the thresholds only, on rollouts whose scores are twice as high: the maps stay
    doubled = json.loads(rollouts.read_text())
    for t in doubled["trials"]:
        for d in t["decisions"]:
            d["tcp_spread"] *= 2.0
    (tmp_path / "doubled.json").write_text(json.dumps(doubled))
    out = CliRunner().invoke(app, ["calibrate", "--policy", str(ckpt), "--alpha", "0.05", "--rollouts",
                                   str(tmp_path / "doubled.json"), "--thresholds-only", "--measures", "tcp_spread"])
    assert out.exit_code == 0, out.output
    after = json.loads((ckpt / CALIBRATION_FILE).read_text())["conformal"]
    assert after["tcp_spread"]["threshold"] == pytest.approx(2 * e["threshold"])
    assert after["tcp_spread"]["values"] == e["values"] and after["mixture_mi"] == data["conformal"]["mixture_mi"]
    assert "doubled.json" in after["tcp_spread"]["threshold_source"] and after["tcp_spread"]["map_seeds"] == e["seeds"]
    out = CliRunner().invoke(app, ["calibrate", "--policy", str(ckpt), "--alpha", "0.05", "--rollouts",
                                   str(rollouts), "--thresholds-only", "--measures", "logdet_std"])
    assert out.exit_code == 1 and "without --thresholds-only first" in out.output
    out = CliRunner().invoke(app, ["calibrate", "--policy", str(ckpt), "--alpha", "0.05", "--rollouts",
                                   str(rollouts), "--measures", "tcp_spread", "--confidence", "0.9"])
    assert out.exit_code == 1 and "needs at least 45 successful calibration episodes, got 20" in out.output


def test_the_running_score_window_follows_the_calibration(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", make_model())
    xi = ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, measure="tcp_spread")).act(*obs()).xi
    entry = {"measure": "tcp_spread", "alpha": 0.05, "threshold": 10 * xi, "n_calibration_episodes": 20,
             "score_window_s": 0.0, "floor_quantile": 0.5, "values": [0.0, xi / 2, xi * 2], "probs": [0.0, 0.5, 1.0]}
    write_conformal(ckpt, {"tcp_spread": entry})
    policy = ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=16, measure="tcp_spread",
                                                                               score_window_s=1.0))
    assert policy.cfg.score_window_s == 0.0  # calibrated with window 0: the configured 1 s is replaced
    steps = [policy.act(*obs(j)) for j in range(3 * H)]
    decisions = [s for i, s in enumerate(steps) if i % H == 0]
    assert len({d.xi for d in decisions}) == 3  # different observations, different scores
    assert all(d.score == pytest.approx(d.xi) for d in decisions)  # window 0: the score is this decision's own

"""One tiny Algorithm 2 round in the simulator: corrections into the repository, a fine-tuned checkpoint."""

import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from teleskill.autonomy.config import RolloutConfig, RunConfig, SapConfig
from teleskill.autonomy.rollout import HelpRequest, RolloutResult
from teleskill.autonomy.sap import metrics_table, round_metrics, run_sap
from teleskill.data.dataset import SkillDataset
from teleskill.data.repository import Repository
from teleskill.data.synthetic import synthetic_steps
from teleskill.errors import ConfigError
from teleskill.inference.config import InferenceConfig
from teleskill.skills.checkpoint import load_checkpoint, save_checkpoint
from test_autonomy_rollout import tiny_model


def result(success, steps, corr, takeovers, delays=(), safety=0):
    help_ = [HelpRequest(time=1.0, xi_hat=0.9, answered_at=1.0 + d, outcome="takeover") for d in delays]
    return RolloutResult(
        success=success, failure=None, safety_events=[{}] * safety, duration_s=steps / 30, steps=steps,
        robot_steps=steps - corr, correction_steps=corr, paused_steps=0, takeovers=takeovers, handbacks=0,
        help=help_, mode_sequence=["forward"], events=[], xi=[], xi_hat=[], speed_factor=[], tcp_speed=[],
        actor=[], control_period_s=1 / 30, source="correction" if takeovers else "autonomous",
    )


def test_round_metrics_formulae():
    rs = [result(True, 300, 60, 1, delays=(0.2, 0.4)), result(False, 100, 0, 0, safety=2), result(True, 200, 30, 2)]
    m = round_metrics(rs, 3, "ckpt")
    assert m.rollouts == 3 and m.successes == 2 and m.success_rate == pytest.approx(2 / 3)
    assert m.interventions_per_episode == pytest.approx(1.0)
    assert m.human_action_ratio == pytest.approx(90 / 600)
    assert m.correction_s == pytest.approx(3.0)
    assert m.rohe == pytest.approx(2 / 4.0)
    assert m.help_requests == 2 and m.mean_response_delay_s == pytest.approx(0.3)
    assert m.safety_events == 2 and m.correction_episodes == 2
    assert json.loads(m.to_json())["round"] == 3
    assert metrics_table([m]).row_count == 1


def test_sap_config_checks():
    with pytest.raises(ConfigError, match="supervisor"):
        SapConfig(run=RunConfig(operator="none"))
    with pytest.raises(ConfigError, match="finetune_steps"):
        SapConfig(finetune_steps=0)


def demonstrations(root, episodes=2):
    """A repository of ``episodes`` synthetic 40-step pouring demonstrations."""
    repo = Repository(root)
    for seed in range(episodes):
        w = repo.begin_episode("pouring", "teleop", seed=seed)
        for st in synthetic_steps(40, height=32, width=32, seed=seed, t0=1000.0 + 100 * seed):
            w.append(st)
        w.save(success=True)
    return repo


def test_one_tiny_sap_round(tmp_path):
    repo = demonstrations(tmp_path / "repo")
    init = save_checkpoint(tmp_path / "init", tiny_model())
    cfg = SapConfig(
        run=RunConfig(task="pouring", operator="expert", seed=0, display=False,
                      rollout=RolloutConfig(max_duration_s=3.0, record_size=(32, 32)),
                      inference=InferenceConfig(k=4, help_enabled=False, eps=0.002)),
        rounds=1, rollouts=1, correction_weight=3.0, finetune_steps=4,
    )
    cfg = replace(cfg, train=replace(cfg.train, batch_size=8, threads=2))
    metrics = run_sap(cfg, init, repo, tmp_path / "out")
    assert len(metrics) == 1
    m = metrics[0]
    # the rollout was corrected and recorded as a correction episode of round 0
    corr_rows = repo.episodes(source="correction")
    assert m.correction_episodes == 1 and len(corr_rows) == 1 and corr_rows[0].round == 0
    assert m.interventions_per_episode >= 1 and 0 < m.human_action_ratio < 1
    ep = repo.load(corr_rows[0].id)
    n_corr = sum(a == "correction" for a in ep.actor)
    assert n_corr > 0
    # fine-tuning: a new checkpoint, initialised from the old one, weights changed
    new_model, meta = load_checkpoint(m.checkpoint)
    assert meta["extra"]["init"] == str(init) and meta["extra"]["step"] == 4
    old = tiny_model().state_dict()
    changed = [k for k, v in new_model.state_dict().items() if v.dtype.is_floating_point and not torch.equal(v, old[k])]
    assert changed
    # the aggregate: both demonstrations + the correction episode's frames
    assert m.train_items == 2 * 40 + len(ep.actor)
    lines = (tmp_path / "out" / "sap_metrics.jsonl").read_text().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["checkpoint"] == m.checkpoint
    # HG-DAgger: robot frames are no targets, corrections are weighted
    ds = SkillDataset(repo, horizon=4, image_size=(32, 32), sources=["correction"], correction_weight=3.0,
                      exclude_actors=("robot",))
    w = np.array([float(ds[i]["weight"]) for i in range(len(ds))])
    actors = np.array(ep.actor)
    assert np.all(w[actors == "robot"] == 0.0) and np.all(w[actors == "correction"] == 3.0)


def test_a_round_without_corrections_keeps_the_policy(tmp_path):
    repo = Repository(tmp_path / "repo")
    w = repo.begin_episode("pouring", "teleop", seed=0)
    for st in synthetic_steps(40, height=32, width=32, seed=0, t0=1000.0):
        w.append(st)
    w.save(success=True)
    init = save_checkpoint(tmp_path / "init", tiny_model())
    cfg = SapConfig(
        run=RunConfig(task="pouring", operator="expert", seed=0, display=False,
                      rollout=RolloutConfig(max_duration_s=0.1, record_size=(32, 32)),  # over before anyone reacts
                      inference=InferenceConfig(k=4, help_enabled=False, eps=0.002)),
        rounds=2, rollouts=1, finetune_steps=2,
    )
    cfg = replace(cfg, train=replace(cfg.train, batch_size=8, threads=1))
    metrics = run_sap(cfg, init, repo, tmp_path / "out")
    assert [m.correction_episodes for m in metrics] == [0, 0]
    assert all(m.checkpoint == str(init) and m.train_items == 0 for m in metrics)
    assert not (tmp_path / "out" / "round_00").exists()
    again = run_sap(replace(cfg, rounds=1, keep_without_corrections=False), init, repo, tmp_path / "out2")
    assert again[0].checkpoint != str(init) and again[0].train_items > 0


def test_recalibrate_runs_the_next_round_with_the_fine_tuned_checkpoints_eps(tmp_path, monkeypatch):
    import teleskill.inference.calibrate as calibrate

    repo = demonstrations(tmp_path / "repo")
    init = save_checkpoint(tmp_path / "init", tiny_model())
    settings = {"quantile": 0.9, "level": 0.4, "median_max": None, "n_samples": 16, "k": 4, "measure": "det_std"}
    (init / calibrate.CALIBRATION_FILE).write_text(json.dumps({"eps": 5.0, **settings}))
    calls = []

    def fake(ckpt, root, **kw):  # records what it was asked, as calibrate_checkpoint would be
        calls.append((str(ckpt), str(root), kw))
        return SimpleNamespace(eps=123.0), None

    monkeypatch.setattr(calibrate, "calibrate_checkpoint", fake)
    cfg = SapConfig(
        run=RunConfig(task="pouring", operator="expert", seed=0, display=False,
                      rollout=RolloutConfig(max_duration_s=3.0, record_size=(32, 32)),
                      inference=InferenceConfig(k=4, help_enabled=False)),
        rounds=2, rollouts=1, finetune_steps=2, recalibrate=True,
    )
    cfg = replace(cfg, train=replace(cfg.train, batch_size=8, threads=1))
    metrics = run_sap(cfg, init, repo, tmp_path / "out")
    assert metrics[0].correction_episodes == 1  # round 0 was corrected and fine-tuned
    assert metrics[0].eps == 5.0 and metrics[1].eps == 123.0  # round 1 ran with the new checkpoint's eps
    ckpt, root, kw = calls[0]
    assert ckpt == metrics[0].checkpoint and root == str(repo.root)
    assert {k: kw[k] for k in settings} == settings and kw["task"] == "pouring"
    # without it, the initial eps stays and nothing is calibrated
    n = len(calls)
    kept = run_sap(replace(cfg, rounds=2, recalibrate=False), init, Repository(tmp_path / "repo"), tmp_path / "out2")
    assert [m.eps for m in kept] == [5.0, 5.0] and len(calls) == n

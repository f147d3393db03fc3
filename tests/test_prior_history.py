"""``model.prior_history="prev_action"``: the prior also sees the previous tick's action, in training (the
dataset's action at t - 1) and at run time (the policy's last raw action, or the human's on hand-back)."""

import csv
from dataclasses import replace

import numpy as np
import pytest
import torch

from teleskill.data import Repository
from teleskill.data.dataset import SkillDataset
from teleskill.data.synthetic import synthetic_steps
from teleskill.errors import ConfigError
from teleskill.inference.config import InferenceConfig
from teleskill.inference.policy import ConservativeSkillPolicy
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN
from teleskill.spaces import start_action

HIST = HSNConfig(horizon=4, nz=4, image_size=(32, 32), feature_dim=8, prior_hidden=32, prior_layers=2,
                 decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16, prior_history="prev_action",
                 history_noise_std=0.5)


def _model(cfg=HIST):
    torch.manual_seed(0)
    m = HSN(cfg)
    m.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), np.full(9, 0.1))
    return m.eval()


def test_prior_input_has_the_normalised_previous_action():
    m = _model()
    assert m.skill_prior.hidden[0].in_features == 8 + 16 + 9
    assert HSN(replace(HIST, prior_history="none")).skill_prior.hidden[0].in_features == 8 + 16
    s = torch.randn(3, 16)
    a = torch.randn(3, 9)
    x = m.prior_state(s, a)
    assert x.shape == (3, 25)
    torch.testing.assert_close(x[:, :16], m.normalizer.normalize_state(s))
    torch.testing.assert_close(x[:, 16:23], a[:, :7] / 0.1)  # continuous dims standardised
    torch.testing.assert_close(x[:, 16:], m.normalizer.normalize_actions(a))
    # no history given: the episode-start action (open gripper, no motion) for every row
    x0 = m.prior_state(s)
    torch.testing.assert_close(
        x0[:, 16:], m.normalizer.normalize_actions(torch.as_tensor(start_action(), dtype=torch.float32).expand(3, -1)))
    assert start_action()[7] == -1.0 and start_action()[6] == 1.0


def test_history_noise_only_in_training_and_a_bad_history_name_is_refused():
    m = _model(replace(HIST, prior_dropout=0.0))  # no dropout: the noisy history is the only randomness
    s, a = torch.randn(2, 16), torch.randn(2, 9)
    torch.testing.assert_close(m.prior_state(s, a), m.prior_state(s, a))
    feat = torch.randn(2, 8)
    acts, mask, w = torch.randn(2, 4, 9), torch.ones(2, 4), torch.ones(2)
    m.train()
    torch.manual_seed(1)
    t1 = m(s, acts, mask, w, feat=feat, sample=False, prev_action=a)["prior"]
    torch.manual_seed(2)
    t2 = m(s, acts, mask, w, feat=feat, sample=False, prev_action=a)["prior"]
    m.eval()
    assert float(t1.detach()) != float(t2.detach())  # noisy history in training
    e1 = m(s, acts, mask, w, feat=feat, sample=False, prev_action=a)["prior"]
    e2 = m(s, acts, mask, w, feat=feat, sample=False, prev_action=a)["prior"]
    assert float(e1.detach()) == float(e2.detach())
    with pytest.raises(ConfigError, match="prior_history"):
        HSN(replace(HIST, prior_history="velocity"))


def test_dataset_item_carries_the_action_of_the_previous_tick(tmp_path):
    repo = Repository(tmp_path / "repo")
    with repo.begin_episode("pouring", "teleop") as w:
        for st in synthetic_steps(12, cameras=("front",), seed=3):
            w.append(st)
        eid = w.save(True)
    ds = SkillDataset(repo, horizon=4, image_size=(32, 32), camera="front")
    ep = repo.load(eid)
    np.testing.assert_allclose(ds[0]["prev_action"].numpy(), start_action().astype(np.float32))
    for t in (1, 5, 11):
        np.testing.assert_allclose(ds[t]["prev_action"].numpy(), ep.action[t - 1].astype(np.float32))


def _spy_history(m):
    """Record the previous action every prior call of ``m`` sees; returns (that list, the real prior_state)."""
    seen, orig = [], m.prior_state

    def spy(state, prev_action=None, noise_std=0.0):
        seen.append(None if prev_action is None else prev_action.numpy().copy())
        return orig(state, prev_action, noise_std)

    m.prior_state = spy
    return seen, orig


def test_policy_feeds_its_last_executed_action_and_the_humans_on_hand_back():
    m = _model()
    # CSI on with a huge eps: every action is slowed, so the executed action differs from the raw one
    pol = ConservativeSkillPolicy(m, InferenceConfig(k=4, csi=True, eps=1e6, help_enabled=False, history="executed"),
                                  control_hz=30.0)
    pol.reset(0)
    seen, orig = _spy_history(m)
    img = np.zeros((32, 32, 3), np.uint8)
    steps = [pol.act(img, np.zeros(16)) for _ in range(5)]  # plans at tick 0 and tick 4 (H = 4)
    assert len(seen) == 2
    np.testing.assert_allclose(seen[0][0], start_action())
    assert steps[3].speed_factor < 1.0 and not np.allclose(steps[3].action[:3], steps[3].raw_action[:3])
    np.testing.assert_allclose(seen[1][0], steps[3].action, rtol=1e-6, atol=1e-6)  # executed, not raw
    human = np.array([0.05, 0.0, -0.02, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0])
    pol.resume(human)
    pol.act(img, np.zeros(16))
    np.testing.assert_allclose(seen[2][0], human, rtol=1e-6)
    pol.resume(np.full(9, np.nan))  # a non-finite hand-back action is ignored, not fed to the prior
    pol.act(img, np.zeros(16))
    assert np.isfinite(seen[3]).all()
    # the history changes the plan: the same observation with another previous action gives another skill
    feat = torch.randn(1, 8)
    s = torch.zeros(1, 16)
    mu_a, _ = m.prior(feat, orig(s, torch.zeros(1, 9)))
    mu_b, _ = m.prior(feat, orig(s, torch.as_tensor(human, dtype=torch.float32)[None]))
    assert not torch.allclose(mu_a, mu_b)


def test_planned_history_by_default_feeds_the_action_before_the_slow_down():
    m = _model()
    pol = ConservativeSkillPolicy(m, InferenceConfig(k=4, csi=True, eps=1e6, help_enabled=False), control_hz=30.0)
    pol.reset(0)
    seen, _ = _spy_history(m)
    steps = [pol.act(np.zeros((32, 32, 3), np.uint8), np.zeros(16)) for _ in range(5)]
    assert steps[3].speed_factor < 1.0 and not np.allclose(steps[3].action[:3], steps[3].raw_action[:3])
    np.testing.assert_allclose(seen[1][0], steps[3].raw_action, rtol=1e-6, atol=1e-6)  # raw, not the slowed one


def test_history_model_trains_on_cached_features_and_its_loss_falls(tmp_path):
    from teleskill.skills.checkpoint import load_checkpoint
    from teleskill.skills.config import TrainConfig
    from teleskill.skills.synthetic import SyntheticSkillDataset
    from teleskill.skills.train import train

    data = SyntheticSkillDataset(episodes=6, steps=24, horizon=4, image_size=(32, 32), seed=0)
    model = replace(HIST, encoder_frozen=True)
    cfg = TrainConfig(model=model, lr=3e-3, batch_size=16, steps=80, val_every=40, log_every=10, device="cpu",
                      threads=1)
    res = train(cfg, data, tmp_path, progress=False)
    m, _ = load_checkpoint(res.checkpoint)
    assert m.cfg.prior_history == "prev_action" and m.skill_prior.hidden[0].in_features == 8 + 16 + 9
    with open(tmp_path / "metrics.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["split"] == "train"]
    assert float(rows[-1]["recon"]) < float(rows[0]["recon"])  # it learns (the prior chases a moving posterior)


def test_demo_applies_its_per_task_model_changes_and_refuses_unknown_fields():
    from teleskill.config import apply_overrides
    from teleskill.demo import DemoConfig, paper_config

    cfg = DemoConfig()
    pour, pick = cfg.model_for("pouring"), cfg.model_for("pick_place")
    assert pour.prior_history == "prev_action" and pour.encoder_frozen and pour.encoder_pretrain_steps > 0
    assert pick.prior_history == "none" and not pick.encoder_frozen and not pick.encoder_pretrain_steps
    assert pour.prior_heads == 4 and pick.prior_heads == 1
    assert pour.conv_channels == (16, 32, 32, 32) and pick.conv_channels == cfg.train.model.conv_channels
    assert pick.conv_strides == (2, 2, 2, 1) and pour.conv_strides == cfg.train.model.conv_strides
    assert pour.horizon == pick.horizon == cfg.train.model.horizon  # everything else follows train.model
    assert paper_config().model_for("pouring").prior_history == "prev_action"
    assert not paper_config().model_for("pouring").encoder_frozen
    off = apply_overrides(DemoConfig(), ["task_model={}"])
    assert off.model_for("pouring").prior_history == "none"
    with pytest.raises(ConfigError, match="task_model.pouring"):
        apply_overrides(DemoConfig(), ['task_model={pouring={prior_histroy="prev_action"}}'])
    with pytest.raises(ConfigError):
        apply_overrides(DemoConfig(), ['task_model={pouring={prior_history="velocity"}}'])


def test_demo_calibration_level_per_task():
    from teleskill.config import apply_overrides
    from teleskill.demo import DemoConfig

    cfg = apply_overrides(DemoConfig(), ["calibrate_level=0.4", "task_calibrate_level={pouring=0.1}"])
    assert cfg.level_for("pouring") == 0.1 and cfg.level_for("pick_place") == 0.4
    assert DemoConfig().level_for("pick_place") == DemoConfig().calibrate_level > DemoConfig().level_for("pouring")
    for bad in ("task_calibrate_level={pourng=0.1}", "task_calibrate_level={pouring=1.0}"):
        with pytest.raises(ConfigError):
            apply_overrides(DemoConfig(), [bad])


def test_demo_execute_steps_per_task():
    from teleskill.config import apply_overrides
    from teleskill.demo import DemoConfig

    cfg = DemoConfig()
    assert cfg.inference_for("pouring").execute_steps == 5 and cfg.inference_for("pick_place").execute_steps == 0
    cfg = apply_overrides(DemoConfig(), ["execute_steps={pick_place=3}"])
    assert cfg.inference_for("pick_place").execute_steps == 3 and cfg.inference_for("pouring").execute_steps == 0
    for bad in ("execute_steps={pourng=5}", "execute_steps={pouring=-1}", "execute_steps={pouring=11}"):  # H = 10
        with pytest.raises(ConfigError):
            apply_overrides(DemoConfig(), [bad])

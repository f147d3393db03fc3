"""A deep ensemble of skill priors: members trained side by side, MC passes shared out round-robin."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from teleskill.inference import ConservativeSkillPolicy, InferenceConfig
from teleskill.skills import losses
from teleskill.skills.checkpoint import load_checkpoint, save_checkpoint
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN
from teleskill.skills.prior import PriorEnsemble

TINY = HSNConfig(horizon=4, nz=6, image_size=(16, 16), feature_dim=8, prior_hidden=32, prior_layers=2,
                 decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16, prior_heads=3)


def _model(cfg=TINY):
    torch.manual_seed(0)
    m = HSN(cfg)
    m.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), np.ones(9))
    return m.eval()


def test_mc_passes_go_round_robin_to_the_members():
    ens = PriorEnsemble(3, 5, 4, hidden=16, layers=2, dropout=0.3).eval()
    x = torch.randn(7, 2, 5)
    ones = [torch.ones(7, 2, 16) for _ in range(2)]
    mu, log_std = ens(x, ones)
    assert mu.shape == (7, 2, 4) and log_std.shape == (7, 2, 4)
    for k in range(7):
        m_mu, m_ls = ens.members[k % 3](x[k])
        torch.testing.assert_close(mu[k], m_mu)
        torch.testing.assert_close(log_std[k], m_ls)
    assert not torch.allclose(mu[0], mu[1])  # members start apart
    one, _ = ens(x[:1], [m[:1] for m in ones])  # fewer passes than members: the first ones
    torch.testing.assert_close(one[0], mu[0])
    every_mu, _ = ens(x[0])
    assert every_mu.shape == (3, 2, 4)
    with pytest.raises(ValueError):
        PriorEnsemble(1, 5, 4)


def test_each_member_fits_the_posterior_and_the_loss_is_their_mean():
    model = _model()
    state, actions = torch.randn(5, 16), torch.randn(5, 4, 9) * 0.1
    mask, weight, feat = torch.ones(5, 4), torch.ones(5), torch.randn(5, 8)
    terms = model(state, actions, mask, weight, feat=feat, sample=False)
    a = model.normalizer.normalize_actions(actions)
    mu_q, ls_q = model.posterior(a)
    mu_p, ls_p = model.prior(feat, model.prior_state(state))
    assert mu_p.shape == (3, 5, 6)
    expect = losses.kl_gaussians(mu_q, ls_q, mu_p, ls_p).mean(0).mean()
    torch.testing.assert_close(terms["prior"], expect)
    terms["loss"].backward()
    for member in model.skill_prior.members:  # every member is trained
        assert member.out.weight.grad is not None and member.out.weight.grad.abs().sum() > 0


def test_an_ensemble_checkpoint_loads_and_runs_in_the_policy(tmp_path):
    model = _model()
    save_checkpoint(tmp_path / "ck", model)
    loaded, _ = load_checkpoint(tmp_path / "ck")
    assert isinstance(loaded.skill_prior, PriorEnsemble) and loaded.skill_prior.heads == 3
    x = torch.randn(2, 8)
    s = loaded.prior_state(torch.randn(2, 16))
    torch.testing.assert_close(loaded.eval().prior(x, s)[0], model.prior(x, s)[0])
    policy = ConservativeSkillPolicy(loaded, InferenceConfig(k=12))
    image = np.zeros((16, 16, 3), np.uint8)
    step = policy.act(image, np.zeros(16))
    assert not step.fault and np.isfinite(step.action).all()
    # the members' disagreement is part of the spread the measures see: a single prior has less of it
    single = _model(replace(TINY, prior_heads=1))
    assert single.skill_prior.__class__.__name__ == "SkillPrior"


def test_deterministic_z_is_the_members_dropout_free_mean():
    model = _model()
    image, state = np.zeros((16, 16, 3), np.uint8), np.zeros(16)
    feat = model.encode_image(torch.zeros(1, 3, 16, 16, dtype=torch.uint8))
    with torch.no_grad():
        mus, _ = model.prior(feat, model.prior_state(torch.zeros(1, 16)))  # (M, 1, nz), eval: no dropout
    det = ConservativeSkillPolicy(model, InferenceConfig(k=12, eps=0.0, z_source="deterministic")).act(image, state)
    np.testing.assert_allclose(det.z, mus.mean(0)[0].numpy(), atol=1e-5)
    mc = ConservativeSkillPolicy(model, InferenceConfig(k=12, eps=0.0)).act(image, state)
    assert not np.allclose(mc.z, det.z, atol=1e-5)  # the MC-dropout mean is another skill

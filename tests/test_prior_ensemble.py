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


def _mode_state(n_forward: int, n_downward: int) -> torch.Tensor:
    state = torch.randn(n_forward + n_downward, 16)
    state[:, 14:16] = torch.tensor([[1.0, 0.0]] * n_forward + [[0.0, 1.0]] * n_downward)
    return state


def test_a_prior_by_mode_runs_each_state_through_its_own_modes_members_only():
    from teleskill.spaces import STATE_SLICES

    assert STATE_SLICES["mode"] == slice(14, 16)
    model = _model(replace(TINY, prior_heads=4, prior_by_mode=True))
    model.normalizer.set_stats(np.full(16, 0.3), np.full(16, 2.0), np.zeros(9), np.ones(9))  # groups read raw modes
    state, feat = _mode_state(3, 2), torch.randn(5, 8)
    s = model.prior_state(state)
    x = torch.cat([feat, s], dim=-1)
    mu, _ = model.prior(feat, s)
    assert mu.shape == (2, 5, 6)  # two members per mode
    for j in range(2):
        torch.testing.assert_close(mu[j, :3], model.skill_prior.members[j](x)[0][:3])  # forward: members 0, 1
        torch.testing.assert_close(mu[j, 3:], model.skill_prior.members[2 + j](x)[0][3:])  # downward: 2, 3
    masks = model.sample_dropout_masks(6, 5, generator=torch.Generator().manual_seed(1))
    mu_k, _ = model.prior_mc(feat, s, 6, masks=masks)
    xk = x.unsqueeze(0).expand(6, -1, -1)
    for k in range(6):  # pass k: the mode's member k mod 2
        fwd = model.skill_prior.members[k % 2](xk[k], [m[k] for m in masks])[0]
        down = model.skill_prior.members[2 + k % 2](xk[k], [m[k] for m in masks])[0]
        torch.testing.assert_close(mu_k[k], torch.cat([fwd[:3], down[3:]]))


def test_a_prior_by_mode_trains_only_the_members_of_each_samples_mode():
    model = _model(replace(TINY, prior_heads=4, prior_by_mode=True)).train()
    state, actions = _mode_state(4, 0), torch.randn(4, 4, 9) * 0.1  # forward samples only
    terms = model(state, actions, torch.ones(4, 4), torch.ones(4), feat=torch.randn(4, 8))
    terms["loss"].backward()
    grads = [m.out.weight.grad for m in model.skill_prior.members]
    assert all(g is not None and g.abs().sum() > 0 for g in grads[:2])
    assert all(g is None or g.abs().sum() == 0 for g in grads[2:])


def test_a_prior_by_mode_needs_an_even_ensemble():
    from teleskill.errors import ConfigError

    for heads in (1, 3):
        with pytest.raises(ConfigError, match="prior_by_mode"):
            replace(TINY, prior_heads=heads, prior_by_mode=True).check()
    with pytest.raises(ValueError, match="group"):
        PriorEnsemble(4, 5, 4, groups=2)(torch.randn(3, 5))  # a grouped ensemble without groups

"""HSN shapes, bounded heads, MC dropout (batched == sequential with the same masks), normaliser, losses."""

import numpy as np
import pytest
import torch

from teleskill.errors import ConfigError
from teleskill.skills import losses
from teleskill.skills.augment import Augmenter
from teleskill.skills.config import AugmentConfig, HSNConfig
from teleskill.skills.hsn import HSN
from teleskill.skills.normalizer import Normalizer

TINY = HSNConfig(
    horizon=5, nz=4, image_size=(32, 32), feature_dim=16, prior_hidden=32, decoder_hidden=32, encoder_rnn_hidden=32
)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return HSN(TINY).eval()


def test_shapes(model):
    b = 3
    feat = model.encode_image(torch.randint(0, 256, (b, 3, 48, 40), dtype=torch.uint8))
    assert feat.shape == (b, 16)
    mu, ls = model.prior(feat, torch.randn(b, 16))
    assert mu.shape == ls.shape == (b, 4)
    mu_q, ls_q = model.posterior(torch.randn(b, 5, 9))
    assert mu_q.shape == (b, 4)
    a = model.decode(100 * torch.randn(b, 4))
    assert a.shape == (b, 5, 9)
    assert a[..., 7:9].abs().max() <= 1.0
    assert a[..., :7].abs().max() > 1.0  # unbounded dims are not squashed
    terms = model(torch.randn(b, 16), torch.randn(b, 5, 9), torch.ones(b, 5), torch.ones(b), feat=feat)
    assert set(terms) == {"loss", "recon", "kl", "prior", "prior_recon"}
    assert all(torch.isfinite(v) for v in terms.values())


def test_log_std_is_clamped():
    m = HSN(TINY).eval()
    with torch.no_grad():
        m.skill_prior.out.bias.fill_(50.0)
    _, ls = m.prior(torch.zeros(2, 16), torch.zeros(2, 16))
    assert torch.all(ls == TINY.log_std_max)


def test_prior_mc_batched_equals_sequential(model):
    feat, state = torch.randn(2, 16), torch.randn(2, 16)
    g = torch.Generator().manual_seed(3)
    masks = model.sample_dropout_masks(8, 2, generator=g)
    assert [tuple(m.shape) for m in masks] == [(8, 2, 32)] * 3
    assert set(torch.unique(masks[0]).tolist()) <= {0.0, 1.0 / (1 - TINY.prior_dropout)}
    mu, ls = model.prior_mc(feat, state, 8, masks=masks)
    assert mu.shape == (8, 2, 4)
    for j in range(8):
        mj, lj = model.prior_mc(feat, state, 1, masks=[m[j : j + 1] for m in masks])
        assert torch.allclose(mj[0], mu[j], atol=1e-5) and torch.allclose(lj[0], ls[j], atol=1e-5)


def test_prior_mc_has_dropout_in_eval_and_is_reproducible(model):
    feat, state = torch.randn(1, 16), torch.randn(1, 16)
    a, _ = model.prior_mc(feat, state, 16, generator=torch.Generator().manual_seed(1))
    b, _ = model.prior_mc(feat, state, 16, generator=torch.Generator().manual_seed(1))
    assert torch.equal(a, b)
    assert a.std(dim=0).max() > 1e-4  # the passes differ: dropout is on
    m1, _ = model.prior(feat, state)
    m2, _ = model.prior(feat, state)
    assert torch.equal(m1, m2)  # plain prior in eval: deterministic


def test_closed_loop_needs_the_feature():
    m = HSN(HSNConfig(**{**TINY.__dict__, "decoder_closed_loop": True})).eval()
    feat = torch.randn(2, 16)
    assert m.decode(torch.randn(2, 4), feat).shape == (2, 5, 9)
    assert m.posterior(torch.randn(2, 5, 9), feat)[0].shape == (2, 4)
    with pytest.raises(ValueError, match="closed-loop"):
        m.decode(torch.randn(2, 4))


def test_bad_config_is_a_config_error():
    with pytest.raises(ConfigError, match="encoder"):
        HSN(HSNConfig(encoder="vit"))
    with pytest.raises(ConfigError, match="prior_loss"):
        HSN(HSNConfig(prior_loss="mse"))


def test_normalizer_keeps_grip_and_mode_raw_and_round_trips():
    n = Normalizer()
    rng = np.random.default_rng(0)
    s, a = rng.normal(size=(50, 16)), rng.normal(3.0, 2.0, size=(50, 9))
    s[:, 5] = 1.0  # a constant state dim
    n.set_stats(s.mean(0), s.std(0), a.mean(0), a.std(0))
    assert n.action_mean[7] == 0 and n.action_std[8] == 1 and n.state_std[5] == 1
    assert np.allclose(n.denormalize_actions(n.normalize_actions(a)), a, atol=1e-5)
    t = torch.as_tensor(a, dtype=torch.float32)
    assert torch.allclose(n.denormalize_actions(n.normalize_actions(t)), t, atol=1e-5)
    assert abs(float(n.normalize_actions(a)[:, 0].std()) - 1.0) < 1e-3
    with pytest.raises(ValueError):
        n.set_stats(np.zeros(16), np.ones(16), np.full(9, np.nan), np.ones(9))


def test_losses_match_closed_forms():
    mu, ls = torch.tensor([[0.5, -1.0]]), torch.tensor([[0.1, -0.3]])
    assert torch.allclose(losses.kl_gaussians(mu, ls, torch.zeros(1, 2), torch.zeros(1, 2)), losses.kl_standard_normal(mu, ls))
    assert torch.allclose(losses.kl_gaussians(mu, ls, mu, ls), torch.zeros(1), atol=1e-7)
    d = torch.distributions.Normal(mu, ls.exp())
    z = torch.tensor([[0.2, 0.3]])
    assert torch.allclose(losses.gaussian_nll(z, mu, ls), -d.log_prob(z).sum(-1), atol=1e-6)
    pred, tgt = torch.zeros(1, 3, 2), torch.ones(1, 3, 2)
    tgt[0, 2] = 100.0  # a padded step: ignored
    assert torch.allclose(losses.masked_recon(pred, tgt, torch.tensor([[1.0, 1.0, 0.0]])), torch.ones(1))


def test_augment_changes_training_images_only_when_enabled():
    img = torch.rand(4, 3, 32, 32)
    g = torch.Generator().manual_seed(0)
    for crop in ("shift", "resize", "none"):
        out = Augmenter(AugmentConfig(crop=crop))(img, generator=g)
        assert out.shape == img.shape and out.min() >= 0 and out.max() <= 1
        assert not torch.allclose(out, img)
    assert torch.equal(Augmenter(AugmentConfig(enabled=False))(img), img)
    with pytest.raises(ConfigError):
        Augmenter(AugmentConfig(crop="zoom"))


def test_prior_action_weight_adds_the_robot_path_error_to_the_training_loss():
    from dataclasses import replace

    torch.manual_seed(0)
    b = 4
    args = (torch.randn(b, 16), torch.randn(b, 5, 9), torch.ones(b, 5), torch.ones(b))
    feat = torch.randn(b, 16)
    plain = HSN(TINY).train()
    terms = plain(*args, feat=feat, sample=False)
    assert "prior_recon" not in terms  # SPiRL's objective alone: no decoder pass on the prior path
    torch.manual_seed(0)
    weighted = HSN(replace(TINY, prior_action_weight=2.0)).train()
    t = weighted(*args, feat=feat, sample=False)
    expected = t["recon"] + TINY.kl_weight * t["kl"] + t["prior"] + 2.0 * t["prior_recon"]
    assert torch.allclose(t["loss"], expected)
    t["loss"].backward()  # the prior gets a gradient from the action-space term
    assert weighted.skill_prior.hidden[0].weight.grad.abs().sum() > 0

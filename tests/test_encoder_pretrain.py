"""Keyframe pretraining of the image encoder: the targets, the regression, and its place in training."""

import numpy as np
import pytest
import torch

from teleskill.skills.checkpoint import load_checkpoint
from teleskill.skills.config import HSNConfig, TrainConfig
from teleskill.skills.encoder_pretrain import keyframe_steps, keyframe_targets, pretrain_encoder
from teleskill.skills.hsn import HSN
from teleskill.skills.synthetic import SyntheticSkillDataset
from teleskill.skills.train import train
from teleskill.spaces import null_action


def _episode(grips, modes=()):
    a = np.tile(null_action(), (len(grips), 1))
    a[:, 7] = grips
    for t in modes:
        a[t, 8] = 1.0
    s = np.zeros((len(grips), 16))
    s[:, 6] = np.arange(len(grips)) * 0.01  # x = 1 cm per tick: a target's x names its tick
    return s, a


def test_keyframes_are_grasps_releases_configuration_changes_and_the_end():
    s, a = _episode([-1, -1, 1, 1, 1, -1, -1, -1], modes=[6])
    assert keyframe_steps(a).tolist() == [2, 5, 6, 7]
    x = keyframe_targets(s, a)[:, 0]
    np.testing.assert_allclose(x, [0.02, 0.02, 0.02, 0.05, 0.05, 0.05, 0.06, 0.07], atol=1e-6)
    # the offset: what is still to go from each tick's own TCP position
    off = keyframe_targets(s, a, offset=True)[:, 0]
    np.testing.assert_allclose(off, [0.02, 0.01, 0.0, 0.02, 0.01, 0.0, 0.0, 0.0], atol=1e-6)
    assert keyframe_steps(_episode([1])[1]).tolist() == [0]  # one tick: the end is its own keyframe
    with pytest.raises(ValueError):
        keyframe_targets(np.zeros((3, 16)), a)


def test_pretraining_learns_where_the_target_is_from_the_image():
    """Synthetic episodes draw the grasp target as a red square: after pretraining the held-out error of the
    keyframe position must be well under that of predicting the mean (what a blind encoder reaches)."""
    torch.manual_seed(0)
    data = SyntheticSkillDataset(episodes=24, steps=12, horizon=5, image_size=(16, 16), seed=1)
    model = HSN(HSNConfig(horizon=5, nz=4, image_size=(16, 16), feature_dim=16, prior_hidden=32, decoder_hidden=32,
                          encoder_rnn_hidden=32, encoder_frozen=True, conv_channels=(8, 16, 16, 16)))
    eps = data.episode_arrays()
    before = {k: v.clone() for k, v in model.image_encoder.state_dict().items()}
    rep = pretrain_encoder(model, [e[1] for e in eps], [keyframe_targets(e[2], e[3]) for e in eps],
                           [i % 4 == 0 for i in range(len(eps))], steps=150, batch_size=32, lr=3e-3, shift_px=0)
    assert rep.val_frames == 6 * 12 and rep.train_frames == 18 * 12
    assert rep.val_error_m < 0.7 * rep.baseline_error_m, rep  # measured 0.54
    assert any(not torch.equal(v, before[k]) for k, v in model.image_encoder.state_dict().items())
    assert not any(p.requires_grad for p in model.image_encoder.parameters())  # frozen again afterwards


def test_training_pretrains_a_frozen_encoder_then_keeps_it_fixed(tmp_path):
    data = SyntheticSkillDataset(episodes=6, steps=24, horizon=5, image_size=(16, 16), seed=0)
    model = HSNConfig(horizon=5, nz=4, image_size=(16, 16), feature_dim=16, prior_hidden=32, decoder_hidden=32,
                      encoder_rnn_hidden=32, encoder_frozen=True, encoder_pretrain_steps=5)
    cfg = TrainConfig(model=model, lr=2e-3, batch_size=16, steps=10, val_every=5, log_every=5, ckpt_every=5,
                      device="cpu", threads=1)
    res = train(cfg, data, tmp_path, progress=False)
    m, meta = load_checkpoint(res.checkpoint)
    torch.manual_seed(0)  # the run's seed: the same initial encoder
    untouched = HSN(model).image_encoder.state_dict()
    assert any(not torch.equal(v, untouched[k]) for k, v in m.image_encoder.state_dict().items())
    rep = meta["extra"]["encoder_pretrain"]
    assert rep["steps"] == 5 and rep["train_frames"] + rep["val_frames"] == 6 * 24
    # the checkpoint after 5 more steps of HSN training still has the pretrained encoder: it was frozen
    step5, _ = load_checkpoint(tmp_path / "checkpoints" / "step_0000005")
    for k, v in m.image_encoder.state_dict().items():
        assert torch.equal(v, step5.image_encoder.state_dict()[k]), k


def test_without_held_out_episodes_the_report_has_no_error_and_no_nan(tmp_path):
    import json

    data = SyntheticSkillDataset(episodes=3, steps=12, horizon=5, image_size=(16, 16), seed=0)
    model = HSNConfig(horizon=5, nz=4, image_size=(16, 16), feature_dim=16, prior_hidden=32, decoder_hidden=32,
                      encoder_rnn_hidden=32, encoder_frozen=True, encoder_pretrain_steps=2)
    cfg = TrainConfig(model=model, batch_size=8, steps=2, val_fraction=0.0, device="cpu", threads=1)
    res = train(cfg, data, tmp_path, progress=False)
    rep = load_checkpoint(res.checkpoint)[1]["extra"]["encoder_pretrain"]
    assert rep["val_frames"] == 0 and rep["val_error_m"] is None and rep["baseline_error_m"] is None
    assert "NaN" not in (res.checkpoint / "config.json").read_text()
    json.loads((res.checkpoint / "config.json").read_text())


def test_balanced_pretraining_draws_each_groups_frames_equally_often(monkeypatch):
    import torch

    from teleskill.skills import encoder_pretrain
    from teleskill.skills.encoder_pretrain import episode_mode

    forward, downward = np.zeros((3, 16)), np.zeros((3, 16))
    forward[:, 14], downward[-1, 15] = 1.0, 1.0
    assert episode_mode(forward) == 0 and episode_mode(downward) == 1  # the mode the episode ends in
    drawn = []
    real = torch.multinomial

    def spy(probs, n, **kw):
        idx = real(probs, n, **kw)
        drawn.append(idx)
        return idx

    monkeypatch.setattr(encoder_pretrain.torch, "multinomial", spy)
    from teleskill.skills.config import HSNConfig
    from teleskill.skills.hsn import HSN

    model = HSN(HSNConfig(image_size=(16, 16), conv_channels=(8, 8, 8, 8), feature_dim=8))
    images = [np.zeros((90, 16, 16, 3), np.uint8), np.zeros((10, 16, 16, 3), np.uint8)]  # 9:1 frames
    targets = [np.zeros((90, 3), np.float32), np.zeros((10, 3), np.float32)]
    encoder_pretrain.pretrain_encoder(model, images, targets, [False, False], steps=20, batch_size=50,
                                      groups=[0, 1])
    idx = torch.cat(drawn)
    share = float((idx >= 90).float().mean())  # frames of the small episode
    assert 0.4 < share < 0.6, share

"""One skill space per configuration mode (``model.skills_by_mode``): rows go through their own mode's copy."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from torch import nn

from teleskill.inference import ConservativeSkillPolicy, InferenceConfig
from teleskill.skills.checkpoint import load_checkpoint, save_checkpoint
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN
from teleskill.skills.mode_routed import ModeRouted

TINY = HSNConfig(horizon=4, nz=6, image_size=(16, 16), feature_dim=8, prior_hidden=32, prior_layers=2,
                 decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16, decoder_closed_loop=True,
                 skills_by_mode=True)


def _model(cfg=TINY):
    torch.manual_seed(0)
    m = HSN(cfg)
    m.normalizer.set_stats(np.full(16, 0.2), np.full(16, 3.0), np.zeros(9), np.ones(9))
    return m.eval()


def _state(modes):
    state = torch.randn(len(modes), 16)
    state[:, 14:16] = torch.tensor([[1.0, 0.0] if m == 0 else [0.0, 1.0] for m in modes])
    return state


def test_rows_run_through_their_groups_copy_and_keep_their_order():
    torch.manual_seed(0)
    routed = ModeRouted(lambda: nn.Linear(3, 2), 2)
    x, group = torch.randn(5, 3), torch.tensor([1, 0, 1, 1, 0])
    y = routed(x, group=group)
    for b in range(5):
        torch.testing.assert_close(y[b], routed.copies[int(group[b])](x[b]))
    assert routed(x[:0], group=group[:0]).shape == (0, 2)
    with pytest.raises(ValueError, match="group"):
        routed(x)
    with pytest.raises(ValueError, match="group values"):
        routed(x, group=torch.tensor([0, 2, 0, 0, 0]))


def test_an_hsn_by_mode_encodes_and_decodes_each_chunk_in_its_modes_skill_space():
    model = _model()
    state, feat = _state([0, 1, 1]), torch.randn(3, 8)
    group = model.skill_group(model.prior_state(state))
    assert group.tolist() == [0, 1, 1]  # recovered from the normalised state
    z = torch.randn(3, 6)
    out = model.decode(z, feat, group)
    for b in range(3):
        torch.testing.assert_close(out[b], model.decoder.copies[int(group[b])](z[b:b + 1], feat[b:b + 1])[0])
    with pytest.raises(ValueError, match="group"):
        model.decode(z, feat)  # a split skill space needs each row's mode


def test_training_a_forward_batch_moves_only_the_forward_skill_space():
    model = _model().train()
    state, actions = _state([0, 0, 0, 0]), torch.randn(4, 4, 9) * 0.1
    terms = model(state, actions, torch.ones(4, 4), torch.ones(4), feat=torch.randn(4, 8))
    terms["loss"].backward()
    for part in (model.decoder, model.skill_encoder):
        moved = [any(p.grad is not None and p.grad.abs().sum() > 0 for p in c.parameters()) for c in part.copies]
        assert moved == [True, False]


def test_a_by_mode_checkpoint_runs_in_the_policy_with_its_modes_decoder(tmp_path):
    model = _model(replace(TINY, prior_heads=2, prior_by_mode=True))
    save_checkpoint(tmp_path / "ck", model)
    loaded, _ = load_checkpoint(tmp_path / "ck")
    assert isinstance(loaded.decoder, ModeRouted)
    image = np.zeros((16, 16, 3), np.uint8)
    cfg = InferenceConfig(k=8, eps=0.0, csi=False)
    steps = {}
    for mode in (0, 1):
        state = np.zeros(16)
        state[14 + mode] = 1.0
        step = ConservativeSkillPolicy(loaded, cfg).act(image, state)
        assert not step.fault and np.isfinite(step.action).all()
        steps[mode] = step.action
    # the same image and z source in the other mode gives the other copy's actions
    assert not np.allclose(steps[0], steps[1])

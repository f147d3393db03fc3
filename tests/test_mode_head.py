"""The mode head: which configuration mode a demonstration wants, learned at every tick, decides mode changes."""

from dataclasses import replace

import numpy as np
import torch

from teleskill.inference import ConservativeSkillPolicy, InferenceConfig
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN, wanted_mode
from teleskill.spaces import ACTION_SLICES, STATE_SLICES

H = 4
TINY = HSNConfig(horizon=H, nz=6, image_size=(16, 16), feature_dim=8, prior_hidden=32, prior_layers=2,
                 decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16, mode_head=True)
MC = ACTION_SLICES["mode_change"].start


def _state(mode: int, n: int = 1) -> torch.Tensor:
    s = torch.zeros(n, 16)
    s[:, STATE_SLICES["mode"].start + mode] = 1.0
    return s


def test_wanted_mode_is_the_target_of_the_chunks_first_real_change():
    state = torch.cat([_state(0), _state(1), _state(1), _state(0)])
    actions = torch.zeros(4, H, 9)
    actions[0, 2, MC] = 1.0  # forward, a change to downward on step 2
    actions[1, 0, MC] = -1.0  # downward, a change to forward on step 0, but padding
    actions[2, 1, MC] = -1.0
    actions[2, 3, MC] = 1.0  # two changes: the first one counts
    mask = torch.ones(4, H)
    mask[1, :] = torch.tensor([0.0, 0.0, 0.0, 0.0])
    current, wanted = wanted_mode(state, actions, mask)
    assert current.tolist() == [0, 1, 1, 0]
    assert wanted.tolist() == [1, 1, 0, 0]


def test_the_head_learns_the_rare_change_from_the_scene():
    torch.manual_seed(0)
    model = HSN(TINY)
    model.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), np.ones(9))
    n = 128
    scene = torch.arange(n) % 2  # the mode the scene needs: 0 forward, 1 downward (a feature says which)
    feat = torch.randn(n, model.feature_dim) * 0.1
    feat[:, 0] = scene * 2.0 - 1.0
    mode = scene.clone()
    wrong = torch.arange(n) < 4  # 4 of 128 chunks start in the other mode and change on their first step
    mode[wrong] = 1 - scene[wrong]
    state = torch.stack([_state(int(m))[0] for m in mode])
    actions = torch.zeros(n, H, 9)
    actions[wrong, 0, MC] = torch.where(scene[wrong] == 1, 1.0, -1.0)
    mask, weight = torch.ones(n, H), torch.ones(n)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    model.train()
    for _ in range(150):
        terms = model(state, actions, mask, weight, feat=feat)
        assert torch.isfinite(terms["mode"])
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
    model.eval()
    with torch.no_grad():  # fresh scenes, each in the wrong mode: the head wants the scene's mode
        f = torch.randn(8, model.feature_dim) * 0.1
        need = torch.arange(8) % 2
        f[:, 0] = need * 2.0 - 1.0
        s = torch.stack([_state(int(1 - m))[0] for m in need])
        assert model.mode_logits(f, model.prior_state(s)).argmax(-1).tolist() == need.tolist()
        s_ok = torch.stack([_state(int(m))[0] for m in need])
        assert model.mode_logits(f, model.prior_state(s_ok)).argmax(-1).tolist() == need.tolist()


def _policy(wants: int) -> ConservativeSkillPolicy:
    torch.manual_seed(0)
    model = HSN(TINY)
    model.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), np.ones(9))
    with torch.no_grad():  # a head that always wants ``wants``; a decoder that always asks for a change
        last = model.mode_head[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([5.0, -5.0]) * (1 if wants == 0 else -1))
        out = model.decoder.net[-1]
        out.weight[MC::9].zero_()
        out.bias[MC::9].fill_(5.0)  # tanh(5): the decoder asks for "to downward" on every step
    return ConservativeSkillPolicy(model.eval(), InferenceConfig(k=8, csi=False))


def test_the_head_alone_decides_mode_changes():
    image = np.zeros((16, 16, 3), np.uint8)
    for wants, current, first in ((1, 0, 1.0), (0, 1, -1.0), (1, 1, 0.0), (0, 0, 0.0)):
        policy = _policy(wants)
        state = _state(current)[0].numpy().astype(float)
        steps = [policy.act(image, state) for _ in range(H)]
        assert steps[0].action[MC] == first
        assert all(s.action[MC] == 0.0 for s in steps[1:])  # one request per decision, never the decoder's


def test_no_head_keeps_the_decoded_mode_change():
    model = HSN(replace(TINY, mode_head=False))
    assert model.mode_head is None
    terms = model(_state(0, 2), torch.zeros(2, H, 9), torch.ones(2, H), torch.ones(2), feat=torch.zeros(2, 8))
    assert "mode" not in terms

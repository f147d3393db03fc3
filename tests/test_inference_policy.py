import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from teleskill.errors import CheckpointError
from teleskill.inference import ConservativeSkillPolicy, InferenceConfig, skill_uncertainty
from teleskill.inference.calibrate import CALIBRATION_FILE, summarise, write_calibration
from teleskill.inference.config import DEFAULT_EPS
from teleskill.inference.conservative import rotation_angle
from teleskill.skills.checkpoint import save_checkpoint
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN

H = 4
TINY = HSNConfig(
    horizon=H, nz=6, image_size=(16, 16), feature_dim=8, prior_hidden=32, prior_layers=2,
    decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16,
)


def make_model(cfg=TINY):
    torch.manual_seed(0)
    model = HSN(cfg)
    dpos_std = np.ones(9)
    dpos_std[:3] = 0.05
    model.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), dpos_std)
    return model.eval()


def obs(seed=0):
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 255, size=(24, 32, 3), dtype=np.uint8)
    state = rng.normal(0, 0.5, size=16)
    return image, state


def run(policy, n, seed=0):
    image, state = obs(seed)
    return [policy.act(image, state) for _ in range(n)]


def test_new_skill_every_h_steps_and_shapes():
    steps = run(ConservativeSkillPolicy(make_model(), InferenceConfig(k=16)), 2 * H + 1)
    assert [s.new_skill for s in steps] == [True, False, False, False] * 2 + [True]
    assert [s.step_in_skill for s in steps] == [0, 1, 2, 3] * 2 + [0]
    for s in steps:
        assert s.action.shape == (9,) and s.raw_action.shape == (9,) and s.z.shape == (6,)
        assert 0.0 <= s.xi_hat < 1.0 and s.xi > 0.0 and not s.fault
        assert s.speed_factor == pytest.approx(1.0 / (1.0 + s.xi_hat))
    assert steps[0].timing_ms["prior"] > 0 and steps[1].timing_ms["prior"] == 0


def test_receding_horizon_replans_after_execute_steps():
    steps = run(ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, execute_steps=2)), 2 * H + 1)
    assert [s.new_skill for s in steps] == [True, False] * H + [True]
    assert [s.step_in_skill for s in steps] == [0, 1] * H + [0]
    full = run(ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, execute_steps=H)), H + 1)
    assert [s.new_skill for s in full] == [True, False, False, False, True]


def test_temporal_ensemble_mixes_the_previous_chunks_plan_for_the_same_ticks():
    from teleskill.inference.ensemble import ensemble_chunks

    def policy(w):
        return ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, csi=False, execute_steps=2,
                                                                     ensemble_weight=w))

    plain, mixed = run(policy(0.0), 2), run(policy(0.5), 2)
    for a, b in zip(plain, mixed, strict=True):  # nothing was planned before the first chunk: executed as decoded
        np.testing.assert_array_equal(a.action, b.action)
    # the second decision: its first H - 2 steps mix what the first chunk planned for those ticks (its steps 2..)
    policy_b = policy(0.5)
    a0 = [policy_b.act(*obs()) for _ in range(2)]
    chunk0 = policy_b._chunk.copy()
    s2 = policy_b.act(*obs())
    assert s2.new_skill and a0[0].new_skill
    new_chunk = policy_b._chunk
    expect = ensemble_chunks(new_chunk, chunk0[2:], 0.5)
    np.testing.assert_allclose(s2.raw_action, expect[0], atol=1e-12)
    assert not np.allclose(expect[0, :3], new_chunk[0, :3])  # the mix changed the executed velocity
    np.testing.assert_allclose(expect[0, :3], 0.5 * (new_chunk[0, :3] + chunk0[2, :3]))
    assert np.linalg.norm(expect[0, 3:7]) == pytest.approx(1.0)
    # after a hand-back nothing old is mixed in
    policy_b.resume()
    s3 = policy_b.act(*obs())
    np.testing.assert_array_equal(s3.raw_action, policy_b._chunk[0])


def test_temporal_ensemble_needs_overlapping_chunks():
    from teleskill.errors import ConfigError

    for steps in (0, H):
        with pytest.raises(ConfigError, match="overlapping"):
            ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, execute_steps=steps, ensemble_weight=0.5))


def test_csi_off_executes_decoder_actions():
    model = make_model()
    policy = ConservativeSkillPolicy(model, InferenceConfig(k=16, csi=False, eps=1e6))
    steps = run(policy, 2 * H)
    for i, s in enumerate(steps):
        np.testing.assert_array_equal(s.action, s.raw_action)
        assert s.speed_factor == 1.0 and s.xi_hat > 0.9
        # the raw action is the denormalised decoding of the reported skill
        with torch.no_grad():
            dec = model.normalizer.denormalize_actions(model.decode(torch.as_tensor(s.z, dtype=torch.float32)[None]))
        np.testing.assert_allclose(s.raw_action, dec[0, i % H].double().numpy(), rtol=1e-5, atol=1e-6)


def test_high_uncertainty_moves_slower_than_csi_off():
    on = run(ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, eps=1e6)), H)
    off = run(ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, eps=1e6, csi=False)), H)
    for a, b in zip(on, off, strict=True):
        np.testing.assert_allclose(a.raw_action, b.raw_action)  # first skill: no blending
        assert a.xi_hat > 0.9 and a.speed_factor < 0.53
        assert np.linalg.norm(a.action[:3]) < 0.55 * np.linalg.norm(b.action[:3])
        assert rotation_angle(a.action[3:7]) < 0.55 * rotation_angle(b.action[3:7])
        assert np.sign(a.action[7]) == np.sign(b.action[7])


def test_stretched_slow_down_keeps_the_skills_path_and_takes_longer():
    # eps 1e6: xi_hat ~ 1, s ~ 0.5. blend off: the CSI-off skill, so every mode plays back the same first chunk
    cfg = InferenceConfig(k=16, eps=1e6, blend=False)
    off = run(ConservativeSkillPolicy(make_model(), replace(cfg, csi=False)), H)
    scaled = run(ConservativeSkillPolicy(make_model(), cfg), H)
    stretched = run(ConservativeSkillPolicy(make_model(), replace(cfg, slow_down_mode="stretch")), 3 * H)
    n = next(i for i, s in enumerate(stretched[1:], 1) if s.new_skill)  # ticks the first skill lasted
    sf = stretched[0].speed_factor
    assert sf < 0.53 and n == pytest.approx(H / sf, abs=1.0) and n > H
    path_off = sum(s.action[:3] for s in off)
    np.testing.assert_allclose(sum(s.action[:3] for s in stretched[:n]), path_off, rtol=0.05, atol=1e-9)
    np.testing.assert_allclose(sum(s.action[:3] for s in scaled), sf * path_off, rtol=1e-6)  # the paper: shorter
    # each decoded action is held for 1 or 2 ticks, in order; the grip sign follows it
    assert [s.step_in_skill for s in stretched[:n]] == sorted(s.step_in_skill for s in stretched[:n])
    for s in stretched[:n]:
        ref = off[s.step_in_skill]
        assert np.sign(s.action[7]) == np.sign(ref.action[7])
        np.testing.assert_allclose(s.action[:3], sf * ref.action[:3], rtol=1e-6)
    assert not [s for s in stretched if s.fault]


def test_stretch_requests_a_mode_change_once():
    policy = ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, eps=1e6, slow_down_mode="stretch"))
    image, state = obs()
    first = policy.act(image, state)  # s ~ 0.5: the first action lasts this tick and the next
    policy._queue[1][8] = 1.0  # the second action asks for a configuration switch
    steps = [policy.act(image, state) for _ in range(3)]
    assert first.speed_factor < 0.53
    assert [s.step_in_skill for s in steps] == [0, 1, 1]
    assert [s.action[8] for s in steps] == [0.0, 1.0, 0.0]


def test_blend_and_slow_down_switch_off_separately():
    off = run(ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, eps=0.5, csi=False)), 2 * H + 1)
    slow_only = run(ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, eps=0.5, blend=False)), 2 * H + 1)
    blend_only = run(ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, eps=0.5, slow_down=False)),
                     2 * H + 1)
    both = run(ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, eps=0.5)), 2 * H + 1)
    for a, b in zip(slow_only, off, strict=True):  # no blend: the CSI-off skills, slowed
        np.testing.assert_allclose(a.z, b.z, rtol=1e-6, atol=1e-7)
        assert a.speed_factor == pytest.approx(1.0 / (1.0 + a.xi_hat)) and a.speed_factor < 0.99
    for a, b in zip(blend_only, both, strict=True):  # no slow-down: the blended skills at full speed
        np.testing.assert_allclose(a.z, b.z, rtol=1e-6, atol=1e-7)
        assert a.speed_factor == 1.0
        np.testing.assert_array_equal(a.action[:3], a.raw_action[:3])
    assert not np.allclose(blend_only[2 * H].z, off[2 * H].z, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("blend_with", ["predicted", "executed"])
def test_blend_towards_previous_skill(blend_with):
    cfg = InferenceConfig(k=16, eps=0.5, blend_with=blend_with)
    on = ConservativeSkillPolicy(make_model(), cfg)
    off = ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, eps=0.5, csi=False))
    s_on, s_off = run(on, 2 * H + 1), run(off, 2 * H + 1)
    np.testing.assert_allclose(s_on[0].z, s_off[0].z)
    for i in (H, 2 * H):
        xh = s_on[i].xi_hat
        assert 0.01 < xh < 0.99
        prev = s_off[i - H].z if blend_with == "predicted" else s_on[i - H].z  # raw vs already blended
        expected = (1 - xh) * s_off[i].z + xh * prev
        np.testing.assert_allclose(s_on[i].z, expected, rtol=1e-6, atol=1e-7)
    assert not np.allclose(s_on[2 * H].z, (1 - s_on[2 * H].xi_hat) * s_off[2 * H].z + s_on[2 * H].xi_hat
                           * (s_on[H].z if blend_with == "predicted" else s_off[H].z), rtol=1e-6, atol=1e-7)


def test_saturated_uncertainty_locks_only_the_executed_blend():
    """At xi_hat = 1 the recursive ("executed") blend repeats the first skill for ever; the default
    ("predicted") blend still follows the prior, one decision late."""
    images = [obs(i) for i in range(4)]

    def zs(cfg):
        policy = ConservativeSkillPolicy(make_model(), cfg)
        out = []
        for image, state in images:
            for _ in range(H):
                step = policy.act(image, state)
            out.append((step.z, step.xi_hat))
        return out

    off = zs(InferenceConfig(k=16, csi=False))
    locked = zs(InferenceConfig(k=16, eps=1e6, blend_with="executed"))
    follows = zs(InferenceConfig(k=16, eps=1e6))
    assert all(xh > 0.999 for _, xh in locked[1:])
    for i in range(1, 4):
        np.testing.assert_allclose(locked[i][0], off[0][0], atol=1e-6)  # still the first skill
        np.testing.assert_allclose(follows[i][0], off[i - 1][0], atol=1e-6)  # the previous decision's own
    assert not np.allclose(off[3][0], off[0][0], atol=1e-3)


def test_reset_between_episodes():
    policy = ConservativeSkillPolicy(make_model(), InferenceConfig(k=16, eps=1e6, help_dwell_s=0.05))
    first = run(policy, H + 2)
    assert first[-1].help_requested
    policy.reset(seed=0)
    again = run(policy, 1)[0]
    assert again.new_skill and not again.help_requested
    np.testing.assert_allclose(again.z, first[0].z)  # no blending with the last episode's skill
    np.testing.assert_allclose(again.action, first[0].action)


def test_help_request_after_dwell_only():
    hz = 30.0
    policy = ConservativeSkillPolicy(make_model(), InferenceConfig(k=8, eps=1e6, help_dwell_s=0.2), control_hz=hz)
    flags = [s.help_requested for s in run(policy, 10)]
    first = flags.index(True)
    assert first == 7  # t = 7/30 s is the first tick longer than 0.2 s above the threshold
    assert all(flags[first:])
    quiet = ConservativeSkillPolicy(make_model(), InferenceConfig(k=8, eps=1e6, help_enabled=False))
    assert not any(s.help_requested for s in run(quiet, 10))


def test_nan_state_holds_still():
    policy = ConservativeSkillPolicy(make_model(), InferenceConfig(k=8))
    image, state = obs()
    policy.act(image, state)
    ok = policy.act(image, state)
    bad_state = state.copy()
    bad_state[3] = np.nan
    step = policy.act(image, bad_state)  # mid-skill: still holds
    assert step.fault and step.help_requested and step.speed_factor == 0.0
    np.testing.assert_array_equal(step.action[:7], [0, 0, 0, 0, 0, 0, 1])
    assert step.action[7] == ok.action[7]  # gripper kept as last executed
    assert step.action[8] == 0.0
    assert policy.act(image, state).new_skill  # recovers by planning anew
    with pytest.raises(ValueError):
        policy.act(image, np.zeros(15))
    with pytest.raises(ValueError):
        policy.act(image.astype(np.float32), state)


def test_nan_model_output_holds_still():
    model = make_model()
    with torch.no_grad():
        model.skill_prior.out.weight[0, 0] = float("nan")
    step = ConservativeSkillPolicy(model, InferenceConfig(k=8)).act(*obs())
    assert step.fault and "prior" in step.fault
    np.testing.assert_array_equal(step.action[:3], 0.0)


def test_batched_passes_equal_sequential_with_same_masks():
    model = make_model()
    image, state = obs()
    with torch.no_grad():
        feat = model.encode_image(torch.from_numpy(image).permute(2, 0, 1)[None])
        st = torch.as_tensor(state, dtype=torch.float32)[None]
        masks = model.sample_dropout_masks(64, 1, torch.Generator().manual_seed(5))
        mu_b, ls_b = model.prior_mc(feat, st, 64, masks=masks)
        seq = [model.prior_mc(feat, st, 1, masks=[m[j : j + 1] for m in masks]) for j in range(64)]
    mu_s = torch.cat([m for m, _ in seq]).double()
    ls_s = torch.cat([ls for _, ls in seq]).double()
    assert mu_b.shape == (64, 1, TINY.nz)
    torch.testing.assert_close(mu_b.double(), mu_s, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(ls_b.double(), ls_s, rtol=1e-5, atol=1e-6)
    xi_b, xi_s = skill_uncertainty(ls_b[:, 0].double().numpy()), skill_uncertainty(ls_s[:, 0].numpy())
    assert xi_b > 0 and xi_b == pytest.approx(xi_s, rel=1e-4)


def test_closed_loop_decoder_gets_the_feature():
    model = make_model(replace(TINY, decoder_closed_loop=True))
    steps = run(ConservativeSkillPolicy(model, InferenceConfig(k=8, csi=False)), H)
    image, _ = obs()
    with torch.no_grad():
        feat = model.encode_image(torch.from_numpy(image).permute(2, 0, 1)[None])
        z = torch.as_tensor(steps[0].z, dtype=torch.float32)[None]
        dec = model.normalizer.denormalize_actions(model.decode(z, feat))[0]
    np.testing.assert_allclose(np.stack([s.raw_action for s in steps]), dec.double().numpy(), rtol=1e-5, atol=1e-6)


def test_from_checkpoint_uses_calibration(tmp_path):
    model = make_model()
    ckpt = save_checkpoint(tmp_path / "ckpt", model)
    meta = json.loads((ckpt / "config.json").read_text())
    assert ConservativeSkillPolicy.from_checkpoint(ckpt).cfg.eps == DEFAULT_EPS  # no calibration: the paper's
    res = summarise(np.linspace(1.0, 2.0, 50), "det_std", 64, 0.95, 0.5, None, meta["sha256"])
    write_calibration(ckpt, res)
    policy = ConservativeSkillPolicy.from_checkpoint(ckpt, ["k=8"])
    assert policy.cfg.eps == pytest.approx(res.eps) and policy.cfg.k == 8
    assert ConservativeSkillPolicy.from_checkpoint(ckpt, ["eps=0.01"]).cfg.eps == 0.01
    assert policy.act(*obs()).xi_hat > 0
    with pytest.raises(CheckpointError, match="measure"):
        ConservativeSkillPolicy.from_checkpoint(ckpt, ["measure=logdet_std"])
    write_calibration(ckpt, replace(res, weights_sha256="0" * 64))
    with pytest.raises(CheckpointError, match="other weights"):
        ConservativeSkillPolicy.from_checkpoint(ckpt)
    (ckpt / CALIBRATION_FILE).write_text("{not json")
    with pytest.raises(CheckpointError, match="corrupt"):
        ConservativeSkillPolicy.from_checkpoint(ckpt)


def test_bad_config_is_refused():
    from teleskill.errors import ConfigError

    bad = ({"k": 1}, {"measure": "var"}, {"z_source": "x"}, {"eps": -1.0}, {"execute_steps": -1},
           {"execute_steps": H + 1})
    for kw in bad:  # refused by the config (ranges) or by the policy (execute_steps > H)
        with pytest.raises(ConfigError):
            ConservativeSkillPolicy(make_model(), InferenceConfig(**kw))


def test_policy_switches_a_training_model_to_eval():
    model = make_model()
    policy = ConservativeSkillPolicy(model, InferenceConfig(k=8, csi=False))
    first = policy.act(*obs())
    model.train()
    policy.reset(seed=0)
    again = policy.act(*obs())
    assert not model.training
    np.testing.assert_allclose(again.raw_action, first.raw_action)


def test_resume_replans_but_keeps_previous_skill():
    cfg = InferenceConfig(k=16, eps=0.5, help_threshold=0.0, help_dwell_s=0.0)
    policy = ConservativeSkillPolicy(make_model(), cfg)
    off = ConservativeSkillPolicy(make_model(), replace(cfg, csi=False))
    first = run(policy, 2)
    run(off, 2)  # same generator stream as the CSI-on policy
    assert first[-1].help_requested
    policy.resume()
    off.resume()
    step, step_off = run(policy, 1)[0], run(off, 1)[0]
    assert step.new_skill and step.step_in_skill == 0 and not step.help_requested
    xh = step.xi_hat
    np.testing.assert_allclose(step.z, (1 - xh) * step_off.z + xh * first[0].z, rtol=1e-6, atol=1e-7)

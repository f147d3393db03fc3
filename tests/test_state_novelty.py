"""The state kNN novelty (measure state_knn): its distance, its files beside a checkpoint, and the policy's use."""

import json

import numpy as np
import pytest
import torch

from teleskill.data import Repository
from teleskill.data.synthetic import synthetic_steps
from teleskill.errors import CheckpointError, DataError
from teleskill.inference import ConservativeSkillPolicy, InferenceConfig
from teleskill.inference.state_novelty import (
    STATE_KNN_WEIGHTS,
    StateKNN,
    StateKNNConfig,
    demonstration_states,
    fit_state_knn,
    leave_one_episode_out_scales,
    load_state_knn,
    save_state_knn,
)
from teleskill.skills.checkpoint import save_checkpoint
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN

TINY = HSNConfig(horizon=4, nz=6, image_size=(16, 16), feature_dim=8, prior_hidden=32, prior_layers=2,
                 decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16)


def make_model(state_std=1.0):
    torch.manual_seed(0)
    model = HSN(TINY)
    model.normalizer.set_stats(np.zeros(16), np.full(16, state_std), np.zeros(9), np.ones(9))
    return model.eval()


def test_knn_distance_is_the_mean_of_the_k_nearest():
    demo = np.zeros((3, 16))
    demo[1, 0], demo[2, 0] = 1.0, 3.0
    knn = StateKNN(demo, k=2)
    q = np.zeros(16)
    q[0] = 0.5
    assert knn.score(q)[0] == pytest.approx(0.5)  # neighbours at 0 and 1: 0.5 each
    far = np.zeros(16)
    far[13] = 2.0  # a gripper opening no demonstration had
    assert knn.score(far)[0] == pytest.approx((2.0 + np.hypot(1.0, 2.0)) / 2)
    rows = knn.score(np.stack([q, np.full(16, np.nan)]))
    assert rows[0] == pytest.approx(0.5) and np.isnan(rows[1])
    assert StateKNN(demo, k=10).k == 3  # at most N neighbours
    with pytest.raises(ValueError, match="finite"):
        StateKNN(np.zeros((2, 15)))
    with pytest.raises(ValueError, match="16 entries"):
        knn.score(np.zeros(9))


def test_files_beside_a_checkpoint_refuse_other_weights_and_corruption(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", make_model())
    sha = json.loads((ckpt / "config.json").read_text())["sha256"]
    assert load_state_knn(ckpt, sha) is None
    knn = StateKNN(np.random.default_rng(0).normal(size=(50, 16)), k=3)
    save_state_knn(ckpt, knn, StateKNNConfig(k=3), {"n_states": 50}, sha)
    back = load_state_knn(ckpt, sha)
    x = np.random.default_rng(1).normal(size=(4, 16))
    np.testing.assert_allclose(back.score(x), knn.score(x), rtol=1e-5)  # stored as float32
    with pytest.raises(CheckpointError, match="other policy weights"):
        load_state_knn(ckpt, "0" * 64)
    (ckpt / STATE_KNN_WEIGHTS).write_bytes(b"not a tensor file")
    with pytest.raises(CheckpointError, match="does not match"):
        load_state_knn(ckpt, sha)


def test_policy_logs_state_knn_and_it_can_drive_csi(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", make_model(state_std=2.0))
    with pytest.raises(CheckpointError, match="teleskill novelty"):
        ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=8, measure="state_knn"))
    sha = json.loads((ckpt / "config.json").read_text())["sha256"]
    save_state_knn(ckpt, StateKNN(np.zeros((5, 16)), k=1), StateKNNConfig(k=1), {}, sha)
    policy = ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=8, measure="state_knn"))
    image = np.zeros((24, 32, 3), dtype=np.uint8)
    state = np.zeros(16)
    state[13] = 1.0  # 1.0 raw = 0.5 normalised (std 2) from the only demonstration state, the origin
    step = policy.act(image, state)
    assert step.xi == step.measures["state_knn"] == pytest.approx(0.5)
    other = ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=8, measure="det_std", eps=1.0))
    assert other.act(image, state).measures["state_knn"] == pytest.approx(0.5)  # logged whichever measure drives
    assert np.isnan(step.measures["state_grip_knn"]) and step.measures["grip_knn"] == pytest.approx(0.5)
    with pytest.raises(CheckpointError, match="units"):  # a file without the held-out units cannot drive it
        ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=8, measure="state_grip_knn"))
    save_state_knn(ckpt, StateKNN(np.zeros((5, 16)), k=1, scales=(1.0, 0.25)), StateKNNConfig(k=1), {}, sha)
    both = ConservativeSkillPolicy.from_checkpoint(ckpt, cfg=InferenceConfig(k=8, measure="state_grip_knn"))
    assert both.act(image, state).xi == pytest.approx(2.0)  # max(0.5 / 1, 0.5 / 0.25)


def test_demonstration_states_leave_failed_episodes_out_and_fit_writes_the_model(tmp_path):
    repo = Repository(tmp_path / "repo")
    for seed, success in ((0, True), (1, False), (2, True)):
        with repo.begin_episode("pouring", "teleop") as w:
            for s in synthetic_steps(10, cameras=("front",), seed=seed):
                w.append(s)
            w.save(success)
    with repo.begin_episode("pick_place", "teleop") as w:
        for s in synthetic_steps(6, cameras=("front",), seed=3):
            w.append(s)
        w.save(True)
    repo.close()
    assert demonstration_states(tmp_path / "repo", "pouring").shape == (20, 16)  # the failed episode left out
    assert demonstration_states(tmp_path / "repo").shape == (26, 16)
    assert demonstration_states(tmp_path / "repo", "pouring", max_states=7).shape == (7, 16)
    from teleskill.inference.calibrate import sample_frames

    def drawn_from(seed, states):
        ep = np.stack([st.state for st in synthetic_steps(10, cameras=("front",), seed=seed)])
        return sum(bool(np.any(np.all(np.isclose(ep, s), axis=1))) for s in states)

    drawn = sample_frames(tmp_path / "repo", 60, seed=0, task="pouring")[1]
    assert len(drawn) == 60 and drawn_from(1, drawn) == 0  # the eps calibration leaves the failed episode out too
    assert drawn_from(0, drawn) + drawn_from(2, drawn) == 60
    with pytest.raises(DataError, match="no usable episodes"):
        demonstration_states(tmp_path / "repo", "multi_skill")
    ckpt = save_checkpoint(tmp_path / "ckpt", make_model())
    path, facts = fit_state_knn(ckpt, tmp_path / "repo", StateKNNConfig(k=1), task="pouring")
    assert path.exists() and facts["n_states"] == 20 and facts["n_episodes"] == 2 and facts["k"] == 1
    assert facts["task"] == "pouring" and len(facts["scales"]) == 2 and min(facts["scales"]) > 0
    demo = demonstration_states(tmp_path / "repo", "pouring")
    knn = load_state_knn(ckpt)
    assert knn.score(demo[3])[0] == pytest.approx(0.0, abs=1e-6)  # a demonstrated state is not novel
    assert knn.scales == pytest.approx(tuple(facts["scales"]))  # the units travel with the files
    assert knn.scores(demo[3])["state_grip_knn"][0] == pytest.approx(0.0, abs=1e-6)


def test_the_fits_beside_a_checkpoint_draw_on_the_episodes_it_was_trained_on(tmp_path, caplog):
    from teleskill.inference.calibrate import sample_frames

    repo = Repository(tmp_path / "repo")
    for seed, n in ((0, 10), (1, 8), (2, 6)):
        with repo.begin_episode("pouring", "teleop") as w:
            for s in synthetic_steps(n, cameras=("front",), seed=seed):
                w.append(s)
            w.save(True)
    rows = sorted(repo.episodes(task="pouring"), key=lambda r: r.id)
    repo.close()
    seen = [rows[0].sha256[:16], rows[2].sha256[:16]]  # trained on the first and the last: 16 states
    ckpt = save_checkpoint(tmp_path / "ckpt", make_model(), {"trained_on": seen})
    _, facts = fit_state_knn(ckpt, tmp_path / "repo", StateKNNConfig(k=1), task="pouring")
    assert facts["n_states"] == 16 and facts["n_episodes"] == 2
    _, states, _ = sample_frames(tmp_path / "repo", 40, seed=0, task="pouring", trained_on=seen)
    skipped = demonstration_states(tmp_path / "repo", "pouring")[10:18]  # the episode it never saw
    def from_skipped(states):
        return sum(bool(np.any(np.all(np.isclose(skipped, s), axis=1))) for s in states)

    assert len(states) == 40 and from_skipped(states) == 0
    assert from_skipped(sample_frames(tmp_path / "repo", 40, seed=0, task="pouring")[1]) > 0  # unfiltered: it is there
    other = save_checkpoint(tmp_path / "other", make_model(), {"trained_on": ["0" * 16]})  # another repository's
    with caplog.at_level("WARNING"):
        _, facts = fit_state_knn(other, tmp_path / "repo", StateKNNConfig(k=1), task="pouring")
    assert facts["n_states"] == 24 and "holds none of the 1 episodes" in caplog.text
    old = save_checkpoint(tmp_path / "old", make_model())  # written before checkpoints named their episodes
    assert fit_state_knn(old, tmp_path / "repo", StateKNNConfig(k=1), task="pouring")[1]["n_states"] == 24


def test_grip_knn_reads_the_gripper_column_alone_and_the_combined_score_is_the_larger_in_its_units():
    demo = np.zeros((4, 16))
    demo[:, 0] = [0.0, 1.0, 2.0, 3.0]  # the arm moves, the fingers hold one opening
    knn = StateKNN(demo, k=1, scales=(2.0, 0.1))
    q = np.zeros(16)
    q[0], q[13] = 1.0, -0.05  # a demonstrated arm pose, the fingers closed 0.05 past the hold
    got = knn.scores(q)
    assert got["state_knn"][0] == pytest.approx(0.05) and got["grip_knn"][0] == pytest.approx(0.05)
    assert got["state_grip_knn"][0] == pytest.approx(0.5)  # max(0.05 / 2, 0.05 / 0.1): the gripper's unit is small
    far = np.zeros(16)
    far[0] = 9.0
    assert knn.scores(far)["state_grip_knn"][0] == pytest.approx(3.0)  # 6 / 2: now the state's novelty is larger
    assert np.isnan(StateKNN(demo, k=1).scores(q)["state_grip_knn"][0])  # no units, no combined score
    with pytest.raises(ValueError, match="positive"):
        StateKNN(demo, scales=(1.0, 0.0))


def test_leave_one_episode_out_scales_score_each_episode_against_the_others():
    a = np.zeros((3, 16))
    b = np.zeros((3, 16))
    b[:, 0] = 1.0  # episode b is 1 away from episode a in q0
    b[:, 13] = [0.0, 0.2, 0.4]  # and its gripper opening ranges 0 .. 0.4 where a holds 0
    s, g = leave_one_episode_out_scales(np.concatenate([a, b]), np.array([0, 0, 0, 1, 1, 1]), k=1)
    assert s == pytest.approx(np.hypot(1.0, 0.4)) and g == pytest.approx(0.4)
    assert leave_one_episode_out_scales(a, np.zeros(3), k=1) is None  # one episode: nothing held out
    s50, _ = leave_one_episode_out_scales(np.concatenate([a, b]), np.array([0, 0, 0, 1, 1, 1]), k=1, quantile=0.5)
    assert s50 < s
    with pytest.raises(ValueError, match="one label per state"):
        leave_one_episode_out_scales(a, np.zeros(2))


def test_the_paper_experiment_writes_the_state_knn_beside_each_policy_it_calibrates(tmp_path, monkeypatch):
    from types import SimpleNamespace

    import teleskill.evaluation.experiments as ex
    import teleskill.inference.calibrate as cal
    from teleskill.config import load_config

    repo = Repository(tmp_path / "repo")
    with repo.begin_episode("pouring", "teleop") as w:
        for s in synthetic_steps(9, cameras=("front",)):
            w.append(s)
        w.save(True)
    repo.close()
    monkeypatch.setattr(cal, "calibrate_checkpoint", lambda *a, **k: (SimpleNamespace(eps=2.0), None))
    ckpt = save_checkpoint(tmp_path / "ckpt", make_model())
    run = ex.PaperExperiment(load_config(ex.PaperExperimentConfig, "configs/experiment_tiny.toml", []),
                             tmp_path / "exp", progress=False)
    assert run._calibrate(ckpt, "pouring", tmp_path / "repo") == 2.0
    assert load_state_knn(ckpt).states.shape == (9, 16)


def test_pipelines_go_on_without_a_state_knn_when_no_episode_is_usable(tmp_path, caplog):
    from teleskill.inference.state_novelty import STATE_KNN_META, fit_state_knn_or_warn

    repo = Repository(tmp_path / "repo")
    with repo.begin_episode("pouring", "teleop") as w:
        for s in synthetic_steps(6, cameras=("front",)):
            w.append(s)
        w.save(False)  # failed, no correction: left out
    repo.close()
    ckpt = save_checkpoint(tmp_path / "ckpt", make_model())
    with caplog.at_level("WARNING"):
        assert fit_state_knn_or_warn(ckpt, tmp_path / "repo", "pouring") is None
    assert "state_knn is not logged" in caplog.text and not (ckpt / STATE_KNN_META).exists()
    with pytest.raises(DataError):
        fit_state_knn(ckpt, tmp_path / "repo", task="pouring")  # the CLI's path still says why

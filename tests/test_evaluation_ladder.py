"""The learning ladder and learning curves (``teleskill diagnose``), and the privileged observation they use."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from teleskill.data.repository import Repository
from teleskill.demo import narrow_pick_place
from teleskill.errors import DataError
from teleskill.evaluation.curves import CurvesConfig, run_curves
from teleskill.evaluation.ladder import LadderConfig, drops, run_ladder, skill_space_actions
from teleskill.inference.config import InferenceConfig
from teleskill.inference.policy import ConservativeSkillPolicy
from teleskill.operator.collect import CollectConfig, collect
from teleskill.skills.checkpoint import load_checkpoint
from teleskill.skills.config import HSNConfig, TrainConfig
from teleskill.skills.hsn import HSN
from teleskill.skills.privileged import object_target_positions, start_positions
from teleskill.skills.train import train

TINY = HSNConfig(horizon=4, nz=6, image_size=(32, 32), feature_dim=8, prior_hidden=32, prior_layers=2,
                 decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16)
TINY_TRAIN = ["model.horizon=4", "model.nz=6", "model.image_size=[32, 32]", "model.feature_dim=8",
              "model.prior_hidden=32", "model.prior_layers=2", "model.decoder_hidden=32", "model.decoder_layers=2",
              "model.encoder_rnn_hidden=16", "batch_size=16", "val_fraction=0.0", "threads=1"]


@pytest.fixture(scope="module")
def repo(tmp_path_factory):
    root = tmp_path_factory.mktemp("ladder") / "repo"
    collect(root, CollectConfig(task="pick_place", episodes=3, workers=1, seed=0, image_size=32, cameras=("front",),
                                max_episode_s=15.0), progress=False)
    return root


@pytest.fixture(scope="module")
def checkpoints(repo, tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpts")
    ckpts = {}
    for obs in ("image", "privileged"):
        cfg = TrainConfig(model=replace(TINY, observation=obs), steps=12, epochs=0, batch_size=16, camera="front",
                          val_fraction=0.0, task="pick_place", max_episodes=2, threads=1, device="cpu")
        ckpts[obs] = str(train(cfg, repo, out / obs, progress=False).checkpoint)
    return ckpts


def test_start_positions_rebuild_the_recorded_scene_and_refuse_a_wrong_one(repo, monkeypatch):
    with Repository(repo) as r:
        ids = [row.id for row in r.episodes(task="pick_place")]
        pos = start_positions(r, ids)
        assert set(pos) == set(ids) and all(p.shape == (6,) and np.isfinite(p).all() for p in pos.values())
        assert len({tuple(np.round(p, 6)) for p in pos.values()}) == len(ids)  # seeds give different scenes
        # fruit on the table inside the workspace, basket elsewhere
        for p in pos.values():
            assert 0.1 < p[0] < 0.6 and np.linalg.norm(p[:2] - p[3:5]) > 0.05
        # the settings stored in the episode win over a wrong guess
        guessed = start_positions(r, ids, sim=narrow_pick_place())
        assert all(np.allclose(guessed[i], pos[i]) for i in ids)
        # an episode that does not store them (recorded before they were) is checked against its first frame
        load = r.load

        def load_without_sim(eid, cameras=None):
            ep = load(eid, cameras)
            ep.info.metadata.pop("sim", None)
            return ep

        monkeypatch.setattr(r, "load", load_without_sim)
        with pytest.raises(DataError, match="recorded with"):
            start_positions(r, ids[:1], sim=narrow_pick_place())
        assert np.allclose(start_positions(r, ids[:1])[ids[0]], pos[ids[0]])


def test_privileged_model_trains_on_positions_and_the_policy_needs_them(checkpoints, repo):
    model, meta = load_checkpoint(checkpoints["privileged"])
    assert model.cfg.observation == "privileged"
    with Repository(repo) as r:
        ids = sorted(row.id for row in r.episodes(task="pick_place"))[:2]
        pos = np.stack(list(start_positions(r, ids).values()))
    mean = model.image_encoder.mean.numpy()  # standardisation over the training items' features
    assert mean.shape == (12,) and np.all(pos.min(0) - 1e-6 <= mean[:6]) and np.all(mean[:6] <= pos.max(0) + 1e-6)
    assert np.all(model.image_encoder.std.numpy() > 0)
    policy = ConservativeSkillPolicy(model)
    img = np.zeros((32, 32, 3), np.uint8)
    state = np.zeros(16)
    state[9:13] = [0.0, 0.0, 0.0, 1.0]
    state[14] = 1.0
    assert policy.act(img, state).fault  # no privileged vector: hold still, never a guess
    policy.reset()
    step = policy.act(img, state, privileged=pos[0])
    assert not step.fault and step.action.shape == (9,) and np.isfinite(step.action).all()
    with pytest.raises(ValueError, match="privileged"):
        HSN(TINY).encode_privileged(torch.zeros(1, 6), torch.zeros(1, 16))


def test_skill_space_actions_keep_length_and_pad_the_last_chunk(checkpoints):
    model, _ = load_checkpoint(checkpoints["image"])
    actions = np.zeros((10, 9))
    actions[:, 6] = 1.0  # identity rotation
    actions[:, 7] = -1.0
    out = skill_space_actions(model, actions)
    assert out.shape == (10, 9) and np.isfinite(out).all()
    assert np.allclose(skill_space_actions(model, actions[:8]), out[:8])  # chunks are independent


def test_ladder_runs_every_rung_on_the_same_seeds(checkpoints, tmp_path):
    cfg = LadderConfig(task="pick_place", policy=checkpoints["image"], privileged_policy=checkpoints["privileged"],
                       trials=2, seed=900, camera="front", image_size=32, trial_max_s=0.8, workers=1,
                       inference=InferenceConfig(k=8), sap_policies=[checkpoints["image"]])
    rungs = run_ladder(cfg, tmp_path, progress=False)
    assert [r.name for r in rungs] == ["operator", "action_replay", "skill_replay", "privileged", "image_policy",
                                       "sap_round_1"]
    assert all(r.seeds == [900, 901] and r.trials == 2 for r in rungs)
    assert rungs[0].successes == 2  # the scripted operator is the ceiling
    # the operator's own commands replay exactly in the same simulator build (every tick of motion is recorded)
    assert rungs[1].detail["tcp_error_max_m"] < 1e-4
    assert rungs[1].successes == 2
    data = json.loads((tmp_path / "ladder.json").read_text())
    changes = [b.rate - a.rate for a, b in zip(rungs, rungs[1:], strict=False)]
    assert [d["change"] for d in data["drops"]] == pytest.approx(changes)
    assert data["drops"] == drops(rungs) and (tmp_path / "ladder.png").stat().st_size > 1000
    # a rerun reuses the recorded operator episodes
    with Repository(tmp_path / "operator_repo") as r:
        assert len(r.episodes(task="pick_place")) == 2


def test_curves_train_each_count_once_and_resume(repo, tmp_path):
    cfg = CurvesConfig(task="pick_place", repo=str(repo), demos=[1, 2], steps=[4, 8], trials=1, seed=950,
                       camera="front", image_size=32, trial_max_s=0.5, workers=1, inference=InferenceConfig(k=8),
                       train_preset="default", train=TINY_TRAIN)
    data = run_curves(cfg, tmp_path, progress=False)
    assert [(p["demos"], p["steps"]) for p in data["points"]] == [(1, 4), (1, 8), (2, 4), (2, 8)]
    assert all(p["samples_seen"] == p["steps"] * 16 for p in data["points"])
    assert data["points"][0]["train_episodes"]["train"] == 1 and data["points"][2]["train_episodes"]["train"] == 2
    final = tmp_path / "demos_0002" / "final" / "model.safetensors"
    stamp = final.stat().st_mtime_ns
    again = run_curves(cfg, tmp_path, progress=False)
    assert final.stat().st_mtime_ns == stamp and len(again["points"]) == 4
    assert (tmp_path / "curves.png").stat().st_size > 1000
    # every point ran on its checkpoint's own eps, calibrated on the repository (as the demo does)
    for p in data["points"]:
        assert p["eps"] is not None and p["eps"] > 0
    cal = json.loads((tmp_path / "demos_0001" / "checkpoints" / "step_0000004" / "calibration.json").read_text())
    assert cal["eps"] == data["points"][0]["eps"]


def test_curves_take_a_train_config_file_and_can_skip_calibration(repo, tmp_path):
    toml = tmp_path / "recipe.toml"
    toml.write_text("lr = 0.0042\nsteps = 999\ntask = \"pouring\"\n")  # steps and task stay the curve's
    cfg = CurvesConfig(task="pick_place", repo=str(repo), demos=[1], steps=[4], trials=1, seed=950, camera="front",
                       image_size=32, trial_max_s=0.5, workers=1, inference=InferenceConfig(k=8),
                       train_preset="default", train_config=str(toml), train=TINY_TRAIN, calibrate_level=0.0)
    data = run_curves(cfg, tmp_path / "c", progress=False)
    (p,) = data["points"]
    assert p["eps"] is None and p["steps"] == 4
    assert not (tmp_path / "c" / "demos_0001" / "final" / "calibration.json").exists()
    recipe = (tmp_path / "c" / "demos_0001" / "train_config.toml").read_text()
    assert "lr = 0.0042" in recipe and "steps = 4" in recipe and 'task = "pick_place"' in recipe
    from teleskill.errors import ConfigError

    with pytest.raises(ConfigError, match="train_config"):
        CurvesConfig(repo=str(repo), train_config=str(tmp_path / "missing.toml"))


def test_diagnose_cli_help_and_errors(tmp_path):
    from teleskill.cli import app

    runner = CliRunner()
    res = runner.invoke(app, ["diagnose", "ladder", "--help"])
    assert res.exit_code == 0 and "privileged" in res.output
    res = runner.invoke(app, ["diagnose", "curves", "--repo", str(tmp_path / "none"), "--out", str(tmp_path / "o"),
                              "--demos", "ten"])
    assert res.exit_code != 0 and "comma-separated" in res.output
    res = runner.invoke(app, ["diagnose", "ladder", "--out", str(tmp_path / "o"), "--set", "trials=0"])
    assert res.exit_code == 1 and "trials" in res.output and "Traceback" not in res.output
    res = runner.invoke(app, ["diagnose", "ladder", "--help"])
    assert "--backend" in res.output and "--ray-address" in res.output


def test_object_target_positions_follow_the_task(repo):
    from teleskill.sim import make_workcell

    wc = make_workcell("pouring", seed=3)
    try:
        wc.reset(3)
        p = object_target_positions(wc)
        poses = wc.object_poses()
        np.testing.assert_allclose(p, np.concatenate([poses["bottle"][0], poses["cup"][0]]))
    finally:
        wc.close()

import json

import numpy as np
import torch
from typer.testing import CliRunner

from teleskill.cli import app
from teleskill.data.repository import Repository
from teleskill.data.synthetic import synthetic_steps
from teleskill.inference import ConservativeSkillPolicy, normalise_uncertainty
from teleskill.skills.checkpoint import save_checkpoint, sha256_file
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN


def make_repo(root):
    with Repository(root) as repo:
        for seed in range(2):
            with repo.begin_episode("pouring", "teleop", seed=seed) as w:
                for step in synthetic_steps(20, height=16, width=16, seed=seed):
                    w.append(step)
                w.save()


def test_calibrate_writes_calibration_json(tmp_path):
    torch.manual_seed(0)
    model = HSN(HSNConfig(horizon=4, nz=6, image_size=(16, 16), feature_dim=8, prior_hidden=32, prior_layers=2,
                          decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16))
    ckpt = save_checkpoint(tmp_path / "ckpt", model)
    before = {p.name: sha256_file(p) for p in ckpt.iterdir()}
    make_repo(tmp_path / "repo")
    args = ["calibrate", "--policy", str(ckpt), "--repo", str(tmp_path / "repo"), "--samples", "24", "--k", "16",
            "--target-quantile", "0.9", "--target-level", "0.6", "--median-max", "0.9"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "eps =" in result.output and "median xi_hat" in result.output
    assert {p.name: sha256_file(p) for p in ckpt.iterdir() if p.name in before} == before
    cal = json.loads((ckpt / "calibration.json").read_text())
    assert cal["n_samples"] == 24 and cal["k"] == 16 and cal["eps"] > 0
    assert cal["weights_sha256"] == json.loads((ckpt / "config.json").read_text())["sha256"]
    if not cal["capped_by_median"]:
        assert abs(cal["quantile_xi_hat"] - 0.6) < 1e-9
    assert cal["median_xi_hat"] == normalise_uncertainty(cal["xi_quantiles"]["q50"], cal["eps"])
    policy = ConservativeSkillPolicy.from_checkpoint(ckpt)
    assert policy.cfg.eps == cal["eps"]
    step = policy.act(np.zeros((16, 16, 3), np.uint8), np.zeros(16))
    assert 0.0 < step.xi_hat < 1.0


def test_calibrate_reports_missing_repo(tmp_path):
    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "ckpt", HSN(HSNConfig(image_size=(16, 16), feature_dim=8)))
    result = CliRunner().invoke(app, ["calibrate", "--policy", str(ckpt), "--repo", str(tmp_path / "nope")])
    assert result.exit_code == 1
    assert "not a teleskill repository" in result.output
    assert not (ckpt / "calibration.json").exists()

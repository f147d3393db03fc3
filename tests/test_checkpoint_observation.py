"""A checkpoint records what it sees; eval/run/sap/calibrate take its camera and refuse another unless told."""

import pytest
from typer.testing import CliRunner

from teleskill.autonomy.config import RunConfig
from teleskill.cli import app
from teleskill.errors import ConfigError
from teleskill.skills.checkpoint import observation_camera, observation_record, read_meta, save_checkpoint
from teleskill.spaces import STATE_NAMES
from test_autonomy_rollout import tiny_model


@pytest.fixture()
def wrist_ckpt(tmp_path):
    model = tiny_model()
    return save_checkpoint(tmp_path / "ckpt", model, observation=observation_record("wrist", "pick_place", model.cfg))


def test_the_record_and_the_default_camera(wrist_ckpt):
    obs = read_meta(wrist_ckpt)["observation"]
    assert obs["camera"] == "wrist" and obs["task"] == "pick_place" and obs["state_layout"] == STATE_NAMES
    assert observation_camera(wrist_ckpt) == "wrist"
    assert RunConfig().for_checkpoint(wrist_ckpt).rollout.camera == "wrist"  # run and sap: not rear


def test_a_mismatch_is_refused_unless_allowed(wrist_ckpt):
    with pytest.raises(ConfigError, match="trained on the 'wrist' camera"):
        observation_camera(wrist_ckpt, "rear")
    assert observation_camera(wrist_ckpt, "rear", allow_mismatch=True) == "rear"


def test_eval_refuses_the_rear_camera_on_a_wrist_checkpoint(wrist_ckpt, tmp_path):
    res = CliRunner().invoke(app, ["eval", "--policy", str(wrist_ckpt), "--task", "pick_place", "--out",
                                   str(tmp_path / "o"), "--set", "camera=rear"])
    assert res.exit_code == 1 and "--allow-camera-mismatch" in res.output and "Traceback" not in res.output

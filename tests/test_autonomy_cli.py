"""`teleskill run` / `teleskill sap` verbs: override routing, an end-to-end sim run, refusals."""

from typer.testing import CliRunner

from teleskill.cli import app
from teleskill.data.repository import Repository
from teleskill.skills.checkpoint import save_checkpoint
from test_autonomy_rollout import tiny_model

runner = CliRunner()


def test_one_tree_takes_the_workcell_and_eps_by_name(tmp_path):
    from teleskill.autonomy.config import RunConfig
    from teleskill.config import load_config

    wc = tmp_path / "wc.toml"
    wc.write_text('[robot]\nhost = "arm"\n')
    cfg = load_config(RunConfig, None, ["workcell.gripper.force=0.3", "inference.eps=0.01"],
                      values={"robot": "sim", "episodes": None}, sections={"workcell": wc})
    assert cfg.workcell.robot.host == "arm" and cfg.workcell.gripper.force == 0.3
    assert cfg.inference.eps == 0.01 and RunConfig().inference.eps is None  # None: the checkpoint's calibration
    assert cfg.episodes == 1


def test_run_verb_records_an_autonomous_episode(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", tiny_model())
    res = runner.invoke(app, [
        "run", "--policy", str(ckpt), "--operator", "none", "--episodes", "1", "--repo", str(tmp_path / "repo"),
        "--no-display", "--set", "rollout.max_duration_s=0.5", "--set", "rollout.record_size=[32, 32]",
        "--set", "inference.k=4", "--set", "inference.help_enabled=false",
    ])
    assert res.exit_code == 0, res.output
    assert "episode 0: success=False failure=timeout takeovers=0" in res.output
    rows = Repository(tmp_path / "repo").episodes()
    assert len(rows) == 1 and rows[0].source == "autonomous" and rows[0].length >= 15


def test_run_refuses_unsupervised_real_arm(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", tiny_model())
    res = runner.invoke(app, ["run", "--policy", str(ckpt), "--robot", "ur3", "--operator", "none"])
    assert res.exit_code == 1 and "--operator vive or keyboard" in res.output


def test_sap_verb_rejects_bad_settings(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", tiny_model())
    res = runner.invoke(app, ["sap", "--policy", str(ckpt), "--repo", str(tmp_path / "repo"), "--rounds", "0"])
    assert res.exit_code == 1 and "rounds" in res.output

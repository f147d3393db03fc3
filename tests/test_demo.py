"""The demo pipeline end to end at a tiny size: every stage runs and writes its outputs."""

import json
from pathlib import Path

from teleskill.config import apply_overrides
from teleskill.demo import DemoConfig, run_demo


def test_demo_pipeline_tiny(tmp_path):
    cfg = apply_overrides(DemoConfig(), [
        'tasks=["pick_place"]', "demos_per_task={pick_place=2}", "collect_workers=1", "image_size=32", "max_episode_s=20.0", "trial_max_s=1.5",
        "train_steps={pick_place=4}", "train.val_every=2", "train.log_every=2", "train.batch_size=8", "train.threads=1",
        "train.model.image_size=[32, 32]", "eval_trials=1", "sap_rollouts=1", "sap_finetune_steps=2",
        "video=true",
    ])
    results = run_demo(cfg, tmp_path / "run")
    out = tmp_path / "run"
    saved = json.loads((out / "results.json").read_text())
    assert saved["tasks"]["pick_place"]["csi_on"]["summary"]["trials"] == 1
    assert set(saved["tasks"]["pick_place"]) >= {"collect", "train", "calibration", "csi_on", "csi_off", "after_sap"}
    assert len(saved["sap"]) == 1 and saved["sap"][0]["rollouts"] == 1
    assert (out / "report.html").stat().st_size > 1000
    assert (out / "checkpoints" / "pick_place" / "final" / "model.safetensors").exists()
    # the round's policy is evaluated on its own calibrated eps, like the first one: a fine-tuned policy on a new
    # calibration, a kept one (no rollout needed a correction) on the calibration its CSI-on arm ran on
    cal = json.loads((Path(saved["sap"][-1]["checkpoint"]) / "calibration.json").read_text())
    assert cal["eps"] == saved["tasks"]["pick_place"]["after_sap_calibration"]["eps"] > 0
    if Path(saved["sap"][-1]["checkpoint"]).resolve() == Path(saved["tasks"]["pick_place"]["train"]["checkpoint"]).resolve():
        assert saved["tasks"]["pick_place"]["after_sap_calibration"] == saved["tasks"]["pick_place"]["calibration"]
    assert results["wall_s"] > 0
    rows = {r["arm"]: r for r in json.loads((out / "summary.json").read_text())}
    assert rows["csi_off"]["slowdown_net_of_off"] is None and "slowdown_net_of_off" in rows["csi_on"]
    # demonstrations record the policy camera only (record_cameras adds others)
    from teleskill.data.repository import Repository

    with Repository(out / "repository") as repo:
        recorded = [set(e.cameras) for e in repo.episodes(task="pick_place", source="scripted")]
    assert recorded and all(c == {"wrist"} for c in recorded), recorded


def test_a_task_done_training_first_is_evaluated_while_the_other_trains(tmp_path):
    """Two tasks side by side: pick-and-place (2 steps) ends long before pouring (300 steps), so it is calibrated
    and evaluated on the core its training freed; pouring after its training, as before."""
    cfg = apply_overrides(DemoConfig(), [
        'tasks=["pick_place", "pouring"]', "demos_per_task={pick_place=1, pouring=1}", "collect_workers=2",
        "image_size=32", "max_episode_s=20.0", "trial_max_s=1.0", "train_steps={pick_place=2, pouring=300}",
        "encoder_pretrain_steps={pouring=2}", "prior_heads={}", "train.val_every=100", "train.log_every=100",
        "train.batch_size=8", "train.threads=1", "train.model.image_size=[32, 32]", "eval_trials=1", "sap_rollouts=1",
        "sap_finetune_steps=2",
    ])
    saved = run_demo(cfg, tmp_path / "run")
    tasks = saved["tasks"]
    assert tasks["pick_place"]["train"]["evaluated_during_train"] is True
    assert tasks["pouring"]["train"]["evaluated_during_train"] is False
    for task in ("pick_place", "pouring"):
        assert tasks[task]["calibration"]["eps"] > 0
        for arm in ("csi_on", "csi_off"):
            assert tasks[task][arm]["summary"]["trials"] == 1
            assert (tmp_path / "run" / tasks[task][arm]["result_file"]).exists()
    cal = json.loads((Path(tasks["pick_place"]["train"]["checkpoint"]) / "calibration.json").read_text())
    assert cal["eps"] == tasks["pick_place"]["calibration"]["eps"]


def test_demo_refuses_unknown_record_camera():
    import pytest

    from teleskill.errors import ConfigError

    assert DemoConfig(record_cameras=["front"]).cameras_recorded("pick_place") == ("wrist", "front")
    assert DemoConfig(record_cameras=["front"]).cameras_recorded("pouring") == ("front",)
    with pytest.raises(ConfigError, match="record_cameras"):
        DemoConfig(record_cameras=["ceiling"]).check()


def test_tasks_train_side_by_side_exactly_as_one_after_the_other(tmp_path):
    """Two tasks train in two spawned processes when two workers are free; the weights are those of training them
    one after the other in this process."""
    import dataclasses

    import torch
    from rich.console import Console

    from teleskill.demo import _train_all
    from teleskill.skills.checkpoint import load_checkpoint
    from teleskill.skills.config import HSNConfig, TrainConfig
    from teleskill.skills.synthetic import SyntheticSkillDataset

    data = SyntheticSkillDataset(episodes=4, steps=16, horizon=5, image_size=(16, 16), seed=0)
    tiny = HSNConfig(horizon=5, nz=4, image_size=(16, 16), feature_dim=16, prior_hidden=32, decoder_hidden=32,
                     encoder_rnn_hidden=32)
    base = TrainConfig(model=tiny, lr=2e-3, batch_size=16, steps=6, val_every=3, log_every=3, device="cpu", threads=1)
    jobs = {"a": base, "b": dataclasses.replace(base, seed=1, model=dataclasses.replace(tiny, encoder_frozen=True))}
    quiet = Console(quiet=True)
    par, _ = _train_all(jobs, data, tmp_path / "par", DemoConfig(collect_workers=2), quiet, evaluate_early=False)
    seq, _ = _train_all(jobs, data, tmp_path / "seq", DemoConfig(collect_workers=1), quiet)
    assert set(par) == set(seq) == {"a", "b"}
    for task in jobs:
        assert par[task].steps == seq[task].steps == 6
        mp, _ = load_checkpoint(par[task].checkpoint)
        ms, _ = load_checkpoint(seq[task].checkpoint)
        for k, v in mp.state_dict().items():
            assert torch.equal(v, ms.state_dict()[k]), (task, k)


def test_precision_note_says_what_auto_resolves_to(monkeypatch):
    import torch

    from teleskill.demo import precision_note

    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    assert "fp32" in precision_note("cpu") and "no bfloat16" in precision_note("cpu")
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: True, raising=False)
    assert "bfloat16 autocast" in precision_note("cpu")

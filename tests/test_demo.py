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
    # the round's policy (fine-tuned, or kept when no rollout needed a correction) is evaluated on its own
    # calibrated eps, like the first one
    cal = json.loads((Path(saved["sap"][-1]["checkpoint"]) / "calibration.json").read_text())
    assert cal["eps"] == saved["tasks"]["pick_place"]["after_sap_calibration"]["eps"] > 0
    assert results["wall_s"] > 0

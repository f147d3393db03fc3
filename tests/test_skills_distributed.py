"""DDP: 2 gloo processes on the CPU train to the same losses as one process on the same data.

The test launches this file under ``torch.distributed.run``; the ``__main__`` block is the worker.
Dropout, augmentation and posterior sampling are off so both runs are deterministic.
"""

import csv
import os
import socket
import subprocess
import sys
from pathlib import Path

from teleskill.skills.config import AugmentConfig, HSNConfig, TrainConfig
from teleskill.skills.synthetic import SyntheticSkillDataset


def _setup() -> tuple[TrainConfig, SyntheticSkillDataset]:
    model = HSNConfig(
        horizon=4, nz=3, image_size=(16, 16), feature_dim=8, prior_hidden=16, decoder_hidden=16,
        encoder_rnn_hidden=16, prior_dropout=0.0,
    )
    cfg = TrainConfig(
        model=model, augment=AugmentConfig(enabled=False), posterior_sample=False, lr=3e-3, batch_size=8,
        steps=6, val_fraction=0.0, log_every=1, device="cpu", threads=1,
    )
    return cfg, SyntheticSkillDataset(episodes=4, steps=16, horizon=4, image_size=(16, 16), seed=2)


def _losses(out: Path) -> list[float]:
    with open(out / "metrics.csv") as f:
        return [float(r["loss"]) for r in csv.DictReader(f) if r["split"] == "train"]


def test_ddp_gloo_two_processes_matches_one(tmp_path):
    from teleskill.skills.train import train

    cfg, data = _setup()
    single = train(cfg, data, tmp_path / "single", progress=False)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK")}
    env["OMP_NUM_THREADS"] = "1"
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
        "--master_port", str(port), __file__, str(tmp_path / "ddp"),
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "ddp" / "final" / "model.safetensors").exists()
    a, b = _losses(tmp_path / "single"), _losses(tmp_path / "ddp")
    assert len(a) == len(b) == single.steps == 6
    for x, y in zip(a, b, strict=True):
        assert abs(x - y) <= 1e-4 * max(1.0, abs(x)), (a, b)
    assert a[-1] != a[0]  # it trained


if __name__ == "__main__":
    from teleskill.skills.train import train

    cfg, data = _setup()
    res = train(cfg, data, sys.argv[1], progress=False)
    assert res.steps == cfg.steps

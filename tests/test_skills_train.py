"""Training: the loss decreases on a tiny generated dataset; logs; resume continues exactly; fine-tuning."""

import csv
import struct
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from teleskill.errors import ConfigError
from teleskill.skills.checkpoint import load_checkpoint
from teleskill.skills.config import AugmentConfig, HSNConfig, TrainConfig, demo_config
from teleskill.skills.synthetic import SyntheticSkillDataset
from teleskill.skills.train import learning_rate, split_items, train

TINY = HSNConfig(
    horizon=5, nz=4, image_size=(16, 16), feature_dim=16, prior_hidden=32, decoder_hidden=32, encoder_rnn_hidden=32
)


@pytest.fixture(scope="module")
def data():
    return SyntheticSkillDataset(episodes=6, steps=24, horizon=5, image_size=(16, 16), seed=0)


def _cfg(**kw) -> TrainConfig:
    base = dict(model=TINY, lr=2e-3, batch_size=16, steps=60, val_every=30, log_every=10, device="cpu", threads=1)
    return TrainConfig(**{**base, **kw})


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def read_scalars(path):
    """``[(step, tag, value)]`` of a TensorBoard event file: TFRecord frames (``uint64 length, uint32 crc, data,
    uint32 crc``) of ``Event`` protocol buffers, parsed with tensorboardX's generated classes."""
    from tensorboardX.proto.event_pb2 import Event

    data, out, i = Path(path).read_bytes(), [], 0
    while i < len(data):
        (n,) = struct.unpack_from("<Q", data, i)
        event = Event.FromString(data[i + 12 : i + 12 + n])
        out += [(event.step, v.tag, v.simple_value) for v in event.summary.value]
        i += 12 + n + 4
    return out


def test_loss_decreases_and_logs(tmp_path, data):
    res = train(_cfg(lr=1e-2, steps=100, val_every=50), data, tmp_path, progress=False)
    assert res.steps == 100 and (tmp_path / "final" / "model.safetensors").exists()
    rows = [r for r in _rows(tmp_path / "metrics.csv") if r["split"] == "train"]
    first, last = float(rows[0]["recon"]), float(rows[-1]["recon"])
    assert last < 0.6 * first, (first, last)
    assert {"val/loss", "val/prior_recon", "train/prior", "samples_per_s"} <= set(res.metrics)
    tags = {t for _, t, _ in read_scalars(next((tmp_path / "tb").iterdir()))}
    assert {"train/recon", "train/kl", "train/prior", "val/loss"} <= tags
    model, meta = load_checkpoint(res.checkpoint)
    assert meta["extra"]["step"] == 100 and meta["extra"]["episodes"]["val"] == 1
    # statistics come from the data: normalised training states are centred
    s = torch.stack([data[i]["state"] for i in range(len(data))])
    assert model.normalizer.normalize_state(s)[:, 6].abs().mean() < 2.0


def test_resume_continues_the_step_count_exactly(tmp_path, data):
    cfg = _cfg(steps=8, ckpt_every=3, val_fraction=0.0, log_every=1, lr_schedule="cosine")
    full = train(cfg, data, tmp_path / "full", progress=False)
    part = train(cfg, data, tmp_path / "resumed", resume=tmp_path / "full" / "checkpoints" / "step_0000003", progress=False)
    assert part.steps == full.steps == 8
    steps = [int(r["step"]) for r in _rows(tmp_path / "resumed" / "metrics.csv")]
    assert steps == [4, 5, 6, 7, 8]
    a, _ = load_checkpoint(full.checkpoint)
    b, _ = load_checkpoint(part.checkpoint)
    for (k, x), y in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.allclose(x, y, atol=1e-6), k


def test_cosine_schedule_decays_from_lr_to_the_floor_and_is_logged(tmp_path, data):
    cfg = _cfg(lr=1e-2, lr_schedule="cosine", lr_min_ratio=0.1)
    assert learning_rate(cfg, 0, 100) == pytest.approx(1e-2)
    assert learning_rate(cfg, 50, 100) == pytest.approx(0.55e-2)
    assert learning_rate(cfg, 100, 100) == pytest.approx(1e-3)
    rates = [learning_rate(cfg, s, 100) for s in range(101)]
    assert all(a >= b for a, b in zip(rates, rates[1:], strict=False))
    assert learning_rate(_cfg(lr=1e-2), 70, 100) == 1e-2  # constant
    run = _cfg(steps=20, log_every=5, val_fraction=0.0, lr=1e-2, lr_schedule="cosine")
    train(run, data, tmp_path, progress=False)
    logged = [float(r["lr"]) for r in _rows(tmp_path / "metrics.csv") if r["split"] == "train"]
    assert logged == pytest.approx([learning_rate(run, s - 1, 20) for s in (5, 10, 15, 20)])
    with pytest.raises(ConfigError, match="lr_schedule"):
        train(_cfg(lr_schedule="step"), data, tmp_path / "bad", progress=False)


def test_init_fine_tunes_and_keeps_the_normalizer(tmp_path, data):
    base = train(_cfg(steps=5, val_fraction=0.0), data, tmp_path / "a", progress=False)
    other = SyntheticSkillDataset(episodes=3, steps=24, horizon=5, image_size=(16, 16), seed=5)
    tuned = train(_cfg(steps=4, val_fraction=0.0), other, tmp_path / "b", init=base.checkpoint, progress=False)
    a, _ = load_checkpoint(base.checkpoint)
    b, meta = load_checkpoint(tuned.checkpoint)
    assert tuned.steps == 4 and meta["extra"]["normalizer_source"] == "init"
    assert torch.equal(a.normalizer.state_mean, b.normalizer.state_mean)
    assert not torch.equal(a.decoder.net[0].weight, b.decoder.net[0].weight)
    with pytest.raises(ConfigError):
        train(_cfg(), data, tmp_path / "c", init=base.checkpoint, resume=base.checkpoint)


def test_frozen_encoder_trains_on_cached_features(tmp_path, data):
    model = HSNConfig(**{**TINY.__dict__, "encoder_frozen": True})
    res = train(_cfg(model=model, steps=20, augment=AugmentConfig(enabled=True)), data, tmp_path, progress=False)
    m, _ = load_checkpoint(res.checkpoint)
    torch.manual_seed(0)  # the run's seed: the same initial encoder
    untouched = type(m)(model).image_encoder.state_dict()
    assert res.steps == 20 and m.cfg.encoder_frozen
    for k, v in m.image_encoder.state_dict().items():
        assert torch.equal(v, untouched[k]), k


def test_an_encoder_trained_end_to_end_can_go_on_frozen_and_a_frozen_one_stays_frozen(tmp_path, data):
    warm = train(_cfg(steps=5, val_fraction=0.0), data, tmp_path / "warm", progress=False)
    before, _ = load_checkpoint(warm.checkpoint)
    frozen_cfg = HSNConfig(**{**TINY.__dict__, "encoder_frozen": True})
    res = train(_cfg(model=frozen_cfg, steps=6, val_fraction=0.0), data, tmp_path / "frozen", init=warm.checkpoint,
                progress=False)
    after, _ = load_checkpoint(res.checkpoint)
    assert after.cfg.encoder_frozen
    for k, v in after.image_encoder.state_dict().items():
        assert torch.equal(v, before.image_encoder.state_dict()[k]), k
    assert not all(torch.equal(v, before.skill_prior.state_dict()[k]) for k, v in after.skill_prior.state_dict().items())
    again = train(_cfg(steps=3, val_fraction=0.0), data, tmp_path / "again", init=res.checkpoint, progress=False)
    assert load_checkpoint(again.checkpoint)[0].cfg.encoder_frozen


def test_split_holds_out_whole_episodes():
    import numpy as np

    eps = np.repeat(np.arange(10), 5)
    tr, va = split_items(eps, 0.2, seed=0)
    assert len(va) == 10 and not set(eps[tr]) & set(eps[va])
    assert len(split_items(eps, 0.0, 0)[1]) == 0


def test_cli_train_verb_registered_and_reports_errors(tmp_path):
    from teleskill.cli import app

    r = CliRunner().invoke(app, ["train", "--help"])
    assert r.exit_code == 0 and "--resume" in r.output and "--init" in r.output
    r = CliRunner().invoke(app, ["train", "--repo", str(tmp_path / "none"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "does not exist" in r.output
    r = CliRunner().invoke(app, ["train", "--repo", str(tmp_path), "--out", str(tmp_path / "o"), "--set", "nope=1"])
    assert r.exit_code == 2 and "unknown key" in r.output
    assert demo_config().steps > 0


def test_cli_trains_from_a_repository(tmp_path):
    import json

    from teleskill.cli import app
    from teleskill.data.repository import Repository
    from teleskill.data.synthetic import synthetic_steps

    repo = Repository(tmp_path / "repo")
    for seed in range(3):
        w = repo.begin_episode("pouring", "teleop", seed=seed)
        for st in synthetic_steps(20, height=24, width=24, seed=seed, t0=1000.0 + 100 * seed):
            w.append(st)
        w.save(success=True)
    repo.close()
    sets = ["model.image_size=[16, 16]", "model.horizon=5", "model.feature_dim=8", "model.prior_hidden=16",
            "model.decoder_hidden=16", "model.encoder_rnn_hidden=16", "steps=3", "batch_size=8", "threads=1",
            "device=\"cpu\""]
    args = ["train", "--repo", str(tmp_path / "repo"), "--out", str(tmp_path / "out"), "--task", "pouring", "--quiet"]
    r = CliRunner().invoke(app, [*args, *[x for s in sets for x in ("--set", s)]])
    assert r.exit_code == 0, r.output
    report = json.loads(r.output.strip().splitlines()[-1])
    assert report["steps"] == 3
    model, meta = load_checkpoint(report["checkpoint"])
    assert meta["extra"]["episodes"] == {"train": 2, "val": 1}
    assert model.cfg.image_size == (16, 16)
    assert (tmp_path / "repo" / "cache").is_dir()
    with Repository(tmp_path / "repo", create=False) as repo:
        rows = sorted(repo.episodes(task="pouring"), key=lambda row: row.id)
    # the checkpoint names the episodes it saw, so the novelty models fitted beside it later see the same ones
    assert meta["extra"]["trained_on"] == sorted(row.sha256[:16] for row in rows)
    r = CliRunner().invoke(app, [*args[:4], str(tmp_path / "out2"), *args[5:],
                                 *[x for s in [*sets, "max_episodes=2"] for x in ("--set", s)]])
    assert r.exit_code == 0, r.output
    _, meta2 = load_checkpoint(json.loads(r.output.strip().splitlines()[-1])["checkpoint"])
    assert meta2["extra"]["trained_on"] == sorted(row.sha256[:16] for row in rows[:2])
    # a fine-tune on new corrections alone has still seen the episodes its init was trained on
    repo = Repository(tmp_path / "repo", create=False)
    for seed in (7, 8):
        w = repo.begin_episode("pouring", "correction", seed=seed)
        for st in synthetic_steps(20, height=24, width=24, seed=seed, t0=2000.0 + 100 * seed):
            w.append(st)
        w.save(success=True)
    new_rows = [row for row in repo.episodes(task="pouring") if row.source == "correction"]
    repo.close()
    r = CliRunner().invoke(app, [*args[:4], str(tmp_path / "out3"), *args[5:], "--init", str(tmp_path / "out2" / "final"),
                                 *[x for s in [*sets, 'sources=["correction"]'] for x in ("--set", s)]])
    assert r.exit_code == 0, r.output
    _, meta3 = load_checkpoint(json.loads(r.output.strip().splitlines()[-1])["checkpoint"])
    assert meta3["extra"]["trained_on"] == sorted([*meta2["extra"]["trained_on"], *(row.sha256[:16] for row in new_rows)])


def test_demo_toml_matches_the_demo_preset():
    from pathlib import Path

    from teleskill.config import load_config

    path = Path(__file__).resolve().parents[1] / "configs" / "train_demo.toml"
    assert load_config(TrainConfig, path) == demo_config()


def test_correction_share_repeats_the_correction_windows(tmp_path):
    from teleskill.data import Repository
    from teleskill.data.dataset import SkillDataset
    from teleskill.data.synthetic import synthetic_steps

    repo = Repository(tmp_path / "repo")
    for n, src, actor in ((30, "teleop", "operator"), (30, "teleop", "operator"), (6, "correction", "correction")):
        with repo.begin_episode("pouring", src) as w:
            for s in synthetic_steps(n, height=16, width=16, cameras=("front",), actor=actor, seed=n + len(src)):
                w.append(s)
            w.save(True)
    ds = SkillDataset(repo, horizon=5, image_size=(16, 16), camera="front")
    plain = train(_cfg(steps=2, val_fraction=0.0), ds, tmp_path / "plain", progress=False)
    heavy = train(_cfg(steps=2, val_fraction=0.0, correction_share=0.5), ds, tmp_path / "heavy", progress=False)
    items = [load_checkpoint(r.checkpoint)[1]["extra"]["items"] for r in (plain, heavy)]
    assert items[0] == {"train": 66, "unique_train": 66, "val": 0}
    assert items[1] == {"train": 60 + 6 * 10, "unique_train": 66, "val": 0}  # k = round(0.5 * 60 / (0.5 * 6))
    with pytest.raises(ConfigError, match="correction_share"):
        train(_cfg(steps=1, correction_share=0.5), SyntheticSkillDataset(episodes=2, steps=10, horizon=5,
                                                                        image_size=(16, 16)), tmp_path / "x")


def test_bf16_precision_trains_the_encoder_under_autocast_and_saves_float32(tmp_path, data, monkeypatch):
    """``precision="bf16"``: the encoder's training passes run in bfloat16 (what it saw is recorded here), the
    validation passes and the saved weights in float32, and the loss still falls."""
    from teleskill.skills.conv_encoder import ConvEncoder

    seen: list[torch.dtype] = []
    forward = ConvEncoder.forward

    def spy(self, x):
        seen.append(self.net[0](x[:1]).dtype)  # the first convolution's output dtype in this pass
        return forward(self, x)

    monkeypatch.setattr(ConvEncoder, "forward", spy)
    res = train(_cfg(precision="bf16", steps=40, val_every=20), data, tmp_path / "bf16", progress=False)
    assert torch.bfloat16 in seen and torch.float32 in seen  # training passes bf16, validation fp32
    model, meta = load_checkpoint(res.checkpoint)
    assert model.encoder_autocast is None and meta["extra"]["precision"] == "bf16"
    assert all(p.dtype == torch.float32 for p in model.parameters())
    rows = [r for r in _rows(tmp_path / "bf16" / "metrics.csv") if r["split"] == "train"]
    assert float(rows[-1]["loss"]) < float(rows[0]["loss"])
    fp32 = train(_cfg(steps=40, val_every=20), data, tmp_path / "fp32", progress=False)
    m32, _ = load_checkpoint(fp32.checkpoint)
    w16 = model.image_encoder.net[0].weight
    assert not torch.equal(w16, m32.image_encoder.net[0].weight)  # the precision changed the run


def test_auto_precision_is_bf16_only_where_the_cpu_computes_it(monkeypatch):
    from teleskill.skills.train import resolve_precision

    cpu = torch.device("cpu")
    assert resolve_precision("fp32", cpu) == "fp32" and resolve_precision("bf16", cpu) == "bf16"
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: True)
    assert resolve_precision("auto", cpu) == "bf16"
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    assert resolve_precision("auto", cpu) == "fp32"
    with pytest.raises(ConfigError):
        TrainConfig(precision="fp16")


def test_a_task_filter_of_several_tasks_trains_on_exactly_their_episodes(tmp_path):
    from teleskill.data.repository import Repository
    from teleskill.data.synthetic import synthetic_steps
    from teleskill.skills.hsn import HSN
    from teleskill.skills.train import _open_dataset

    repo = Repository(tmp_path / "repo")
    for seed, task in enumerate(("pouring", "pick_place", "multi_skill", "pouring")):
        w = repo.begin_episode(task, "teleop", seed=seed)
        for st in synthetic_steps(12, height=16, width=16, cameras=("front",), seed=seed, t0=1000.0 + 100 * seed):
            w.append(st)
        w.save(success=True)
    repo.close()
    model = HSN(HSNConfig(horizon=5, image_size=(16, 16)))
    for task, n in (("pouring+pick_place", 3), ("pouring", 2), ("all", 4), ("multi_skill+pick_place", 2)):
        ds = _open_dataset(tmp_path / "repo", _cfg(task=task, camera="front"), model)
        assert len(ds.rows) == n and (task == "all" or {r.task for r in ds.rows} == set(task.split("+"))), task

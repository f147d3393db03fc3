"""Checkpoints: identical outputs after a round trip; tampered or mismatched files are refused."""

import json

import numpy as np
import pytest
import torch

from teleskill.errors import CheckpointError
from teleskill.skills.checkpoint import load_checkpoint, save_checkpoint
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN

TINY = HSNConfig(
    horizon=4, nz=3, image_size=(16, 16), feature_dim=8, prior_hidden=16, decoder_hidden=16, encoder_rnn_hidden=16
)


def _model() -> HSN:
    torch.manual_seed(1)
    m = HSN(TINY)
    rng = np.random.default_rng(0)
    m.normalizer.set_stats(rng.normal(size=16), rng.uniform(0.5, 2, 16), rng.normal(size=9), rng.uniform(0.5, 2, 9))
    return m.eval()


def _outputs(m: HSN):
    g = torch.Generator().manual_seed(0)
    img = torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8, generator=g)
    state = m.normalizer.normalize_state(torch.randn(2, 16, generator=g))
    feat = m.encode_image(img)
    masks = m.sample_dropout_masks(5, 2, generator=g)
    return [feat, *m.prior(feat, state), *m.prior_mc(feat, state, 5, masks=masks), m.decode(torch.ones(2, 3))]


def test_round_trip_gives_identical_outputs(tmp_path):
    m = _model()
    d = save_checkpoint(tmp_path / "ck", m, extra={"step": 7})
    m2, meta = load_checkpoint(d)
    assert meta["extra"]["step"] == 7 and meta["hsn_config"]["nz"] == 3
    assert m2.cfg == m.cfg and not m2.training
    with torch.no_grad():
        for a, b in zip(_outputs(m), _outputs(m2), strict=True):
            assert torch.equal(a, b)
    assert torch.equal(m2.normalizer.action_std, m.normalizer.action_std)
    assert not (d / "model.safetensors").read_bytes().startswith(b"\x80")  # not a pickle


def test_tampered_weights_are_refused(tmp_path):
    d = save_checkpoint(tmp_path / "ck", _model())
    raw = bytearray((d / "model.safetensors").read_bytes())
    raw[-1] ^= 0xFF
    (d / "model.safetensors").write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="sha256"):
        load_checkpoint(d)


def test_config_mismatch_is_refused(tmp_path):
    d = save_checkpoint(tmp_path / "ck", _model())
    meta = json.loads((d / "config.json").read_text())
    meta["hsn_config"]["nz"] = 5
    (d / "config.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="does not match the architecture"):
        load_checkpoint(d)
    meta["hsn_config"]["nz"] = 3
    meta["hsn_config"]["bogus"] = 1
    (d / "config.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="invalid hsn_config"):
        load_checkpoint(d)


def test_missing_or_foreign_checkpoint_is_refused(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nothing")
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_checkpoint(tmp_path / "x")

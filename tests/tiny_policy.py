"""A tiny untrained HSN checkpoint for tests that need a policy to run, not to succeed."""

from pathlib import Path

from teleskill.skills.checkpoint import save_checkpoint
from teleskill.skills.config import HSNConfig
from teleskill.skills.synthetic import untrained_model

TINY = HSNConfig(horizon=4, nz=6, image_size=(32, 32), feature_dim=8, prior_hidden=32, prior_layers=2,
                 decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16)


def save_tiny_checkpoint(folder: Path) -> str:
    """Seeded untrained TINY model, unit state statistics and 5 cm/s dpos scale, saved as ``folder/tiny``."""
    return str(save_checkpoint(Path(folder) / "tiny", untrained_model(TINY)))

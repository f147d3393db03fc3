"""HSN checkpoints: ``model.safetensors`` + ``config.json``; never pickle.

``config.json`` holds the :class:`HSNConfig`, the normaliser statistics, the sha256 of
``model.safetensors``, the software version, the observation the model was trained on (``observation``:
camera, image size, state layout, task; see :func:`observation_camera`) and caller ``extra`` data. Loading refuses (CheckpointError)
a weights file whose sha256 differs, or whose tensors do not match the model the config describes.

Training state for ``--resume`` is stored beside it: ``optimizer.safetensors`` (tensors) and
``trainer.json`` (step, epoch, optimiser hyper-parameters).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from teleskill import __version__
from teleskill.config import from_dict, to_dict
from teleskill.errors import CheckpointError, ConfigError
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN

FORMAT = "teleskill-hsn"
FORMAT_VERSION = 1
WEIGHTS = "model.safetensors"
CONFIG = "config.json"
OPTIMIZER = "optimizer.safetensors"
TRAINER = "trainer.json"


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def observation_record(camera: str, task: str, cfg: HSNConfig) -> dict[str, Any]:
    """What a model sees: ``camera`` (recorded camera name), ``image_size`` (h, w) [px] its encoder gets,
    ``state_layout`` (:data:`teleskill.spaces.STATE_NAMES`) and the ``task`` filter it was trained on."""
    from teleskill.spaces import STATE_NAMES

    return {"camera": camera, "image_size": list(cfg.image_size), "state_layout": list(STATE_NAMES), "task": task}


def save_checkpoint(path_dir: str | Path, model: HSN, extra: dict[str, Any] | None = None,
                    observation: dict[str, Any] | None = None) -> Path:
    """Write ``model`` to directory ``path_dir`` (created) and return it.

    Args:
        path_dir: checkpoint directory.
        model: the HSN (a DDP wrapper's ``.module``).
        extra: JSON-serialisable data stored under ``"extra"`` (e.g. training step, metrics).
        observation: :func:`observation_record` of the training data (stored under ``"observation"``).
    """
    from safetensors.torch import save_file

    d = Path(path_dir)
    d.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    tmp = d / (WEIGHTS + ".tmp")
    save_file(state, str(tmp), metadata={"format": FORMAT})
    tmp.replace(d / WEIGHTS)
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "software_version": __version__,
        "hsn_config": to_dict(model.cfg),
        "normalizer": model.normalizer.stats(),
        "sha256": sha256_file(d / WEIGHTS),
        "observation": observation or {},
        "extra": extra or {},
    }
    _atomic_write_text(d / CONFIG, json.dumps(meta, indent=2))
    return d


def observation_camera(path_dir: str | Path, camera: str = "", allow_mismatch: bool = False) -> str:
    """The camera a policy should see: the checkpoint's own, or ``camera`` when it agrees.

    Args:
        path_dir: checkpoint directory.
        camera: the camera asked for; empty = the checkpoint's.
        allow_mismatch: accept a ``camera`` other than the checkpoint's (e.g. to measure the effect).

    Returns:
        The camera name. A checkpoint without an observation record (written before teleskill recorded it)
        gives its training config's camera, else ``camera`` or ``rear``.

    Raises:
        ConfigError: ``camera`` differs from the checkpoint's and ``allow_mismatch`` is False.
    """
    meta = read_meta(path_dir)
    trained = str(meta.get("observation", {}).get("camera")
                  or meta.get("extra", {}).get("train_config", {}).get("camera") or "")
    if not camera:
        return trained or "rear"
    if trained and camera != trained and not allow_mismatch:
        raise ConfigError(f"{path_dir} was trained on the {trained!r} camera, not {camera!r}: leave the camera "
                          f"unset to use {trained!r}, or allow the mismatch explicitly (--allow-camera-mismatch)")
    return camera


def read_meta(path_dir: str | Path) -> dict[str, Any]:
    """The parsed ``config.json`` of a checkpoint directory (CheckpointError if missing or malformed)."""
    p = Path(path_dir) / CONFIG
    if not p.is_file():
        raise CheckpointError(f"{p} not found: give a checkpoint directory written by save_checkpoint / teleskill train")
    try:
        meta = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{p} is not valid JSON ({e}); the checkpoint is corrupt, retrain or restore it") from e
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{p} is not a teleskill HSN checkpoint (format {FORMAT!r} expected)")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{p} has format_version {meta.get('format_version')}, this teleskill reads {FORMAT_VERSION}"
        )
    return meta


def trained_on(meta: dict[str, Any]) -> list[str] | None:
    """The fingerprints of the episodes a checkpoint was trained on (:func:`teleskill.data.dataset.episode_fingerprints`)
    from its ``meta`` (:func:`read_meta`, :func:`load_checkpoint`), or None for a checkpoint that does not record them
    (written before teleskill did, or not trained on a repository)."""
    fp = meta.get("extra", {}).get("trained_on")
    return [str(f) for f in fp] if isinstance(fp, list) and fp else None


def load_checkpoint(path_dir: str | Path, map_location: str | torch.device = "cpu") -> tuple[HSN, dict[str, Any]]:
    """Load an HSN written by :func:`save_checkpoint`; returns ``(model in eval mode, meta dict)``.

    Raises:
        CheckpointError: missing files, sha256 mismatch (tampered or truncated weights), or weights
            that do not match the architecture in ``config.json``.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    d = Path(path_dir)
    meta = read_meta(d)
    wpath = d / WEIGHTS
    if not wpath.is_file():
        raise CheckpointError(f"{wpath} not found: the checkpoint is incomplete, retrain or restore it")
    digest = sha256_file(wpath)
    if digest != meta.get("sha256"):
        raise CheckpointError(
            f"{wpath} sha256 {digest[:12]}... differs from config.json ({str(meta.get('sha256'))[:12]}...): "
            "the weights were modified or truncated; refusing to load them. Restore the file or retrain."
        )
    try:
        cfg = from_dict(HSNConfig, meta["hsn_config"])
    except (ConfigError, KeyError, TypeError) as e:
        raise CheckpointError(f"{d / CONFIG}: invalid hsn_config ({e}); the checkpoint does not match this teleskill") from e
    try:
        state = load_file(str(wpath), device=str(map_location))
    except (SafetensorError, OSError) as e:
        raise CheckpointError(f"{wpath} is not a readable safetensors file ({e})") from e
    model = HSN(replace(cfg, pretrained_weights=""))  # the weights file already holds the encoder
    model.cfg = cfg
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    bad = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    if missing or unexpected or bad:
        raise CheckpointError(
            f"{wpath} does not match the architecture in {d / CONFIG}: missing {missing[:4]}, "
            f"unexpected {unexpected[:4]}, wrong shape {bad[:4]}. Use the config.json written with these weights."
        )
    model.load_state_dict(state)
    stats = model.normalizer.stats()
    for k, v in meta.get("normalizer", {}).items():
        if k not in stats or not torch.allclose(torch.tensor(stats[k]), torch.tensor(v), rtol=1e-5, atol=1e-7):
            raise CheckpointError(f"{d / CONFIG}: normalizer {k!r} differs from the weights file; the checkpoint is inconsistent")
    model.to(map_location)
    model.eval()
    return model, meta


def save_training_state(
    path_dir: str | Path,
    optimizer: torch.optim.Optimizer,
    trainer: dict[str, Any],
    rng_state: torch.Tensor | None = None,
) -> None:
    """Write the optimiser state (tensors to safetensors, the rest to JSON), ``trainer`` (step, epoch,
    batch...) and optionally torch's CPU RNG state (uint8 tensor, for an exact resume)."""
    from safetensors.torch import save_file

    d = Path(path_dir)
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for idx, st in sd["state"].items():
        for key, val in st.items():
            if isinstance(val, torch.Tensor):
                tensors[f"{idx}.{key}"] = val.detach().cpu().contiguous()
            else:
                scalars.setdefault(str(idx), {})[key] = val
    if rng_state is not None:
        tensors["rng.cpu"] = rng_state.clone()
    save_file(tensors, str(d / OPTIMIZER))
    doc = {
        "trainer": trainer,
        "param_groups": sd["param_groups"],
        "scalars": scalars,
        "optimizer_sha256": sha256_file(d / OPTIMIZER),
        "optimizer": type(optimizer).__name__,
    }
    _atomic_write_text(d / TRAINER, json.dumps(doc, indent=2, default=list))


def load_training_state(
    path_dir: str | Path, optimizer: torch.optim.Optimizer
) -> tuple[dict[str, Any], torch.Tensor | None]:
    """Restore ``optimizer`` from :func:`save_training_state` files; returns ``(trainer dict, RNG state or None)``."""
    from safetensors.torch import load_file

    d = Path(path_dir)
    p, o = d / TRAINER, d / OPTIMIZER
    if not p.is_file() or not o.is_file():
        raise CheckpointError(
            f"{d} has no training state ({TRAINER}, {OPTIMIZER}); resume needs a checkpoint written during "
            "training (use --init to fine-tune from a model-only checkpoint)"
        )
    doc = json.loads(p.read_text())
    if sha256_file(o) != doc.get("optimizer_sha256"):
        raise CheckpointError(f"{o} sha256 differs from {p}: the optimizer state was modified; refusing to resume")
    if doc.get("optimizer") != type(optimizer).__name__:
        raise CheckpointError(f"{d} holds {doc.get('optimizer')} state, this run uses {type(optimizer).__name__}")
    flat = load_file(str(o))
    rng = flat.pop("rng.cpu", None)
    state: dict[int, dict[str, Any]] = {}
    for name, val in flat.items():
        idx, key = name.split(".", 1)
        state.setdefault(int(idx), {})[key] = val
    for idx, sc in doc["scalars"].items():
        state.setdefault(int(idx), {}).update(sc)
    groups = doc["param_groups"]
    for g in groups:
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
    try:
        optimizer.load_state_dict({"state": state, "param_groups": groups})
    except (ValueError, KeyError) as e:
        raise CheckpointError(f"{d}: optimizer state does not fit this model ({e}); resume with the same config") from e
    return doc["trainer"], rng

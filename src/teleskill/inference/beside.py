"""Models stored beside a policy checkpoint (RND, the state kNN): one loader with their integrity checks.

Each is a safetensors file plus a JSON file holding the file's ``sha256`` and the ``policy_sha256`` of the weights it
was made for; a mismatch of either is refused, so a novelty model never scores another policy's states.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from teleskill.errors import CheckpointError


def save_beside(ckpt_dir: str | Path, meta_name: str, weights_name: str, tensors: dict, meta: dict) -> Path:
    """Write ``tensors`` as ``weights_name`` and ``meta`` plus the file's ``sha256`` as ``meta_name`` beside the
    checkpoint (``meta`` carries ``policy_sha256``); returns the JSON path."""
    from safetensors.torch import save_file

    from teleskill.skills.checkpoint import sha256_file

    d = Path(ckpt_dir)
    save_file({k: v.contiguous() for k, v in tensors.items()}, str(d / weights_name))
    (d / meta_name).write_text(json.dumps({**meta, "sha256": sha256_file(d / weights_name)}, indent=2))
    return d / meta_name


def load_beside(ckpt_dir: str | Path, meta_name: str, weights_name: str, build: Callable[[dict, dict], Any],
                policy_sha256: str = "", what: str = "novelty model") -> Any | None:
    """A model stored beside a checkpoint as ``weights_name`` (safetensors) + ``meta_name`` (JSON with the weights'
    ``sha256`` and the ``policy_sha256`` it was made for), built by ``build(meta, tensors)``; None when absent.

    Raises:
        CheckpointError: the files are corrupt, or were made for other policy weights.
    """
    from safetensors.torch import load_file

    from teleskill.skills.checkpoint import sha256_file

    d = Path(ckpt_dir)
    if not (d / meta_name).exists():
        return None
    try:
        meta = json.loads((d / meta_name).read_text())
        if sha256_file(d / weights_name) != meta["sha256"]:
            raise CheckpointError(f"{d / weights_name} does not match {d / meta_name}; re-run `teleskill novelty`")
        model = build(meta, load_file(str(d / weights_name)))
    except (OSError, KeyError, TypeError, ValueError, RuntimeError) as e:
        raise CheckpointError(f"{d / meta_name}: unreadable {what} ({e}); re-run `teleskill novelty`") from e
    if policy_sha256 and meta.get("policy_sha256") and meta["policy_sha256"] != policy_sha256:
        raise CheckpointError(f"{d / meta_name} was made for other policy weights; re-run `teleskill novelty`")
    return model

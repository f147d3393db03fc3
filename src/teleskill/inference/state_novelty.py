"""State novelty: distance of the robot's normalised state to the demonstrations' nearest states (measure ``state_knn``).

The score of a state is the mean Euclidean distance to its ``k`` nearest neighbours among the demonstrations'
human-controlled states, all normalised by the policy's own state statistics (``HSN.normalizer``, the same
units the prior sees). It needs no training and no image: it flags a robot in a state no demonstration
visited, the tell-tale of a grasp going wrong. Measured on pouring (tuning seeds, `docs/uncertainty.md`):
a bottle slipping out of the gripper shows first as a gripper opening below every demonstrated hold, some
0.5-1 s before the bottle drops, while the policy's image feature and prior barely move.

Files beside the checkpoint: ``state_knn.safetensors`` (the normalised states) and ``state_knn.json`` (``k``,
counts, the task filter, the sha256 of the policy weights it was made for; loading refuses other weights).
``teleskill novelty`` writes them beside the RND model.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from teleskill.config import Config, num
from teleskill.errors import DataError
from teleskill.spaces import STATE_DIM

_log = logging.getLogger(__name__)

STATE_KNN_WEIGHTS = "state_knn.safetensors"
STATE_KNN_META = "state_knn.json"


@dataclass
class StateKNNConfig(Config):
    """Attributes:
    k: neighbours averaged per score.
    max_states: demonstration states kept (an even stride over all of them when there are more).
    """

    k: int = num(5, ge=1, le=1000)
    max_states: int = num(50_000, ge=1, le=10_000_000)


class StateKNN:
    """k-nearest-neighbour distance to a fixed set of normalised states.

    Args:
        states_norm: (N, 16) normalised demonstration states, N >= 1, finite.
        k: neighbours averaged (at most N are used).
    """

    def __init__(self, states_norm: npt.ArrayLike, k: int = 5) -> None:
        s = np.asarray(states_norm, dtype=np.float64)
        if s.ndim != 2 or s.shape[0] < 1 or s.shape[1] != STATE_DIM or not np.isfinite(s).all():
            raise ValueError(f"states_norm must be finite (N >= 1, {STATE_DIM}), got shape {s.shape}")
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        self.states = s
        self.k = min(int(k), s.shape[0])
        self._tree = cKDTree(s)

    def score(self, state_norm: npt.ArrayLike) -> np.ndarray:
        """Mean distance (normalised units) to the k nearest demonstration states, per row of (B, 16) or (16,)
        -> (B,) (NaN for a non-finite row)."""
        x = np.atleast_2d(np.asarray(state_norm, dtype=np.float64))
        if x.shape[1] != STATE_DIM:
            raise ValueError(f"state must have {STATE_DIM} entries per row, got {x.shape}")
        out = np.full(x.shape[0], np.nan)
        ok = np.isfinite(x).all(axis=1)
        if ok.any():
            d, _ = self._tree.query(x[ok], k=self.k)
            out[ok] = np.asarray(d, dtype=np.float64).reshape(int(ok.sum()), -1).mean(axis=1)
        return out


def demonstration_states(repo_root: str | Path, task: str | None = None, max_states: int = 50_000) -> np.ndarray:
    """The raw states (N, 16) of every human-controlled tick of the repository's episodes (``task`` filter),
    thinned to at most ``max_states`` by an even stride. Failed episodes without a correction are left out, as
    training leaves them out (:func:`teleskill.data.dataset.failed_without_correction`): a dropped bottle is no
    state to call familiar.

    Raises:
        DataError: no such repository, no episodes, or no human-controlled ticks.
    """
    from teleskill.data.dataset import failed_without_correction
    from teleskill.data.repository import Repository

    with Repository(repo_root, create=False) as repo:
        rows = [r for r in repo.episodes(task=task) if not failed_without_correction(r)]
        if not rows:
            raise DataError(f"{repo_root} holds no usable episodes{f' of task {task!r}' if task else ''} (failed ones without "
                            "corrections are left out); record some first")
        parts = []
        for row in rows:
            ep = repo.load(row.id, cameras=[])
            keep = np.array([a != "robot" for a in ep.actor], dtype=bool)
            parts.append(np.asarray(ep.state, dtype=np.float64)[keep])
    states = np.concatenate(parts) if parts else np.zeros((0, STATE_DIM))
    if states.shape[0] == 0:
        raise DataError(f"{repo_root}: no human-controlled ticks to take states from")
    if states.shape[0] > max_states:
        states = states[np.linspace(0, states.shape[0] - 1, max_states).round().astype(int)]
    return states


def save_state_knn(ckpt_dir: str | Path, knn: StateKNN, cfg: StateKNNConfig, facts: dict, weights_sha256: str) -> Path:
    """Write ``state_knn.safetensors`` and ``state_knn.json`` beside the checkpoint; returns the JSON path."""
    import torch

    from teleskill.inference.beside import save_beside

    return save_beside(ckpt_dir, STATE_KNN_META, STATE_KNN_WEIGHTS,
                       {"states_norm": torch.as_tensor(knn.states, dtype=torch.float32)},
                       {"config": asdict(cfg), "facts": facts, "policy_sha256": weights_sha256})


def load_state_knn(ckpt_dir: str | Path, policy_sha256: str = "") -> StateKNN | None:
    """The state novelty model beside a checkpoint, or None when there is none.

    Raises:
        CheckpointError: the files are corrupt, or were made for other policy weights.
    """
    from teleskill.inference.beside import load_beside

    def build(meta: dict, tensors: dict) -> StateKNN:
        return StateKNN(tensors["states_norm"].double().numpy(), int(meta["config"]["k"]))

    return load_beside(ckpt_dir, STATE_KNN_META, STATE_KNN_WEIGHTS, build, policy_sha256, "state novelty model")


def fit_state_knn(ckpt_dir: str | Path, repo_root: str | Path, cfg: StateKNNConfig | None = None,
                  task: str | None = None) -> tuple[Path, dict]:
    """Take the demonstrations' states, normalise them with the policy's statistics and save the model beside
    the checkpoint; returns the JSON path and facts (``n_states``, ``k``, ``task``)."""
    from teleskill.skills.checkpoint import load_checkpoint

    cfg = cfg or StateKNNConfig()
    model, meta = load_checkpoint(ckpt_dir)
    raw = demonstration_states(repo_root, task, cfg.max_states)
    knn = StateKNN(np.asarray(model.normalizer.normalize_state(raw), dtype=np.float64), cfg.k)
    facts = {"n_states": int(raw.shape[0]), "k": knn.k, "task": task or ""}
    return save_state_knn(ckpt_dir, knn, cfg, facts, str(meta.get("sha256", ""))), facts


def fit_state_knn_or_warn(ckpt_dir: str | Path, repo_root: str | Path, task: str | None = None) -> dict | None:
    """:func:`fit_state_knn` for pipelines that train and calibrate a policy: a repository without usable
    episodes is logged as a warning (measure ``state_knn`` is then not logged) instead of stopping the pipeline.
    Returns the facts, or None."""
    try:
        return fit_state_knn(ckpt_dir, repo_root, task=task)[1]
    except DataError as e:
        _log.warning("no state kNN beside %s (measure state_knn is not logged): %s", ckpt_dir, e)
        return None

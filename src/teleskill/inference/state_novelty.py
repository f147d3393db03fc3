"""State novelty: distance of the robot's normalised state to the demonstrations' nearest states (measures
``state_knn``, ``grip_knn``, ``state_grip_knn``).

The score of a state is the mean Euclidean distance to its ``k`` nearest neighbours among the demonstrations'
human-controlled states, all normalised by the policy's own state statistics (``HSN.normalizer``, the same
units the prior sees). It needs no training and no image: it flags a robot in a state no demonstration
visited, the tell-tale of a grasp going wrong. Measured on pouring (tuning seeds, `docs/uncertainty.md`):
a bottle slipping out of the gripper shows first as a gripper opening below every demonstrated hold, some
0.5-1 s before the bottle drops, while the policy's image feature and prior barely move.

Three scores from the same demonstration states:

``state_knn``       the mean distance of the whole normalised state to its ``k`` nearest demonstration states;
``grip_knn``        the same for the gripper opening alone (its normalised column): the opening the fingers stop at
                    is the only sensor of the grasp, and in the whole state it is 1 of 16 dimensions;
``state_grip_knn``  the larger of the two, each in units of the largest novelty a *held-out demonstration* shows
                    (leave-one-episode-out: every demonstration state scored against the other episodes' states;
                    :func:`leave_one_episode_out_scales`), so neither needs a weight tuned on rollouts.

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
from teleskill.spaces import STATE_DIM, STATE_SLICES

_log = logging.getLogger(__name__)

STATE_KNN_WEIGHTS = "state_knn.safetensors"
STATE_KNN_META = "state_knn.json"
#: the gripper opening's column of the 16-d state.
GRIP_COLUMN = STATE_SLICES["gripper"]
#: a scale below this [normalised units] is taken as this (demonstrations that all hold the same opening)
MIN_SCALE = 1e-3


@dataclass
class StateKNNConfig(Config):
    """Attributes:
    k: neighbours averaged per score.
    max_states: demonstration states kept (an even stride over all of them when there are more).
    scale_quantile: the quantile of the held-out demonstrations' novelty that is one unit of ``state_grip_knn``
        (1.0 = their largest).
    """

    k: int = num(5, ge=1, le=1000)
    max_states: int = num(50_000, ge=1, le=10_000_000)
    scale_quantile: float = num(1.0, ge=0.5, le=1.0)


class StateKNN:
    """k-nearest-neighbour distance to a fixed set of normalised states.

    Args:
        states_norm: (N, 16) normalised demonstration states, N >= 1, finite.
        k: neighbours averaged (at most N are used).
        scales: (state, gripper) units of ``state_grip_knn`` [normalised units], from
            :func:`leave_one_episode_out_scales`; None = ``state_grip_knn`` is NaN (a single demonstration, or files
            written before it existed).
    """

    def __init__(self, states_norm: npt.ArrayLike, k: int = 5, scales: tuple[float, float] | None = None) -> None:
        s = np.asarray(states_norm, dtype=np.float64)
        if s.ndim != 2 or s.shape[0] < 1 or s.shape[1] != STATE_DIM or not np.isfinite(s).all():
            raise ValueError(f"states_norm must be finite (N >= 1, {STATE_DIM}), got shape {s.shape}")
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        if scales is not None and not (len(scales) == 2 and all(np.isfinite(v) and v > 0 for v in scales)):
            raise ValueError(f"scales must be two positive finite numbers (state, gripper), got {scales}")
        self.states = s
        self.k = min(int(k), s.shape[0])
        self.scales = None if scales is None else (float(scales[0]), float(scales[1]))
        self._tree = cKDTree(s)
        self._grip_tree = cKDTree(s[:, GRIP_COLUMN])

    def _rows(self, state_norm: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        x = np.atleast_2d(np.asarray(state_norm, dtype=np.float64))
        if x.shape[1] != STATE_DIM:
            raise ValueError(f"state must have {STATE_DIM} entries per row, got {x.shape}")
        return x, np.isfinite(x).all(axis=1)

    def _query(self, tree: cKDTree, x: np.ndarray, ok: np.ndarray) -> np.ndarray:
        out = np.full(x.shape[0], np.nan)
        if ok.any():
            d, _ = tree.query(x[ok], k=self.k)
            out[ok] = np.asarray(d, dtype=np.float64).reshape(int(ok.sum()), -1).mean(axis=1)
        return out

    def score(self, state_norm: npt.ArrayLike) -> np.ndarray:
        """Mean distance (normalised units) to the k nearest demonstration states, per row of (B, 16) or (16,)
        -> (B,) (NaN for a non-finite row)."""
        x, ok = self._rows(state_norm)
        return self._query(self._tree, x, ok)

    def score_grip(self, state_norm: npt.ArrayLike) -> np.ndarray:
        """The same for the gripper opening's column alone -> (B,)."""
        x, ok = self._rows(state_norm)
        return self._query(self._grip_tree, x[:, GRIP_COLUMN], ok)

    def scores(self, state_norm: npt.ArrayLike) -> dict[str, np.ndarray]:
        """``state_knn``, ``grip_knn`` and ``state_grip_knn`` (the larger of the first two over their scales; NaN
        without scales) per row -> name -> (B,)."""
        state, grip = self.score(state_norm), self.score_grip(state_norm)
        both = (np.maximum(state / self.scales[0], grip / self.scales[1]) if self.scales is not None
                else np.full_like(state, np.nan))
        return {"state_knn": state, "grip_knn": grip, "state_grip_knn": both}


def leave_one_episode_out_scales(states_norm: npt.ArrayLike, episode: npt.ArrayLike, k: int = 5,
                                 quantile: float = 1.0) -> tuple[float, float] | None:
    """How novel a demonstration is to the others: every state of every episode scored (``state_knn`` and
    ``grip_knn``, k neighbours) against the states of the *other* episodes; the ``quantile`` of those scores
    (1.0 = the largest), floored at :data:`MIN_SCALE`. None with fewer than two episodes.

    Args:
        states_norm: (N, 16) normalised states.
        episode: (N,) episode label of each state.
    """
    s = np.asarray(states_norm, dtype=np.float64)
    ep = np.asarray(episode)
    if ep.shape != (s.shape[0],):
        raise ValueError(f"episode must have one label per state ({s.shape[0]}), got shape {ep.shape}")
    labels = np.unique(ep)
    if labels.size < 2:
        return None
    state_scores, grip_scores = [], []
    for lab in labels:
        mine = ep == lab
        rest = StateKNN(s[~mine], k)
        state_scores.append(rest.score(s[mine]))
        grip_scores.append(rest.score_grip(s[mine]))
    q = float(quantile)
    return (max(float(np.quantile(np.concatenate(state_scores), q)), MIN_SCALE),
            max(float(np.quantile(np.concatenate(grip_scores), q)), MIN_SCALE))


def demonstration_states(repo_root: str | Path, task: str | None = None, max_states: int = 50_000) -> np.ndarray:
    """The raw states (N, 16) of every human-controlled tick of the repository's episodes (``task`` filter),
    thinned to at most ``max_states`` by an even stride. Failed episodes without a correction are left out, as
    training leaves them out (:func:`teleskill.data.dataset.failed_without_correction`): a dropped bottle is no
    state to call familiar. :func:`demonstration_episode_states` also says which episode each came from.

    Raises:
        DataError: no such repository, no episodes, or no human-controlled ticks.
    """
    return demonstration_episode_states(repo_root, task, max_states)[0]


def demonstration_episode_states(repo_root: str | Path, task: str | None = None, max_states: int = 50_000,
                                 trained_on: list[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`demonstration_states` and the (N,) index of the episode each state came from (0, 1, ...);
    ``trained_on`` (:func:`teleskill.skills.checkpoint.trained_on`) keeps the episodes a policy was trained on.

    Raises:
        DataError: no such repository, no episodes, or no human-controlled ticks.
    """
    from teleskill.data.dataset import failed_without_correction, rows_trained_on
    from teleskill.data.repository import Repository

    with Repository(repo_root, create=False) as repo:
        rows = [r for r in rows_trained_on(repo.episodes(task=task), trained_on, str(repo_root))
                if not failed_without_correction(r)]
        if not rows:
            raise DataError(f"{repo_root} holds no usable episodes{f' of task {task!r}' if task else ''} (failed ones without "
                            "corrections are left out); record some first")
        parts, labels = [], []
        for i, row in enumerate(rows):
            ep = repo.load(row.id, cameras=[])
            keep = np.array([a != "robot" for a in ep.actor], dtype=bool)
            parts.append(np.asarray(ep.state, dtype=np.float64)[keep])
            labels.append(np.full(int(keep.sum()), i))
    states = np.concatenate(parts) if parts else np.zeros((0, STATE_DIM))
    episode = np.concatenate(labels) if labels else np.zeros(0, dtype=int)
    if states.shape[0] == 0:
        raise DataError(f"{repo_root}: no human-controlled ticks to take states from")
    if states.shape[0] > max_states:
        pick = np.linspace(0, states.shape[0] - 1, max_states).round().astype(int)
        states, episode = states[pick], episode[pick]
    return states, episode


def save_state_knn(ckpt_dir: str | Path, knn: StateKNN, cfg: StateKNNConfig, facts: dict, weights_sha256: str) -> Path:
    """Write ``state_knn.safetensors`` and ``state_knn.json`` beside the checkpoint; returns the JSON path."""
    import torch

    from teleskill.inference.beside import save_beside

    return save_beside(ckpt_dir, STATE_KNN_META, STATE_KNN_WEIGHTS,
                       {"states_norm": torch.as_tensor(knn.states, dtype=torch.float32)},
                       {"config": asdict(cfg), "facts": facts, "policy_sha256": weights_sha256,
                        "scales": None if knn.scales is None else {"state": knn.scales[0], "grip": knn.scales[1]}})


def load_state_knn(ckpt_dir: str | Path, policy_sha256: str = "") -> StateKNN | None:
    """The state novelty model beside a checkpoint, or None when there is none.

    Raises:
        CheckpointError: the files are corrupt, or were made for other policy weights.
    """
    from teleskill.inference.beside import load_beside

    def build(meta: dict, tensors: dict) -> StateKNN:
        sc = meta.get("scales")  # absent in files written before state_grip_knn
        return StateKNN(tensors["states_norm"].double().numpy(), int(meta["config"]["k"]),
                        None if not sc else (float(sc["state"]), float(sc["grip"])))

    return load_beside(ckpt_dir, STATE_KNN_META, STATE_KNN_WEIGHTS, build, policy_sha256, "state novelty model")


def fit_state_knn(ckpt_dir: str | Path, repo_root: str | Path, cfg: StateKNNConfig | None = None,
                  task: str | None = None) -> tuple[Path, dict]:
    """Take the demonstrations' states (of the episodes the policy was trained on, where its checkpoint names
    them), normalise them with the policy's statistics, score each episode against
    the others for the units of ``state_grip_knn`` and save the model beside the checkpoint; returns the JSON path
    and facts (``n_states``, ``n_episodes``, ``k``, ``task``, ``scales``)."""
    from teleskill.skills.checkpoint import load_checkpoint, trained_on

    cfg = cfg or StateKNNConfig()
    model, meta = load_checkpoint(ckpt_dir)
    raw, episode = demonstration_episode_states(repo_root, task, cfg.max_states, trained_on(meta))
    norm = np.asarray(model.normalizer.normalize_state(raw), dtype=np.float64)
    scales = leave_one_episode_out_scales(norm, episode, cfg.k, cfg.scale_quantile)
    if scales is None:
        _log.warning("%s: one demonstration only, so measure state_grip_knn has no units and is not logged", repo_root)
    knn = StateKNN(norm, cfg.k, scales)
    facts = {"n_states": int(raw.shape[0]), "n_episodes": int(np.unique(episode).size), "k": knn.k,
             "task": task or "", "scales": None if scales is None else list(scales)}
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

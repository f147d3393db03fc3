"""The training dataset of the hierarchical skill network: windows of H actions with one image and state.

Item ``i`` is step ``t`` of an episode::

    image    uint8   (3, h, w)  RGB frame of ``camera`` at t, resized to ``image_size``
    state    float32 (16,)      state at t
    actions  float32 (H, 9)     actions t .. t+H-1; past the episode end the null action
                                (zero dpos, identity quaternion, the episode's last grip, no mode change)
    mask     float32 (H,)       1 for real steps, 0 for padding
    weight   float32 ()         ``correction_weight`` for correction frames, 0 for frames whose actor is in
                                ``exclude_actors`` (e.g. ``robot``: HG-DAgger trains on human labels only), 1 otherwise
    episode  int64 ()           catalog episode id
    t        int64 ()           step index in the episode

With ``privileged`` (episode id -> a fixed observation vector, see :mod:`teleskill.skills.privileged`) an item
holds ``priv`` float32 (D,) instead of ``image``, and no images are loaded.

Preprocessed episodes (resized images, float32 arrays) are cached as one ``.npz`` per episode under
``cache_dir``, keyed by the file's SHA-256 and the image size, so later runs never decode HDF5 again.
Every episode file read is first checked against its catalog SHA-256, so a cache entry holds only a
verified file's content and its key is that content's hash; a corrupt episode is refused or, with
``on_corrupt="skip"``, left out and listed in ``SkillDataset.skipped``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from teleskill.cameras.views import view_frames, view_names
from teleskill.data.catalog import EpisodeRow
from teleskill.data.repository import Repository
from teleskill.data.schema import ACTORS
from teleskill.errors import DataError
from teleskill.spaces import ACTION_DIM, null_action, start_action

_log = logging.getLogger(__name__)


@dataclass
class FeatureStats:
    """Per-dimension statistics over real (unpadded) steps; arrays of shape (D,)."""

    mean: np.ndarray
    std: np.ndarray
    min: np.ndarray
    max: np.ndarray
    count: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form (lists), for saving beside a checkpoint."""
        return {"mean": self.mean.tolist(), "std": self.std.tolist(), "min": self.min.tolist(),
                "max": self.max.tolist(), "count": self.count}


def _stats(x: np.ndarray) -> FeatureStats:
    x = x.astype(np.float64)
    return FeatureStats(x.mean(0), x.std(0), x.min(0), x.max(0), int(len(x)))


def failed_without_correction(row: EpisodeRow) -> bool:
    """An episode its evaluator judged failed (``success`` False) with no human correction in it: no
    demonstration of the task, so training leaves it out by default (``skip_failed``). An episode without an
    evaluator (hardware: ``success`` None) and a failed one that holds corrections are kept."""
    return row.success is False and not row.n_interventions


def drop_failed(rows: list[EpisodeRow]) -> list[EpisodeRow]:
    """``rows`` without the :func:`failed_without_correction` episodes, naming the ones it leaves out."""
    failed = [r.id for r in rows if failed_without_correction(r)]
    if failed:
        _log.warning("training leaves out %d failed episode(s) without corrections (ids %s); "
                     "--set skip_failed=false keeps them", len(failed), failed)
    return [r for r in rows if not failed_without_correction(r)]


#: hex digits of an episode's sha256 that a checkpoint keeps to name the episodes it was trained on
FINGERPRINT_HEX = 16


def episode_fingerprints(rows: list[EpisodeRow]) -> list[str]:
    """The sorted fingerprints (the first :data:`FINGERPRINT_HEX` hex digits of each file's sha256) of ``rows``:
    what a checkpoint records as ``extra["trained_on"]``, so that the models fitted beside it later (the state
    kNN, RND, the eps calibration) draw on the episodes the policy saw, in any repository that holds them."""
    return sorted(r.sha256[:FINGERPRINT_HEX] for r in rows)


def rows_trained_on(rows: list[EpisodeRow], fingerprints: list[str] | None, where: str = "") -> list[EpisodeRow]:
    """``rows`` narrowed to the episodes named by ``fingerprints`` (:func:`episode_fingerprints`).

    ``None`` (a checkpoint that does not record them) keeps every row. When the repository holds none of the named
    episodes (another repository), every row is kept and a warning says so; when it holds only some, the warning
    says how many are missing.
    """
    if fingerprints is None:
        return rows
    named = set(fingerprints)
    mine = [r for r in rows if r.sha256[:FINGERPRINT_HEX] in named]
    if not mine:
        _log.warning("%s holds none of the %d episodes the policy was trained on: using all %d of its episodes",
                     where or "the repository", len(named), len(rows))
        return rows
    found = {r.sha256[:FINGERPRINT_HEX] for r in mine}
    if len(found) < len(named):
        _log.warning("%s holds %d of the %d episodes the policy was trained on: using those %d",
                     where or "the repository", len(found), len(named), len(mine))
    return mine


def episode_task(row: EpisodeRow) -> str:
    """The task an episode shows: a multi-skill episode's drawn ``sub_task`` (its metadata), else its task."""
    sub = (row.metadata or {}).get("sub_task")
    return str(sub) if sub else row.task


def task_balance_factors(tasks: list[str], lengths: np.ndarray) -> np.ndarray:
    """Per episode, ``N / (G * N_g)``: N frames in all, G distinct tasks, N_g the frames of the episode's task, so
    that every task's frames sum to the same total weight N / G."""
    lengths = np.asarray(lengths, np.float64)
    if len(tasks) != len(lengths):
        raise ValueError(f"{len(tasks)} tasks but {len(lengths)} lengths")
    per_task: dict[str, float] = {}
    for task, n in zip(tasks, lengths, strict=True):
        per_task[task] = per_task.get(task, 0.0) + float(n)
    total, groups = float(lengths.sum()), len(per_task)
    return np.array([total / (groups * per_task[t]) if per_task[t] > 0 else 0.0 for t in tasks])


def oversample_items(items: np.ndarray, flagged: np.ndarray, share: float) -> np.ndarray:
    """``items`` with the ``flagged`` ones repeated so that they make up about ``share`` of the result.

    Sirius-style intervention weighting for fine-tuning: a few correction windows among tens of thousands of
    demonstration windows are otherwise a fraction of a percent of every batch. Each flagged item appears
    ``k = max(1, round(share * n_other / ((1 - share) * n_flagged)))`` times (never fewer than once, so a share below
    the natural one changes nothing); the order is the sampler's to shuffle.

    Args:
        items: item indices (N,).
        flagged: bool (N,), True for the items to oversample (correction windows).
        share: wanted fraction of flagged items in [0, 1); 0 returns ``items`` unchanged.
    """
    items, flagged = np.asarray(items), np.asarray(flagged, dtype=bool)
    if items.shape != flagged.shape:
        raise ValueError(f"items {items.shape} and flagged {flagged.shape} differ in shape")
    if not 0.0 <= share < 1.0:
        raise ValueError(f"share must be in [0, 1), got {share}")
    n_flag = int(flagged.sum())
    n_other = len(items) - n_flag
    if share == 0.0 or n_flag == 0 or n_other == 0:
        return items
    k = max(1, round(share * n_other / ((1.0 - share) * n_flag)))
    return np.concatenate([items, np.repeat(items[flagged], k - 1)]) if k > 1 else items


class SkillDataset(Dataset):
    """Windows of ``horizon`` actions from a repository's episodes (see the module docstring).

    Args:
        repo: a :class:`Repository` or its root folder.
        horizon: actions per window H.
        image_size: (height, width) of the returned images [px].
        camera: which camera's frames to use.
        task, sources, rounds, episode_ids: filters on the catalog (None = all).
        correction_weight: loss weight of frames whose actor is ``"correction"``.
        exclude_actors: actors whose frames get weight 0 (their windows are no training targets).
        cache_dir: folder of preprocessed ``.npz`` episodes (None = preprocess in memory each time).
        privileged: episode id -> observation vector (D,) returned as ``priv`` instead of the image (every
            selected episode must have one).
        on_corrupt: ``"refuse"`` (DataError naming the episode) or ``"skip"`` (leave it out, log a warning)
            for an episode whose file fails its checksum or cannot be read.
        skip_failed: leave out episodes :func:`failed_without_correction` (logged with their ids).
        task_balance: weight every frame by ``N / (G * N_g)`` (N frames in all, G tasks, N_g frames of the frame's
            task; a multi-skill episode counts for its drawn ``sub_task``), so each task carries the same share of
            the loss however many demonstrations it has.
    """

    def __init__(
        self,
        repo: Repository | str | Path,
        horizon: int = 10,
        image_size: tuple[int, int] = (64, 64),
        camera: str = "rear",
        task: str | None = None,
        sources: list[str] | None = None,
        rounds: list[int] | None = None,
        episode_ids: list[int] | None = None,
        correction_weight: float = 1.0,
        cache_dir: str | Path | None = None,
        exclude_actors: tuple[str, ...] = (),
        privileged: dict[int, np.ndarray] | None = None,
        on_corrupt: str = "refuse",
        skip_failed: bool = True,
        task_balance: bool = False,
    ) -> None:
        self.repo = repo if isinstance(repo, Repository) else Repository(repo, create=False)
        if horizon < 1:
            raise DataError(f"horizon must be at least 1, got {horizon}")
        self.horizon, self.image_size, self.camera = horizon, tuple(image_size), camera
        self.correction_weight = float(correction_weight)
        unknown = set(exclude_actors) - set(ACTORS)
        if unknown:
            raise DataError(f"exclude_actors {sorted(unknown)} are not actors; valid: {list(ACTORS)}")
        self.exclude_actors = tuple(exclude_actors)
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        rows = self.repo.episodes(task=task)
        rows = [r for r in rows if (sources is None or r.source in sources) and (rounds is None or r.round in rounds)
                and (episode_ids is None or r.id in episode_ids)]
        if skip_failed:
            rows = drop_failed(rows)
        if not rows:
            raise DataError(f"no episodes in {self.repo.root} match task={task} sources={sources} rounds={rounds} "
                            f"episode_ids={episode_ids}; list them with `teleskill data ls`")
        self.rows: list[EpisodeRow] = rows
        self.privileged = None
        if privileged is not None:
            missing = [r.id for r in rows if r.id not in privileged]
            if missing:
                raise DataError(f"no privileged observation for episodes {missing[:10]}")
            self.privileged = {r.id: np.asarray(privileged[r.id], np.float32) for r in rows}
        self.cache_hits = 0
        self.cache_misses = 0
        self._episodes, self.rows = self._prepare_all(rows, on_corrupt)
        lengths = np.array([len(e["state"]) for e in self._episodes])
        self._starts = np.concatenate([[0], np.cumsum(lengths)])
        #: per episode (in ``rows`` order), the factor on its frames' weights (1 without ``task_balance``)
        self.task_factor = task_balance_factors([episode_task(r) for r in self.rows], lengths) if task_balance \
            else np.ones(len(self.rows))

    # -- preprocessing -------------------------------------------------------------------------------
    def _cache_path(self, row: EpisodeRow) -> Path:
        h, w = self.image_size
        assert self.cache_dir is not None
        return self.cache_dir / f"{row.sha256[:24]}_{self.camera}_{h}x{w}.npz"

    def _prepare_all(self, rows: list[EpisodeRow], on_corrupt: str) -> tuple[list[dict], list[EpisodeRow]]:
        if on_corrupt not in ("refuse", "skip"):
            raise DataError(f"on_corrupt must be 'refuse' or 'skip', got {on_corrupt!r}")
        #: (episode id, reason) of the corrupt episodes left out (``on_corrupt="skip"``).
        self.skipped: list[tuple[int, str]] = []
        if self.privileged is None:
            for row in rows:  # a camera that was never recorded is not a corrupt file: refuse before reading any
                self._cameras_of(row)
        episodes, kept = [], []
        for row in rows:
            try:
                episodes.append(self._prepare(row))
            except DataError as e:
                if on_corrupt == "refuse":
                    raise DataError(f"episode {row.id} ({row.path}) is corrupt, training refused: {e}. Restore or "
                                    "delete it, or train without it with `--set on_corrupt=skip`") from e
                _log.warning("skipping corrupt episode %d (%s): %s", row.id, row.path, e)
                self.skipped.append((row.id, str(e)))
                continue
            kept.append(row)
        if not kept:
            raise DataError(f"every selected episode of {self.repo.root} is corrupt: {self.skipped[:5]}")
        return episodes, kept

    def _cameras_of(self, row: EpisodeRow) -> list[str]:
        """The recorded cameras that make up ``camera`` in episode ``row`` (a view set recorded whole, else its
        views); DataError naming the episode and the missing camera."""
        cams = [self.camera] if self.camera in row.cameras else list(view_names(self.camera))
        missing = [c for c in cams if c not in row.cameras]
        if missing:
            raise DataError(f"episode {row.id} has no {missing[0]!r} camera (policy camera {self.camera!r}); "
                            f"recorded: {sorted(row.cameras)}. Train on a recorded camera (--set camera=...)")
        return cams

    def _prepare(self, row: EpisodeRow) -> dict[str, np.ndarray]:
        if self.privileged is not None:  # no images: the arrays are cheap to read, nothing is cached
            ep = self.repo.load(row.id, cameras=[], verify=True)
            return {"state": ep.state.astype(np.float32), "action": ep.action.astype(np.float32),
                    "correction": np.array([a == "correction" for a in ep.actor]),
                    "actor": np.array([ACTORS.index(a) for a in ep.actor], np.int8)}
        if self.cache_dir is not None:
            path = self._cache_path(row)
            if path.exists():
                try:
                    with np.load(path) as z:
                        data = {k: z[k] for k in z.files}
                    # entries written before per-step actors, or before the file was verified, are rebuilt
                    if "actor" in data and str(data.pop("verified_sha256", "")) == row.sha256:
                        self.cache_hits += 1
                        return data
                except (OSError, ValueError, KeyError):
                    path.unlink(missing_ok=True)  # a damaged cache entry is rebuilt from the episode file
        self.cache_misses += 1
        ep = self.repo.load(row.id, cameras=self._cameras_of(row), verify=True)
        data = {
            "images": view_frames(ep.images, self.camera, tuple(self.image_size)),
            "state": ep.state.astype(np.float32),
            "action": ep.action.astype(np.float32),
            "correction": np.array([a == "correction" for a in ep.actor]),
            "actor": np.array([ACTORS.index(a) for a in ep.actor], np.int8),
        }
        if self.cache_dir is not None:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
            tmp = self._cache_path(row).with_suffix(f".tmp{os.getpid()}")
            with open(tmp, "wb") as f:
                np.savez(f, **data, verified_sha256=np.array(row.sha256))
            os.replace(tmp, self._cache_path(row))
        return data

    def episode_arrays(self) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        """Per episode: (id, (T, H, W, 3) uint8 images of ``camera`` at ``image_size``, (T, 16) states, (T, 9) actions).
        DataError for a dataset of privileged observations (it holds no images)."""
        if self.privileged is not None:
            raise DataError("this dataset holds privileged observations, not images")
        return [(r.id, e["images"], e["state"], e["action"]) for r, e in zip(self.rows, self._episodes, strict=True)]

    def correction_items(self) -> np.ndarray:
        """Per item, in index order: does its window start on a human correction frame (bool (N,))."""
        return np.concatenate([e["correction"] for e in self._episodes]).astype(bool)

    # -- torch Dataset -------------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self._starts[-1])

    def locate(self, index: int) -> tuple[int, int]:
        """(position in ``self.rows``, step t) of item ``index``."""
        if not 0 <= index < len(self):
            raise IndexError(index)
        k = int(np.searchsorted(self._starts, index, side="right") - 1)
        return k, int(index - self._starts[k])

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        k, t = self.locate(index)
        ep = self._episodes[k]
        acts = ep["action"]
        real = acts[t:t + self.horizon]
        window = np.empty((self.horizon, ACTION_DIM), np.float32)
        window[: len(real)] = real
        if len(real) < self.horizon:
            pad = null_action()
            pad[7] = acts[-1, 7]
            window[len(real):] = pad
        mask = np.zeros(self.horizon, np.float32)
        mask[: len(real)] = 1.0
        weight = (self.correction_weight if ep["correction"][t] else 1.0) * float(self.task_factor[k])
        if ACTORS[int(ep["actor"][t])] in self.exclude_actors:
            weight = 0.0
        obs = ({"priv": torch.from_numpy(self.privileged[self.rows[k].id])} if self.privileged is not None else
               {"image": torch.from_numpy(np.ascontiguousarray(ep["images"][t].transpose(2, 0, 1)))})
        prev = acts[t - 1] if t > 0 else start_action().astype(np.float32)
        return {
            **obs,
            "state": torch.from_numpy(ep["state"][t].copy()),
            "prev_action": torch.from_numpy(np.array(prev, np.float32)),
            "actions": torch.from_numpy(window),
            "mask": torch.from_numpy(mask),
            "weight": torch.tensor(weight, dtype=torch.float32),
            "episode": torch.tensor(self.rows[k].id, dtype=torch.int64),
            "t": torch.tensor(t, dtype=torch.int64),
        }


def action_stats(dataset: SkillDataset) -> FeatureStats:
    """Mean/std/min/max of the 9 action dimensions over every real step (each step once)."""
    return _stats(np.concatenate([e["action"] for e in dataset._episodes]))


def state_stats(dataset: SkillDataset) -> FeatureStats:
    """Mean/std/min/max of the 16 state dimensions over every real step."""
    return _stats(np.concatenate([e["state"] for e in dataset._episodes]))

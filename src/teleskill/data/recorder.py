"""Recording one episode: :class:`EpisodeWriter` buffers small per-step data in memory and streams
compressed images to a ``.partial`` HDF5 file from a background thread, so :meth:`EpisodeWriter.append`
costs well under a millisecond of the control loop's time.

Crash safety: the partial file carries an ``flock``-ed ``.lock`` beside it while its writer lives.
:meth:`EpisodeWriter.save` completes the file, fsyncs it, renames it to its final name
(``os.replace``) and only then adds the catalog row. A crash at any point loses at most this episode.
"""

from __future__ import annotations

import fcntl
import json
import os
import queue
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import teleskill
from teleskill.data.catalog import EpisodeRow
from teleskill.data.checksum import atomic_write_text, fsync_path, sha256_file
from teleskill.data.episode_file import LOCK_SUFFIX, PartialEpisodeFile, compress_frame, labels_path
from teleskill.data.schema import ACTORS, OVER_BUDGET_TOLERANCE, SCHEMA_VERSION, Step, state_mode
from teleskill.errors import DataError

if TYPE_CHECKING:
    from teleskill.data.repository import Repository


@dataclass
class Cadence:
    """How regularly an episode was recorded (computed from the step timestamps).

    Attributes:
        nominal_hz: the control rate asked for [Hz].
        achieved_hz: (T - 1) / (t_last - t_first) [Hz]; 0 for a single-step episode.
        ticks_over_budget: intervals longer than (1 + OVER_BUDGET_TOLERANCE) / nominal_hz.
        max_dt_s: longest interval between two steps [s].
        duration_s: t_last - t_first [s].
    """

    nominal_hz: float
    achieved_hz: float
    ticks_over_budget: int
    max_dt_s: float
    duration_s: float

    @staticmethod
    def from_timestamps(timestamps: np.ndarray, nominal_hz: float) -> Cadence:
        t = np.asarray(timestamps, dtype=float)
        if len(t) < 2:
            return Cadence(nominal_hz, 0.0, 0, 0.0, 0.0)
        dt = np.diff(t)
        duration = float(t[-1] - t[0])
        over = int(np.sum(dt > (1.0 + OVER_BUDGET_TOLERANCE) / nominal_hz))
        return Cadence(nominal_hz, (len(t) - 1) / duration, over, float(dt.max()), duration)

    def summary(self) -> str:
        return (f"achieved {self.achieved_hz:.2f} Hz of {self.nominal_hz:.2f} Hz nominal, "
                f"{self.ticks_over_budget} ticks over budget, longest gap {self.max_dt_s * 1e3:.1f} ms")


def mode_sequence(states: np.ndarray) -> list[str]:
    """Run-length sequence of configuration modes from the states' one-hot columns, e.g. ``["forward"]``."""
    seq: list[str] = []
    for s in states:
        m = state_mode(s)
        if not seq or seq[-1] != m:
            seq.append(m)
    return seq


class EpisodeWriter:
    """Records one episode; obtain it from :meth:`teleskill.data.repository.Repository.begin_episode`.

    Use as a context manager: leaving the block by an exception discards the episode; leaving it without
    :meth:`save` or :meth:`discard` discards it with a warning.
    """

    def __init__(
        self,
        repo: Repository,
        episode_id: int,
        final_path: Path,
        task: str,
        source: str,
        round: int,
        seed: int | None,
        metadata: dict[str, Any] | None,
        control_hz: float,
        gzip_level: int,
    ) -> None:
        self.repo = repo
        self.episode_id = episode_id
        self.final_path = final_path
        self.partial_path = final_path.with_name(final_path.name + ".partial")
        self.lock_path = self.partial_path.with_name(self.partial_path.name + LOCK_SUFFIX)
        self.task, self.source, self.round, self.seed = task, source, round, seed
        self.metadata = dict(metadata or {})
        self.control_hz = float(control_hz)
        self._lock_fd = os.open(self.lock_path, os.O_CREAT | os.O_RDWR, 0o644)
        fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        self._file = PartialEpisodeFile(self.partial_path, gzip_level)
        self._gzip_level = gzip_level
        self._rows: dict[str, list] = {k: [] for k in ("state", "action", "done", "timestamp", "sim_time", "actor",
                                                       "clipped", "xi", "xi_hat", "speed_factor", "intervention")}
        self._cameras: dict[str, tuple[int, int, int]] | None = None
        self._queue: queue.Queue = queue.Queue()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._drain, name=f"episode-{episode_id}-writer", daemon=True)
        self._thread.start()
        self._closed = False
        self.max_backlog = 0

    # -- the control-loop side ---------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._rows["state"])

    def append(self, step: Step) -> None:
        """Record one step (copies its arrays; returns in well under a millisecond).

        Raises:
            DataError: the step is malformed (NaN, wrong shape, camera set changed, time went backwards)
                or the background writer failed (disk full, ...). Nothing of the step is recorded.
        """
        if self._closed:
            raise DataError(f"episode {self.episode_id} is already saved or discarded; begin a new episode")
        if self._error is not None:
            raise DataError(f"{self.partial_path}: writing images failed ({self._error}); discard this episode "
                            "and check the disk") from self._error
        step.validate()
        cams = {k: tuple(v.shape) for k, v in step.images.items()}
        if self._cameras is None:
            self._cameras = cams
        elif cams != self._cameras:
            raise DataError(f"step cameras {cams} differ from the episode's first step {self._cameras}; "
                            "record every camera at every step")
        ts = self._rows["timestamp"]
        if ts and not step.timestamp > ts[-1]:
            raise DataError(f"step timestamp {step.timestamp} is not after the previous {ts[-1]}; "
                            "timestamps must increase (use one clock for the whole episode)")
        index = len(ts)
        self._queue.put((index, {k: np.array(v, copy=True) for k, v in step.images.items()}))
        self.max_backlog = max(self.max_backlog, self._queue.qsize())
        r = self._rows
        r["state"].append(np.array(step.state, dtype=np.float64))
        r["action"].append(np.array(step.action, dtype=np.float64))
        r["done"].append(bool(step.done))
        ts.append(float(step.timestamp))
        r["sim_time"].append(np.nan if step.sim_time is None else float(step.sim_time))
        r["actor"].append(ACTORS.index(step.actor))
        r["clipped"].append(np.array(step.clipped, dtype=bool))
        r["xi"].append(float(step.xi))
        r["xi_hat"].append(float(step.xi_hat))
        r["speed_factor"].append(float(step.speed_factor))
        r["intervention"].append(bool(step.intervention))

    def cadence(self) -> Cadence:
        """The cadence of the steps recorded so far."""
        return Cadence.from_timestamps(np.asarray(self._rows["timestamp"]), self.control_hz)

    # -- the background writer ---------------------------------------------------------------------
    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is not None:
                continue
            index, images = item
            try:
                for cam, img in images.items():
                    self._file.write_frame(cam, index, compress_frame(img, self._gzip_level), img.shape)
            except Exception as e:  # noqa: BLE001 - reported to the control loop by append()/save()
                self._error = e

    def _stop_thread(self) -> None:
        self._queue.put(None)
        self._thread.join()

    # -- ending the episode ------------------------------------------------------------------------
    def save(self, success: bool | None = None, metadata: dict[str, Any] | None = None) -> int:
        """Finish the file, fsync, rename into place, then catalog it. Returns the episode id.

        Args:
            success: task outcome; None = unknown (label it later with ``Repository.set_success``).
            metadata: merged into the episode's JSON metadata (e.g. failure reason, safety events).

        Raises:
            DataError: nothing was recorded, or the file could not be written (the episode is then
                discarded; earlier episodes are untouched).
        """
        if self._closed:
            raise DataError(f"episode {self.episode_id} is already saved or discarded")
        if not len(self):
            self.discard()
            raise DataError(f"episode {self.episode_id} has no steps; it was discarded")
        self._stop_thread()
        self._closed = True
        if self._error is not None:
            self._cleanup_partial()
            raise DataError(f"{self.partial_path}: writing images failed ({self._error}); "
                            "the episode was discarded, check the disk") from self._error
        self.metadata.update(metadata or {})
        arrays = {k: np.asarray(v) for k, v in self._rows.items()}
        cad = Cadence.from_timestamps(arrays["timestamp"], self.control_hz)
        modes = mode_sequence(arrays["state"])
        created = time.time()
        attrs = {
            "schema_version": SCHEMA_VERSION,
            "episode_id": self.episode_id,
            "task": self.task,
            "source": self.source,
            "round": self.round,
            "seed": -1 if self.seed is None else int(self.seed),
            "control_hz": self.control_hz,
            "achieved_hz": cad.achieved_hz,
            "ticks_over_budget": cad.ticks_over_budget,
            "max_dt_s": cad.max_dt_s,
            "mode_sequence": json.dumps(modes),
            "software_version": teleskill.__version__,
            "created_unix": created,
            "metadata": json.dumps(self.metadata, default=str),
            "cameras": json.dumps({k: list(v) for k, v in (self._cameras or {}).items()}),
        }
        try:
            self._file.finish(arrays, attrs)
            fsync_path(self.partial_path)
            if success is not None:
                atomic_write_text(labels_path(self.final_path), json.dumps({"success": bool(success)}))
            digest = sha256_file(self.partial_path)
            size = self.partial_path.stat().st_size
            os.replace(self.partial_path, self.final_path)
            fsync_path(self.final_path.parent)
        except (OSError, ValueError) as e:
            self._cleanup_partial()
            raise DataError(f"{self.partial_path}: saving failed ({e}); the episode was discarded") from e
        inter = arrays["intervention"].astype(int)
        row = EpisodeRow(
            id=self.episode_id, task=self.task, round=self.round, source=self.source, success=success,
            length=len(self), duration_s=cad.duration_s, achieved_hz=cad.achieved_hz, control_hz=self.control_hz,
            ticks_over_budget=cad.ticks_over_budget, path=str(self.final_path.relative_to(self.repo.root)),
            file_size=size, sha256=digest, created_unix=created, software_version=teleskill.__version__,
            mode_sequence=modes, n_interventions=int(np.sum(np.diff(inter, prepend=0) == 1)), seed=self.seed,
            cameras={k: list(v) for k, v in (self._cameras or {}).items()}, metadata=self.metadata,
        )
        self._release_lock()
        try:
            self.repo.catalog.insert(row)
        except Exception as e:
            raise DataError(f"{self.final_path} was saved but the catalog was not updated ({e}); "
                            "run `teleskill data check --reindex`") from e
        return self.episode_id

    def discard(self) -> None:
        """Drop the episode in progress (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop_thread()
        self._cleanup_partial()

    def _cleanup_partial(self) -> None:
        self._file.abandon()
        self.partial_path.unlink(missing_ok=True)
        self._release_lock()

    def _release_lock(self) -> None:
        if self._lock_fd >= 0:
            self.lock_path.unlink(missing_ok=True)
            os.close(self._lock_fd)
            self._lock_fd = -1

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if not self._closed:
            if exc_type is None:
                warnings.warn(f"episode {self.episode_id} left without save() or discard(); discarded",
                              stacklevel=2)
            self.discard()

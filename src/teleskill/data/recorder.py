"""Recording one episode: :class:`EpisodeWriter` buffers small per-step data in memory and streams
images to a ``.partial`` HDF5 file from background threads, so :meth:`EpisodeWriter.append` costs a
copy of the frames and an enqueue (about a millisecond for two 640x480 cameras).

Keeping up: one writer thread takes the frames in order and hands each to a free, niced gzip thread
while it keeps up; when no gzip thread is free or more than :attr:`RecorderConfig.compress_backlog_steps`
steps wait, it stores the frame uncompressed itself (same dataset, that chunk's gzip filter skipped,
bit-exact read-back), so a slow or busy CPU costs disk space, never frames. Memory is bounded: frames waiting to be written take at most
:attr:`RecorderConfig.max_pending_mb`; when that is full, ``append`` waits up to
:attr:`RecorderConfig.full_wait_s` and then refuses the step with a DataError (the disk cannot keep up).

Crash safety: the partial file carries an ``flock``-ed ``.lock`` beside it while its writer lives.
:meth:`EpisodeWriter.save` completes the file, fsyncs it, renames it to its final name
(``os.replace``) and only then adds the catalog row. A crash at any point loses at most this episode.
"""

from __future__ import annotations

import fcntl
import json
import logging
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
from teleskill.config import Config, num
from teleskill.data.catalog import EpisodeRow
from teleskill.data.checksum import atomic_write_text, fsync_path, sha256_file
from teleskill.data.episode_file import LOCK_SUFFIX, PartialEpisodeFile, compress_frame, labels_path
from teleskill.data.schema import ACTORS, OVER_BUDGET_TOLERANCE, SCHEMA_VERSION, Step, state_mode
from teleskill.errors import DataError

if TYPE_CHECKING:
    from teleskill.data.repository import Repository

log = logging.getLogger(__name__)


@dataclass
class RecorderConfig(Config):
    """How an :class:`EpisodeWriter` writes images in the background.

    One writer thread (at the process's priority) takes the frames in order; it hands a frame to a gzip
    thread when one is free and the writer keeps up, and stores it raw itself otherwise.

    Attributes:
        gzip_threads: threads that gzip frames (zlib releases the GIL); 0 stores every frame raw.
        gzip_nice: niceness added to the gzip threads (Linux sets it per thread), so the control loop and
            the writer win the CPU; 0 leaves them at the process's priority.
        compress_backlog_steps: while more steps than this wait for the writer, frames are stored
            uncompressed (noisy 640x480 frames: gzip-1 is 0.74 of raw; camera frames compress better).
        max_pending_mb: bound on the frames copied but not yet written [MiB] (256 MiB = 4.9 s of two
            640x480 cameras at 30 Hz: rides out a disk stall; a 64 MiB bound once overflowed on this
            shared machine).
        full_wait_s: how long ``append`` waits for room when the bound is reached before refusing the
            step [s].
    """

    gzip_threads: int = num(1, ge=0, le=64)
    gzip_nice: int = num(10, ge=0, le=19)
    compress_backlog_steps: int = num(2, ge=0, le=100_000)
    max_pending_mb: float = num(256.0, gt=0.0, le=65536.0)
    full_wait_s: float = num(0.1, ge=0.0, le=60.0)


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

    Attributes:
        config: the :class:`RecorderConfig` in use.
        max_backlog: most steps that waited for the writer thread so far.
        max_pending_bytes: most bytes of frames copied but not yet written so far [B].
    """

    def __init__(
        self,
        repo: Repository,
        episode_id: int,
        final_path: Path,
        task: str,
        source: str,
        round_index: int,
        seed: int | None,
        metadata: dict[str, Any] | None,
        control_hz: float,
        gzip_level: int,
        config: RecorderConfig | None = None,
    ) -> None:
        self.repo = repo
        self.episode_id = episode_id
        self.final_path = final_path
        self.partial_path = final_path.with_name(final_path.name + ".partial")
        self.lock_path = self.partial_path.with_name(self.partial_path.name + LOCK_SUFFIX)
        self.task, self.source, self.round, self.seed = task, source, round_index, seed
        self.metadata = dict(metadata or {})
        self.control_hz = float(control_hz)
        self._lock_fd = os.open(self.lock_path, os.O_CREAT | os.O_RDWR, 0o644)
        fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        self._file = PartialEpisodeFile(self.partial_path, gzip_level)
        self._gzip_level = gzip_level
        self.config = config or RecorderConfig()
        self._rows: dict[str, list] = {k: [] for k in ("state", "action", "done", "timestamp", "sim_time", "actor",
                                                       "clipped", "xi", "xi_hat", "speed_factor", "intervention", "hold")}
        self._cameras: dict[str, tuple[int, int, int]] | None = None
        # to the writer: ("step", index, {camera: frame}) | ("gzip", index, camera, frame, payload) | None = stop
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._gzip_queue: queue.SimpleQueue = queue.SimpleQueue()  # (index, camera, frame) | None = stop
        self._gzip_free = threading.Semaphore(self.config.gzip_threads)
        self._room = threading.Condition()
        self._pending_bytes = 0
        self._steps_waiting = 0
        self._spare: dict[tuple[int, ...], list[np.ndarray]] = {}  # written frames' buffers, for reuse
        self._error: BaseException | None = None
        self._stop_compressing = False
        self._skip_writes = False
        self._writer = threading.Thread(target=self._drain, name=f"episode-{episode_id}-writer", daemon=True)
        self._gzippers = [threading.Thread(target=self._gzip_loop, name=f"episode-{episode_id}-gzip-{i}", daemon=True)
                          for i in range(self.config.gzip_threads if gzip_level else 0)]
        for th in (self._writer, *self._gzippers):
            th.start()
        self._closed = False
        self.max_backlog = 0
        self.max_pending_bytes = 0

    # -- the control-loop side ---------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._rows["state"])

    @property
    def raw_frames(self) -> int:
        """Frames written so far uncompressed (no gzip thread free, or the writer was behind)."""
        return self._file.raw_frames

    @property
    def gzip_frames(self) -> int:
        """Frames written so far gzip-compressed."""
        return self._file.gzip_frames

    def append(self, step: Step) -> None:
        """Record one step (copies its arrays and enqueues the frames; about 1 ms for two 640x480 cameras).

        Raises:
            DataError: the step is malformed (NaN, wrong shape, camera set changed, time went backwards),
                the background writer failed (disk full, ...), or the frames waiting to be written
                filled :attr:`RecorderConfig.max_pending_mb` for :attr:`RecorderConfig.full_wait_s` (the
                disk cannot keep up). Nothing of the step is recorded; the episode stays valid.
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
        images = {k: self._copy(v) for k, v in step.images.items()}
        self._reserve(sum(img.nbytes for img in images.values()))
        self._queue.put(("step", index, images))
        self.max_backlog = max(self.max_backlog, self._steps_waiting)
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
        r["hold"].append(bool(step.hold))

    def cadence(self) -> Cadence:
        """The cadence of the steps recorded so far."""
        return Cadence.from_timestamps(np.asarray(self._rows["timestamp"]), self.control_hz)

    def _copy(self, img: np.ndarray) -> np.ndarray:
        """A copy of ``img`` in a reused buffer (no fresh pages to fault in at 30 Hz)."""
        with self._room:
            spare = self._spare.get(img.shape)
            buf = spare.pop() if spare else np.empty(img.shape, np.uint8)
        np.copyto(buf, img)
        return buf

    def _reserve(self, nbytes: int) -> None:
        """Count ``nbytes`` of frames as pending, waiting for room up to ``full_wait_s``."""
        limit = self.config.max_pending_mb * 2**20
        with self._room:
            room = self._room.wait_for(lambda: self._pending_bytes == 0 or self._pending_bytes + nbytes <= limit,
                                       timeout=self.config.full_wait_s)
            if not room:
                raise DataError(
                    f"{self.partial_path}: {self._pending_bytes / 2**20:.0f} MiB of frames are still waiting to be "
                    f"written after {self.config.full_wait_s:.2f} s (the disk cannot keep up); the step was not "
                    "recorded: hold the robot, then save or discard the episode and check the disk")
            self._pending_bytes += nbytes
            self._steps_waiting += 1
            self.max_pending_bytes = max(self.max_pending_bytes, self._pending_bytes)

    # -- the background writers --------------------------------------------------------------------
    def _done_with(self, img: np.ndarray) -> None:
        with self._room:
            self._pending_bytes -= img.nbytes
            self._spare.setdefault(img.shape, []).append(img)
            self._room.notify_all()

    def _drain(self) -> None:
        """Writer thread: all HDF5 writes, so the niced gzip threads never hold the GIL for long."""
        stopping = False
        while True:
            if not stopping:
                item = self._queue.get()
            else:
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    return
            if item is None:  # stop: let the gzip threads finish, then write what they hand back
                for _ in self._gzippers:
                    self._gzip_queue.put(None)
                for th in self._gzippers:
                    th.join()
                stopping = True
            elif item[0] == "step":
                _, index, images = item
                with self._room:
                    self._steps_waiting -= 1
                for cam, img in images.items():
                    if self._keeping_up() and self._gzip_free.acquire(blocking=False):
                        self._gzip_queue.put((index, cam, img))
                    else:
                        self._store(cam, index, img, None)
            else:
                _, index, cam, img, payload = item
                self._gzip_free.release()
                self._store(cam, index, img, payload)

    def _store(self, cam: str, index: int, img: np.ndarray, gzipped: bytes | None) -> None:
        """Write one frame: its gzip payload, or raw when ``gzipped`` is None."""
        try:
            if self._error is None and not self._skip_writes:
                if gzipped is None:
                    self._file.write_frame(cam, index, compress_frame(img, 0), img.shape, gzipped=False)
                else:
                    self._file.write_frame(cam, index, gzipped, img.shape)
        except Exception as e:  # noqa: BLE001 - reported to the control loop by append()/save()
            self._error = e
        finally:
            self._done_with(img)

    def _keeping_up(self) -> bool:
        return (bool(self._gzippers) and not self._stop_compressing and self._error is None
                and not self._skip_writes and self._steps_waiting <= self.config.compress_backlog_steps)

    def _gzip_loop(self) -> None:
        """Gzip thread (niced): compress frames (GIL released) and hand them back to the writer thread."""
        if self.config.gzip_nice > 0:
            tid = threading.get_native_id()
            try:
                os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + self.config.gzip_nice)
            except OSError as e:
                log.warning("gzip thread of episode %d keeps normal priority (%s)", self.episode_id, e)
        while True:
            item = self._gzip_queue.get()
            if item is None:
                return
            index, cam, img = item
            try:
                payload = compress_frame(img, self._gzip_level)
            except Exception:  # noqa: BLE001 - the writer stores the frame raw instead
                payload = None
            self._queue.put(("gzip", index, cam, img, payload))

    def _stop_threads(self) -> None:
        self._queue.put(None)
        self._writer.join()
        self._spare.clear()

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
        self._stop_compressing = True  # the frames still waiting are written raw: save() returns quickly
        self._stop_threads()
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
        self._skip_writes = True
        self._stop_threads()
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

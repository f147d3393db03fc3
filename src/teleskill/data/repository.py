"""The demonstration repository: one HDF5 file per episode plus a SQLite catalog.

Layout::

    ROOT/catalog.sqlite                       index of the episodes (rebuildable from the files)
    ROOT/episodes/<task>/ep_000123.h5         one immutable file per episode
    ROOT/episodes/<task>/ep_000123.labels.json  success label (sidecar, written atomically)
    ROOT/trash/                               deleted episodes (moved, not erased)
    ROOT/writer.lock                          held (flock) by the process that claimed the repository

Concurrent writers: the catalog itself is safe with several writer processes (SQLite WAL, ids reserved
in transactions), but two *collections* into one repository would each skip only the seeds present
when they started and record the others twice. A collection therefore claims the repository
(:meth:`Repository.claim_writer`); a second claim, from any process, is refused with a DataError that
names the holder. The claim is an ``flock``: it ends with :meth:`Repository.close` or the process, even
after ``kill -9``.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from teleskill.data.catalog import Catalog, EpisodeRow
from teleskill.data.checksum import atomic_write_text, sha256_file
from teleskill.data.episode_file import (
    LOCK_SUFFIX,
    PARTIAL_SUFFIX,
    Episode,
    labels_path,
    read_episode,
    read_episode_info,
)
from teleskill.data.recorder import EpisodeWriter, RecorderConfig
from teleskill.data.schema import SOURCES
from teleskill.errors import DataError

log = logging.getLogger(__name__)
_TASK_RE = re.compile(r"^[A-Za-z0-9_\-]+$")


@dataclass
class CheckReport:
    """Catalog vs files. Paths are relative to the repository root.

    Attributes:
        missing_files: catalogued episodes whose file is gone.
        orphan_files: episode files that the catalog does not list.
        size_mismatches: catalogued files whose size differs from the catalog.
        checksum_mismatches: catalogued files whose SHA-256 differs (only when checksums were checked).
        unreadable: (path, reason) of files that cannot be read (truncated, corrupt, incomplete).
        abandoned_partials: ``.partial`` files of recorders that died (no live writer holds their lock).
        active_partials: ``.partial`` files being written right now by a live recorder.
    """

    missing_files: list[str] = field(default_factory=list)
    orphan_files: list[str] = field(default_factory=list)
    size_mismatches: list[str] = field(default_factory=list)
    checksum_mismatches: list[str] = field(default_factory=list)
    unreadable: list[tuple[str, str]] = field(default_factory=list)
    abandoned_partials: list[str] = field(default_factory=list)
    active_partials: list[str] = field(default_factory=list)
    n_episodes: int = 0

    @property
    def ok(self) -> bool:
        """No problem found (live recordings in progress are not a problem)."""
        return not (self.missing_files or self.orphan_files or self.size_mismatches or self.checksum_mismatches
                    or self.unreadable or self.abandoned_partials)

    def lines(self) -> list[str]:
        """One human-readable line per problem."""
        out = [f"missing file (catalogued): {p}" for p in self.missing_files]
        out += [f"orphan file (not catalogued): {p}" for p in self.orphan_files]
        out += [f"size differs from catalog: {p}" for p in self.size_mismatches]
        out += [f"checksum mismatch: {p}" for p in self.checksum_mismatches]
        out += [f"unreadable: {p}: {why}" for p, why in self.unreadable]
        out += [f"abandoned partial recording: {p}" for p in self.abandoned_partials]
        return out


@dataclass
class ReindexReport:
    """What :meth:`Repository.reindex` changed. Paths are relative to the repository root."""

    catalogued: int = 0
    added: list[str] = field(default_factory=list)
    dropped_rows: list[str] = field(default_factory=list)
    recovered_partials: list[str] = field(default_factory=list)
    removed_partials: list[str] = field(default_factory=list)
    unreadable: list[tuple[str, str]] = field(default_factory=list)


def _partial_is_abandoned(partial: Path) -> bool:
    """True when no live recorder holds the partial file's lock (its process died)."""
    lock = partial.with_name(partial.name + LOCK_SUFFIX)
    try:
        fd = os.open(lock, os.O_CREAT | os.O_RDWR, 0o644)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return False
    os.close(fd)
    return partial.exists()


class Repository:
    """Demonstrations on disk.

    Args:
        root: repository folder.
        create: create the folder and catalog when missing (else DataError).
        gzip_level: image compression of new episodes, 1..9 (0 = uncompressed).
        busy_timeout_s: how long to wait for another process holding the catalog [s].
        recorder: how new episodes write their images (defaults: :class:`RecorderConfig`).
    """

    def __init__(self, root: str | Path, create: bool = True, gzip_level: int = 1, busy_timeout_s: float = 30.0,
                 recorder: RecorderConfig | None = None):
        self.root = Path(root)
        db = self.root / "catalog.sqlite"
        if not db.exists() and not create:
            if (self.root / "episodes").is_dir():
                raise DataError(f"{self.root} has episode files but no catalog.sqlite; rebuild the catalog with "
                                f"`teleskill data check --reindex --repo {self.root}`")
            raise DataError(f"{self.root} is not a teleskill repository (no catalog.sqlite): check the --repo path")
        (self.root / "episodes").mkdir(parents=True, exist_ok=True)
        self.gzip_level = gzip_level
        self.recorder = recorder or RecorderConfig()
        self.catalog = Catalog(db, busy_timeout_s)
        self._writer_fd: int | None = None
        self.open_report = self._scan(checksums=False)
        if not self.open_report.ok:
            log.warning("repository %s: %d problem(s): %s; run `teleskill data check`", self.root,
                        len(self.open_report.lines()), "; ".join(self.open_report.lines()[:5]))

    # -- recording -----------------------------------------------------------------------------------
    def begin_episode(
        self,
        task: str,
        source: str,
        round_index: int = 0,
        seed: int | None = None,
        metadata: dict[str, Any] | None = None,
        control_hz: float = 30.0,
    ) -> EpisodeWriter:
        """Start recording an episode (``round_index``: the shared-autonomy round, the catalog's ``round``); see
        :class:`teleskill.data.recorder.EpisodeWriter`."""
        if not _TASK_RE.match(task):
            raise DataError(f"task name {task!r} must be letters, digits, '_' or '-' (it names a folder)")
        if source not in SOURCES:
            raise DataError(f"episode source {source!r} is not one of {SOURCES}")
        if not control_hz > 0:
            raise DataError(f"control_hz must be positive, got {control_hz}")
        episode_id = self.catalog.reserve_id()
        folder = self.root / "episodes" / task
        folder.mkdir(parents=True, exist_ok=True)
        return EpisodeWriter(self, episode_id, folder / f"ep_{episode_id:06d}.h5", task, source, int(round_index), seed,
                             metadata, control_hz, self.gzip_level, self.recorder)

    # -- reading -------------------------------------------------------------------------------------
    def episodes(
        self, task: str | None = None, source: str | None = None, round_index: int | None = None,
        success: bool | None = None,
    ) -> list[EpisodeRow]:
        """Catalog rows matching every given filter, ordered by id."""
        return self.catalog.query(task=task, source=source, round_index=round_index, success=success)

    def row(self, episode_id: int) -> EpisodeRow:
        """The catalog row of one episode (DataError if unknown)."""
        return self.catalog.get(episode_id)

    def path_of(self, episode_id: int) -> Path:
        """Absolute path of an episode's file."""
        return self.root / self.catalog.get(episode_id).path

    def load(self, episode_id: int, cameras: list[str] | None = None, verify: bool = False) -> Episode:
        """Load an episode (images of ``cameras``, all when None); DataError naming the file if damaged.

        With ``verify`` the file's SHA-256 must equal the catalog's (a same-size file with flipped bytes
        is refused, not read)."""
        row = self.catalog.get(episode_id)
        path = self.root / row.path
        if path.exists() and path.stat().st_size != row.file_size:
            raise DataError(f"{path}: size {path.stat().st_size} B differs from the catalog's {row.file_size} B; "
                            "the file was changed or truncated, run `teleskill data check`")
        if verify and path.exists() and sha256_file(path) != row.sha256:
            raise DataError(f"{path}: checksum mismatch (its SHA-256 differs from the catalog's): the file was "
                            "changed or corrupted since it was recorded; run `teleskill data check`")
        ep = read_episode(path, cameras)
        ep.info.success = row.success
        return ep

    # -- editing -------------------------------------------------------------------------------------
    def set_success(self, episode_id: int, success: bool | None) -> None:
        """Label an episode's outcome (sidecar file first, then the catalog)."""
        path = self.path_of(episode_id)
        atomic_write_text(labels_path(path), json.dumps({"success": success}))
        self.catalog.set_success(episode_id, success)

    def delete(self, episode_id: int) -> Path:
        """Move an episode's file (and label) to ``ROOT/trash/`` and drop its row. Returns the new path."""
        path = self.path_of(episode_id)
        trash = self.root / "trash" / path.parent.name
        trash.mkdir(parents=True, exist_ok=True)
        target = trash / path.name
        if path.exists():
            os.replace(path, target)
        lab = labels_path(path)
        if lab.exists():
            os.replace(lab, labels_path(target))
        self.catalog.remove(episode_id)
        return target

    # -- integrity -----------------------------------------------------------------------------------
    def _episode_files(self) -> list[Path]:
        return sorted((self.root / "episodes").glob("*/ep_*.h5"))

    def _partials(self) -> list[Path]:
        return sorted((self.root / "episodes").glob(f"*/ep_*.h5{PARTIAL_SUFFIX}"))

    def _rel(self, p: Path) -> str:
        return str(p.relative_to(self.root))

    def _scan(self, checksums: bool) -> CheckReport:
        rep = CheckReport()
        rows = {r.path: r for r in self.catalog.query()}
        rep.n_episodes = len(rows)
        files = {self._rel(p): p for p in self._episode_files()}
        for rel, row in rows.items():
            p = self.root / rel
            if rel not in files:
                rep.missing_files.append(rel)
            elif p.stat().st_size != row.file_size:
                rep.size_mismatches.append(rel)
            elif checksums and sha256_file(p) != row.sha256:
                rep.checksum_mismatches.append(rel)
        rep.orphan_files = sorted(set(files) - set(rows))
        if checksums:
            for rel, p in files.items():
                try:
                    read_episode_info(p)
                except DataError as e:
                    rep.unreadable.append((rel, str(e)))
        for p in self._partials():
            (rep.abandoned_partials if _partial_is_abandoned(p) else rep.active_partials).append(self._rel(p))
        return rep

    def check(self) -> CheckReport:
        """Full check: catalog vs files, sizes, SHA-256 checksums, every file's header readable."""
        return self._scan(checksums=True)

    def _row_from_file(self, path: Path) -> EpisodeRow:
        import h5py

        info = read_episode_info(path)
        try:
            with h5py.File(path, "r") as f:
                t = f["timestamp"][()]
                inter = f["intervention"][()].astype(int)
        except (OSError, KeyError) as e:
            raise DataError(f"{path}: episode file is unreadable ({e})") from e
        return EpisodeRow(
            id=info.episode_id, task=info.task, round=info.round, source=info.source, success=info.success,
            length=len(t), duration_s=float(t[-1] - t[0]) if len(t) else 0.0, achieved_hz=info.achieved_hz,
            control_hz=info.control_hz, ticks_over_budget=info.ticks_over_budget, path=self._rel(path),
            file_size=path.stat().st_size, sha256=sha256_file(path), created_unix=info.created_unix,
            software_version=info.software_version, mode_sequence=info.mode_sequence,
            n_interventions=int(np.sum(np.diff(inter, prepend=0) == 1)), seed=info.seed, cameras=info.cameras,
            metadata=info.metadata,
        )

    def reindex(self) -> ReindexReport:
        """Rebuild the catalog from the files, never deleting a readable episode.

        Complete partial files of dead recorders (crash between fsync and rename) are renamed into
        place and catalogued; incomplete ones are removed; partials of live recorders are left alone.
        Unreadable ``.h5`` files are reported and left on disk for inspection.
        """
        rep = ReindexReport()
        for p in self._partials():
            if not _partial_is_abandoned(p):
                continue
            final = p.with_name(p.name.removesuffix(PARTIAL_SUFFIX))
            try:
                read_episode_info(p)
                complete = True
            except DataError:
                complete = False
            if complete and not final.exists():
                os.replace(p, final)
                rep.recovered_partials.append(self._rel(final))
            else:
                p.unlink()
                rep.removed_partials.append(self._rel(p))
            p.with_name(p.name + LOCK_SUFFIX).unlink(missing_ok=True)
        rows = {r.path: r for r in self.catalog.query()}
        seen: set[str] = set()
        max_id = 0
        for p in self._episode_files():
            rel = self._rel(p)
            try:
                new = self._row_from_file(p)
            except DataError as e:
                rep.unreadable.append((rel, str(e)))
                continue
            seen.add(rel)
            max_id = max(max_id, new.id)
            old = rows.get(rel)
            if old is not None and new.success is None:
                new.success = old.success
            if old is None:
                rep.added.append(rel)
            self.catalog.insert(new)
        for rel, row in rows.items():
            if rel not in seen and not (self.root / rel).exists():
                self.catalog.remove(row.id)
                rep.dropped_rows.append(rel)
        self.catalog.bump_ids(max_id)
        rep.catalogued = len(self.catalog.query())
        return rep

    def claim_writer(self, purpose: str) -> None:
        """Claim this repository for ``purpose`` (e.g. ``"teleskill collect pouring"``) until :meth:`close`.

        Raises:
            DataError: another process (or another claim in this one) holds it; the message names it.
        """
        if self._writer_fd is not None:
            return
        path = self.root / "writer.lock"
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 512, 0).decode("utf-8", "replace").strip() or "another process"
            os.close(fd)
            raise DataError(
                f"{self.root} is being written by {holder}; two collections into one repository would record "
                "the same seeds twice. Wait for it to finish (or stop it), or collect into another --repo"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} ({purpose}, since {time.strftime('%Y-%m-%d %H:%M:%S')})".encode(), 0)
        self._writer_fd = fd

    def close(self) -> None:
        if self._writer_fd is not None:
            os.close(self._writer_fd)  # releases the flock
            self._writer_fd = None
        self.catalog.close()

    def __enter__(self) -> Repository:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

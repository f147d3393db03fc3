"""SQLite catalog of the episodes in a repository (WAL mode: safe with concurrent writer processes).

The files are the source of truth; the catalog is an index that
:meth:`teleskill.data.repository.Repository.reindex` can rebuild from them at any time.
"""

from __future__ import annotations

import json
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from teleskill.errors import DataError

_SCHEMA = """
CREATE TABLE IF NOT EXISTS id_reservations (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    reserved_unix REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS episodes (
    id INTEGER PRIMARY KEY,
    task TEXT NOT NULL,
    round INTEGER NOT NULL,
    source TEXT NOT NULL,
    success INTEGER,
    length INTEGER NOT NULL,
    duration_s REAL NOT NULL,
    achieved_hz REAL NOT NULL,
    control_hz REAL NOT NULL,
    ticks_over_budget INTEGER NOT NULL,
    path TEXT NOT NULL UNIQUE,
    file_size INTEGER NOT NULL,
    sha256 TEXT NOT NULL,
    created_unix REAL NOT NULL,
    software_version TEXT NOT NULL,
    mode_sequence TEXT NOT NULL,
    n_interventions INTEGER NOT NULL,
    seed INTEGER,
    cameras TEXT NOT NULL,
    metadata TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS episodes_task ON episodes(task, round, source);
"""


@dataclass
class EpisodeRow:
    """One catalog row. ``path`` is relative to the repository root; ``success`` None = unknown."""

    id: int
    task: str
    round: int
    source: str
    success: bool | None
    length: int
    duration_s: float
    achieved_hz: float
    control_hz: float
    ticks_over_budget: int
    path: str
    file_size: int
    sha256: str
    created_unix: float
    software_version: str
    mode_sequence: list[str]
    n_interventions: int
    seed: int | None
    cameras: dict[str, list[int]]
    metadata: dict[str, Any]


_COLUMNS = [f for f in EpisodeRow.__dataclass_fields__]
_JSON_COLUMNS = ("mode_sequence", "cameras", "metadata")


def _to_db(row: EpisodeRow) -> tuple:
    vals = []
    for c in _COLUMNS:
        v = getattr(row, c)
        if c in _JSON_COLUMNS:
            v = json.dumps(v)
        elif c == "success":
            v = None if v is None else int(v)
        vals.append(v)
    return tuple(vals)


def _from_db(rec: sqlite3.Row) -> EpisodeRow:
    d = dict(rec)
    for c in _JSON_COLUMNS:
        d[c] = json.loads(d[c])
    d["success"] = None if d["success"] is None else bool(d["success"])
    return EpisodeRow(**d)


class Catalog:
    """The ``catalog.sqlite`` of a repository.

    Args:
        path: database file; created when missing.
        busy_timeout_s: how long a writer waits for another process's transaction [s].
    """

    def __init__(self, path: Path, busy_timeout_s: float = 30.0) -> None:
        self.path = path
        try:
            self._db = sqlite3.connect(path, timeout=busy_timeout_s, isolation_level=None)
            self._db.row_factory = sqlite3.Row
            self._db.execute(f"PRAGMA busy_timeout = {int(busy_timeout_s * 1000)}")
            self._db.execute("PRAGMA journal_mode = WAL")
            self._db.execute("PRAGMA synchronous = FULL")
            with self._tx():
                for statement in _SCHEMA.split(";"):
                    if statement.strip():
                        self._db.execute(statement)
        except sqlite3.DatabaseError as e:
            raise DataError(f"{path}: catalog is unreadable ({e}); move it aside and run "
                            "`teleskill data check --reindex` to rebuild it from the episode files") from e

    def _tx(self) -> sqlite3.Connection:
        return _Transaction(self._db)

    def close(self) -> None:
        self._db.close()

    def reserve_id(self) -> int:
        """A new episode id, unique across processes, never reused (even after a delete)."""
        with self._tx():
            new = self._db.execute("INSERT INTO id_reservations(reserved_unix) VALUES (?)", (time.time(),))
            return int(new.lastrowid)

    def bump_ids(self, max_id: int) -> None:
        """Make sure later reservations are above ``max_id`` (after a rebuild from files)."""
        with self._tx():
            cur = self._db.execute("SELECT seq FROM sqlite_sequence WHERE name = 'id_reservations'").fetchone()
            if cur is None:
                self._db.execute("INSERT INTO sqlite_sequence(name, seq) VALUES ('id_reservations', ?)", (max_id,))
            elif cur[0] < max_id:
                self._db.execute("UPDATE sqlite_sequence SET seq = ? WHERE name = 'id_reservations'", (max_id,))

    def insert(self, row: EpisodeRow) -> None:
        """Add or replace the row of episode ``row.id``."""
        cols = ", ".join(_COLUMNS)
        marks = ", ".join("?" for _ in _COLUMNS)
        with self._tx():
            self._db.execute(f"INSERT OR REPLACE INTO episodes ({cols}) VALUES ({marks})", _to_db(row))

    def get(self, episode_id: int) -> EpisodeRow:
        rec = self._db.execute("SELECT * FROM episodes WHERE id = ?", (int(episode_id),)).fetchone()
        if rec is None:
            raise DataError(f"{self.path}: no episode {episode_id}; list them with `teleskill data ls`")
        return _from_db(rec)

    def query(
        self, task: str | None = None, source: str | None = None, round_index: int | None = None,
        success: bool | None = None,
    ) -> list[EpisodeRow]:
        """Rows matching every given filter, ordered by id (``round_index``: the ``round`` column)."""
        where, args = [], []
        for col, val in (("task", task), ("source", source), ("round", round_index)):
            if val is not None:
                where.append(f"{col} = ?")
                args.append(val)
        if success is not None:
            where.append("success = ?")
            args.append(int(success))
        sql = "SELECT * FROM episodes" + (" WHERE " + " AND ".join(where) if where else "") + " ORDER BY id"
        return [_from_db(r) for r in self._db.execute(sql, args).fetchall()]

    def set_success(self, episode_id: int, success: bool | None) -> None:
        with self._tx():
            self._db.execute(
                "UPDATE episodes SET success = ? WHERE id = ?", (None if success is None else int(success), episode_id)
            )

    def remove(self, episode_id: int) -> None:
        with self._tx():
            self._db.execute("DELETE FROM episodes WHERE id = ?", (int(episode_id),))

    def integrity_ok(self) -> bool:
        """SQLite's own integrity check."""
        return self._db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


class _Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT`` (``ROLLBACK`` on error): one writer at a time, across processes."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self._db = db

    def __enter__(self) -> sqlite3.Connection:
        self._db.execute("BEGIN IMMEDIATE")
        return self._db

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self._db.execute("ROLLBACK" if exc_type else "COMMIT")

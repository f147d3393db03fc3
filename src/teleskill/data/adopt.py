"""Adopt a finished episode file recorded elsewhere (a collection worker's private scratch repository).

Parallel collection keeps one writer per repository: workers record into scratch repositories of their
own and send each finished file to the driver, which adopts it here under a fresh id of its repository.
The file's bytes (images compressed by the worker) are kept; only its ``episode_id`` attribute is
rewritten, in memory, before anything reaches the disk. Then the same order as
:meth:`teleskill.data.recorder.EpisodeWriter.save`: partial file (locked), fsync, label sidecar, rename,
catalog row; a crash leaves at worst an abandoned partial that ``teleskill data check --reindex``
recovers (it is complete and carries its new id) or removes.
"""

from __future__ import annotations

import fcntl
import io
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

from teleskill.data.checksum import atomic_write_text, fsync_path
from teleskill.data.episode_file import LOCK_SUFFIX, PARTIAL_SUFFIX, labels_path, read_info
from teleskill.errors import DataError

if TYPE_CHECKING:
    from teleskill.data.repository import Repository


def adopt_episode(repo: Repository, data: bytes, success: bool | None) -> int:
    """Write the episode file ``data`` into ``repo`` under a new id and catalog it.

    Args:
        repo: the repository (this process is its writer).
        data: the bytes of a complete episode file (``.h5``) from another repository.
        success: the episode's success label (its sidecar in the source repository), or None.

    Returns:
        The new episode id.

    Raises:
        DataError: ``data`` is not a complete episode file, or writing it failed (nothing is catalogued).
    """
    import h5py

    buf = io.BytesIO(data)
    try:
        with h5py.File(buf, "r+") as f:
            info = read_info(f, Path("<adopted episode>"))
            episode_id = repo.catalog.reserve_id()
            f.attrs["episode_id"] = episode_id
    except (OSError, KeyError, ValueError) as e:
        raise DataError(f"an episode file sent by a worker is unreadable ({e}); it was not recorded") from e
    final = repo.root / "episodes" / info.task / f"ep_{episode_id:06d}.h5"
    final.parent.mkdir(parents=True, exist_ok=True)
    partial = final.with_name(final.name + PARTIAL_SUFFIX)
    lock = partial.with_name(partial.name + LOCK_SUFFIX)
    fd = os.open(lock, os.O_CREAT | os.O_RDWR, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        try:
            partial.write_bytes(buf.getbuffer())
            fsync_path(partial)
            if success is not None:
                atomic_write_text(labels_path(final), json.dumps({"success": bool(success)}))
            os.replace(partial, final)
            fsync_path(final.parent)
        except OSError as e:
            partial.unlink(missing_ok=True)
            raise DataError(f"{partial}: writing an adopted episode failed ({e}); it was not recorded") from e
    finally:
        lock.unlink(missing_ok=True)
        os.close(fd)
    try:
        repo.catalog.insert(repo._row_from_file(final))
    except Exception as e:
        raise DataError(f"{final} was saved but the catalog was not updated ({e}); "
                        "run `teleskill data check --reindex`") from e
    return episode_id

"""Directories as bytes, so a checkpoint can travel to a worker through Ray's object store."""

from __future__ import annotations

import io
import tarfile
from pathlib import Path

from teleskill.errors import ConfigError


def pack_dir(path: str | Path) -> bytes:
    """The files under ``path`` as an uncompressed tar archive (checkpoint weights do not compress)."""
    root = Path(path)
    if not root.is_dir():
        raise ConfigError(f"{root} is not a directory; the workers need it (a checkpoint?)")
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        tar.add(root, arcname=".")
    return buf.getvalue()


def unpack_dir(data: bytes, dest: str | Path) -> Path:
    """Unpack :func:`pack_dir` output into ``dest`` (created); regular files and folders only."""
    out = Path(dest)
    out.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r") as tar:
        tar.extractall(out, filter="data")
    return out

"""Controller traces: a recorded stream of :class:`ControllerSample` as JSON lines.

Format: the first line is a header ``{"format": "teleskill-controller-trace", "schema_version": 1,
...metadata}``; every further line is one ``ControllerSample.to_dict()`` (tracking frame, timestamps
[s] on the recording loop's clock). Lines are flushed as they are written, so a crash loses at most
the line being written; :func:`read_trace` reports such a truncated or corrupt line by file and line
number instead of returning a silently shortened trace.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

from teleskill.devices.base import ControllerSample
from teleskill.errors import DataError

TRACE_FORMAT = "teleskill-controller-trace"
SCHEMA_VERSION = 1


class TraceWriter:
    """Append controller samples to a trace file as they arrive.

    Args:
        path: output file (``.jsonl``); parent folders are created.
        meta: extra header fields (device name, calibration, operator, ...), JSON-serialisable.
    """

    def __init__(self, path: str | Path, meta: dict[str, Any] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[str] | None = self.path.open("w", encoding="utf-8")
        header = {"format": TRACE_FORMAT, "schema_version": SCHEMA_VERSION, **(meta or {})}
        self._write(header)
        self.count = 0

    def _write(self, obj: dict[str, Any]) -> None:
        if self._f is None:
            raise DataError(f"trace {self.path} is already closed; open a new TraceWriter")
        self._f.write(json.dumps(obj, allow_nan=False) + "\n")
        self._f.flush()

    def append(self, sample: ControllerSample) -> None:
        """Write one sample (ValueError for non-finite numbers: a trace never stores NaN)."""
        self._write(sample.to_dict())
        self.count += 1

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_trace(path: str | Path, samples: Iterable[ControllerSample], meta: dict[str, Any] | None = None) -> Path:
    """Write a whole trace at once; returns the path."""
    with TraceWriter(path, meta) as w:
        for s in samples:
            w.append(s)
    return Path(path)


def read_trace(path: str | Path) -> tuple[dict[str, Any], list[ControllerSample]]:
    """Read a trace: ``(header, samples)``. Raises :class:`teleskill.errors.DataError` naming the file
    and line for a missing file, a wrong header, a newer schema or a corrupt/truncated line."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"controller trace {p} does not exist")
    lines = p.read_text(encoding="utf-8").splitlines()
    if not lines:
        raise DataError(f"controller trace {p} is empty (no header line)")
    try:
        header = json.loads(lines[0])
    except json.JSONDecodeError as e:
        raise DataError(f"{p}:1: the header is not JSON ({e}); is this a teleskill controller trace?") from e
    if not isinstance(header, dict) or header.get("format") != TRACE_FORMAT:
        raise DataError(f"{p}:1: not a teleskill controller trace (header {lines[0][:80]!r})")
    version = header.get("schema_version")
    if not isinstance(version, int) or version > SCHEMA_VERSION:
        raise DataError(
            f"{p}: trace schema version {version!r} is newer than this teleskill reads ({SCHEMA_VERSION}); "
            "upgrade teleskill"
        )
    samples: list[ControllerSample] = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            samples.append(ControllerSample.from_dict(json.loads(line)))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError, IndexError) as e:
            raise DataError(
                f"{p}:{n}: corrupt or truncated trace line ({type(e).__name__}: {e}); "
                "re-record the trace or cut the file before this line"
            ) from e
    stamps = [s.timestamp for s in samples]
    if any(b < a for a, b in zip(stamps, stamps[1:], strict=False)):
        raise DataError(f"{p}: sample timestamps go backwards; the trace is corrupt")
    return header, samples

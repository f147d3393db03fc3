"""A minimal writer of TensorBoard-compatible event files (scalars only), without the tensorboard package.

Format: a TFRecord stream (``uint64 length, uint32 masked crc32c(length), data, uint32 masked
crc32c(data)``) of ``Event`` protocol buffers (``wall_time`` = 1, ``step`` = 2, ``file_version`` = 3,
``summary`` = 5; ``Summary.value`` = 1; ``Value.tag`` = 1, ``Value.simple_value`` = 2), hand-encoded.
"""

from __future__ import annotations

import socket
import struct
import time
from pathlib import Path


def _crc32c_table() -> list[int]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return table


_TABLE = _crc32c_table()


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli) of ``data``."""
    c = 0xFFFFFFFF
    for b in data:
        c = _TABLE[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def _masked_crc(data: bytes) -> int:
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _varint(n: int) -> bytes:
    out = bytearray()
    n &= (1 << 64) - 1
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _field_bytes(num: int, payload: bytes) -> bytes:
    return _varint(num << 3 | 2) + _varint(len(payload)) + payload


def _event(wall_time: float, step: int, body: bytes) -> bytes:
    return _varint(1 << 3 | 1) + struct.pack("<d", wall_time) + _varint(2 << 3) + _varint(step) + body


class EventWriter:
    """Appends scalar summaries to ``<logdir>/events.out.tfevents.<time>.<host>`` (readable by TensorBoard)."""

    def __init__(self, logdir: str | Path) -> None:
        d = Path(logdir)
        d.mkdir(parents=True, exist_ok=True)
        self.path = d / f"events.out.tfevents.{int(time.time())}.{socket.gethostname()}"
        self._f = open(self.path, "ab")  # kept open for the run; closed by close()
        self._write(_event(time.time(), 0, _field_bytes(3, b"brain.Event:2")))

    def _write(self, data: bytes) -> None:
        header = struct.pack("<Q", len(data))
        self._f.write(header + struct.pack("<I", _masked_crc(header)) + data + struct.pack("<I", _masked_crc(data)))

    def add_scalars(self, step: int, values: dict[str, float]) -> None:
        """Write one event holding ``tag -> value`` scalars at ``step``."""
        summary = b"".join(
            _field_bytes(1, _field_bytes(1, tag.encode()) + _varint(2 << 3 | 5) + struct.pack("<f", float(v)))
            for tag, v in values.items()
        )
        self._write(_event(time.time(), step, _field_bytes(5, summary)))
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def read_scalars(path: str | Path) -> list[tuple[int, str, float]]:
    """Parse an event file written by :class:`EventWriter` -> ``[(step, tag, value), ...]`` (checks CRCs)."""
    data = Path(path).read_bytes()
    out: list[tuple[int, str, float]] = []
    i = 0
    while i < len(data):
        (n,) = struct.unpack_from("<Q", data, i)
        rec = data[i + 12 : i + 12 + n]
        if struct.unpack_from("<I", data, i + 12 + n)[0] != _masked_crc(rec):
            raise ValueError(f"{path}: bad record checksum at byte {i}")
        i += 16 + n
        step, j = 0, 0
        while j < len(rec):
            key, j = _read_varint(rec, j)
            num, wt = key >> 3, key & 7
            if wt == 1:
                j += 8
            elif wt == 0:
                val, j = _read_varint(rec, j)
                if num == 2:
                    step = val
            else:
                ln, j = _read_varint(rec, j)
                if num == 5:
                    out += [(step, t, v) for t, v in _parse_summary(rec[j : j + ln])]
                j += ln
    return out


def _read_varint(b: bytes, i: int) -> tuple[int, int]:
    shift = val = 0
    while True:
        c = b[i]
        i += 1
        val |= (c & 0x7F) << shift
        shift += 7
        if not c & 0x80:
            return val, i


def _parse_summary(b: bytes) -> list[tuple[str, float]]:
    vals, i = [], 0
    while i < len(b):
        _, i = _read_varint(b, i)
        ln, i = _read_varint(b, i)
        v, tag, val = b[i : i + ln], "", 0.0
        j = 0
        while j < len(v):
            key, j = _read_varint(v, j)
            if key >> 3 == 1:
                n, j = _read_varint(v, j)
                tag = v[j : j + n].decode()
                j += n
            else:
                (val,) = struct.unpack_from("<f", v, j)
                j += 4
        vals.append((tag, val))
        i += ln
    return vals

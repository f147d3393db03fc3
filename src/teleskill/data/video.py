"""MP4 writing and decoding with PyAV (libx264, falling back to mpeg4 where x264 is missing)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from fractions import Fraction
from pathlib import Path

import numpy as np

from teleskill.errors import DataError


def pick_codec() -> str:
    """``"libx264"`` when this PyAV build has it, else ``"mpeg4"``."""
    import av

    return "libx264" if "libx264" in av.codecs_available else "mpeg4"


class Mp4Writer:
    """Encode uint8 (H, W, 3) RGB frames into an mp4 at a constant ``fps`` [Hz].

    Height and width must be even (yuv420p). Use as a context manager; :attr:`frames` counts frames written.
    """

    def __init__(self, path: str | Path, fps: float, height: int, width: int, crf: int = 23) -> None:
        import av

        if height % 2 or width % 2:
            raise DataError(f"video frames must have even height and width for yuv420p, got {height}x{width}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.codec = pick_codec()
        self._out = av.open(str(self.path), mode="w")
        self._stream = self._out.add_stream(self.codec, rate=Fraction(fps).limit_denominator(1000))
        self._stream.height, self._stream.width, self._stream.pix_fmt = height, width, "yuv420p"
        if self.codec == "libx264":
            self._stream.options = {"crf": str(crf), "g": "2", "preset": "veryfast"}
        self.frames = 0

    def write(self, image: np.ndarray) -> None:
        import av

        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
        for packet in self._stream.encode(frame):
            self._out.mux(packet)
        self.frames += 1

    def close(self) -> None:
        for packet in self._stream.encode():
            self._out.mux(packet)
        self._out.close()

    def __enter__(self) -> Mp4Writer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_mp4(path: str | Path, frames: Iterable[np.ndarray], fps: float) -> int:
    """Write frames (uint8 (H, W, 3) RGB, all one size) to ``path``; returns the number written."""
    it = iter(frames)
    first = next(it, None)
    if first is None:
        raise DataError(f"{path}: no frames to write")
    with Mp4Writer(path, fps, first.shape[0], first.shape[1]) as w:
        w.write(first)
        for f in it:
            w.write(f)
    return w.frames


def decode_mp4(path: str | Path) -> Iterator[np.ndarray]:
    """Yield the decoded frames of an mp4 as uint8 (H, W, 3) RGB."""
    import av

    try:
        with av.open(str(path)) as f:
            for frame in f.decode(video=0):
                yield frame.to_ndarray(format="rgb24")
    except av.error.FFmpegError as e:
        raise DataError(f"{path}: video cannot be decoded ({e})") from e


def count_frames(path: str | Path) -> int:
    """Number of frames that decode from ``path``."""
    return sum(1 for _ in decode_mp4(path))

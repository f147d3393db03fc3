"""Replay a recorded controller trace as a live device, at its original timing.

The first :meth:`ReplayDevice.read` fixes ``t0`` (loop time); afterwards ``read(now)`` returns the
latest sample whose time since the trace's first sample is ``<= now - t0``, re-stamped to ``now``.
After the last sample the device keeps returning it with the trigger released (so the teleop step
holds the arm) and zero velocity, and :attr:`ReplayDevice.finished` becomes True. The other buttons keep
their last recorded state, so the end of a replay never fakes a grip toggle or a menu press.
"""

from __future__ import annotations

import bisect
import dataclasses
from pathlib import Path

import numpy as np

from teleskill.devices.base import ControllerSample, Device
from teleskill.devices.trace import read_trace
from teleskill.errors import DataError


class ReplayDevice(Device):
    """A :class:`Device` that plays back a trace file or a list of samples.

    Args:
        source: a trace file (see :mod:`teleskill.devices.trace`) or samples in time order.
    """

    def __init__(self, source: str | Path | list[ControllerSample]) -> None:
        self._source = source
        self._samples: list[ControllerSample] = []
        self._offsets: list[float] = []
        self._t0: float | None = None
        self.finished = False
        self.header: dict = {}

    def connect(self) -> None:
        """Load the trace (DataError for a missing, empty or corrupt one)."""
        if isinstance(self._source, list):
            samples = list(self._source)
        else:
            self.header, samples = read_trace(self._source)
        if not samples:
            raise DataError(f"controller trace {self._source} holds no samples; record one first")
        first = samples[0].timestamp
        self._samples = samples
        self._offsets = [s.timestamp - first for s in samples]
        self._t0 = None
        self.finished = False

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample [s]."""
        return self._offsets[-1] if self._offsets else 0.0

    def read(self, now: float) -> ControllerSample:
        if not self._samples:
            self.connect()
        if self._t0 is None:
            self._t0 = now
        elapsed = now - self._t0
        i = max(bisect.bisect_right(self._offsets, elapsed + 1e-9) - 1, 0)  # 1 ns: float rounding
        sample = self._samples[i]
        if elapsed > self._offsets[-1] + 1e-9 and i == len(self._samples) - 1:
            self.finished = True
            return dataclasses.replace(sample, timestamp=now, trigger=0.0, linear_velocity=np.zeros(3))
        return dataclasses.replace(sample, timestamp=now)

    def close(self) -> None:
        self._t0 = None

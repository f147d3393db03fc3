"""Control-loop cadence statistics and the one-line live status of a teleoperation session.

:class:`LoopCadence` measures the wall-clock time of each control tick against its budget (the control
period) and reports the achieved rate and the ticks over budget, like ``lerobot-record``'s cadence
report. :class:`StatusLine` renders a single carriage-return line to a text stream (the terminal).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import TextIO

_AXES = ("x", "y", "z", "alpha", "beta", "gamma")


@dataclass
class CadenceReport:
    """Cadence of one episode.

    Attributes:
        ticks: number of control ticks.
        achieved_hz: ticks per wall-clock second of the episode [Hz].
        mean_tick_ms: mean compute time of a tick, excluding the wait for the next tick [ms].
        max_tick_ms: slowest tick [ms].
        late_ticks: ticks whose compute time exceeded the control period.
        budget_ms: the control period [ms].
    """

    ticks: int
    achieved_hz: float
    mean_tick_ms: float
    max_tick_ms: float
    late_ticks: int
    budget_ms: float

    def summary(self) -> str:
        return (
            f"cadence: {self.ticks} ticks at {self.achieved_hz:.1f} Hz, tick {self.mean_tick_ms:.1f} ms mean / "
            f"{self.max_tick_ms:.1f} ms max, {self.late_ticks} over the {self.budget_ms:.1f} ms budget"
        )


class LoopCadence:
    """Accumulates tick timings. Call :meth:`tick_done` after each tick's work, before the wait.

    Args:
        period_s: control period [s], the per-tick budget.
        clock: monotonic clock [s] (``time.perf_counter`` by default; injectable for tests).
    """

    def __init__(self, period_s: float, clock=time.perf_counter):
        self.period_s = period_s
        self._clock = clock
        self.reset()

    def reset(self) -> None:
        self._start: float | None = None
        self._tick_start: float | None = None
        self._durations: list[float] = []

    def tick_start(self) -> None:
        now = self._clock()
        if self._start is None:
            self._start = now
        self._tick_start = now

    def tick_done(self) -> float:
        """Mark the end of a tick's work; returns its duration [s]."""
        if self._tick_start is None:
            raise RuntimeError("LoopCadence.tick_done without tick_start")
        end = self._clock()
        d = end - self._tick_start
        self._durations.append(d)
        self._tick_start = None
        return d

    @property
    def late_ticks(self) -> int:
        return sum(d > self.period_s for d in self._durations)

    @property
    def ticks(self) -> int:
        return len(self._durations)

    def achieved_hz(self) -> float:
        if self._start is None or self.ticks == 0:
            return 0.0
        elapsed = max(self._clock() - self._start, 1e-9)
        return self.ticks / elapsed

    def report(self) -> CadenceReport:
        d = self._durations or [0.0]
        return CadenceReport(
            ticks=self.ticks,
            achieved_hz=self.achieved_hz(),
            mean_tick_ms=1e3 * sum(d) / len(d),
            max_tick_ms=1e3 * max(d),
            late_ticks=self.late_ticks,
            budget_ms=1e3 * self.period_s,
        )


def clipping_axes(clipped) -> str:
    """Names of the clipped constraint axes (``x y z alpha beta gamma``) or ``-`` when none."""
    if clipped is None:
        return "-"
    names = [n for n, c in zip(_AXES, clipped, strict=False) if c]
    return ",".join(names) if names else "-"


class StatusLine:
    """A single live status line rewritten in place with ``\\r``.

    Args:
        stream: where to write (stderr by default); nothing is written when ``enabled`` is False.
        min_interval_s: minimum wall time between redraws [s].
    """

    def __init__(self, stream: TextIO | None = None, enabled: bool = True, min_interval_s: float = 0.1):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.min_interval_s = min_interval_s
        self._last = -1e9
        self._width = 0

    @staticmethod
    def format(*, hz: float, late: int, engaged: bool, mode: str, clipped, episode: int,
               steps: int, recording: bool, hold_reason: str | None) -> str:
        """The status text (also used by tests and the web console)."""
        dm = "HELD" if engaged else "released"
        rec = f"REC {steps:4d}" if recording else "idle    "
        hold = f" hold: {hold_reason}" if hold_reason else ""
        return (
            f"ep {episode:3d} | {rec} | {hz:5.1f} Hz late {late:3d} | dead-man {dm:8s} | mode {mode:8s} | "
            f"clip {clipping_axes(clipped)}{hold}"
        )

    def update(self, text: str, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < self.min_interval_s:
            return
        self._last = now
        pad = max(self._width - len(text), 0)
        self._width = len(text)
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()

    def message(self, text: str) -> None:
        """Print a full line (ends the live line first)."""
        if not self.enabled:
            return
        self.stream.write("\r" + " " * self._width + "\r" + text + "\n")
        self.stream.flush()
        self._width = 0

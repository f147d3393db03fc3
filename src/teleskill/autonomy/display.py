"""Live display of an autonomous run: a terminal sparkline of xi_hat and the speed factor, and rerun.

The terminal line (rewritten in place, at most ``refresh_hz`` times a second) shows the last
``width`` ticks of the normalised skill uncertainty ``xi_hat`` in [0, 1] and of the speed factor
``s = 1 / (1 + xi_hat)`` as block characters, plus who is in control. When the optional ``rerun``
package (``rerun-sdk``) is installed and ``use_rerun`` is set, every tick is also logged as the
scalars ``xi_hat`` and ``speed_factor`` with the loop time as the timeline.
"""

from __future__ import annotations

import importlib.util
import math
import sys
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, TextIO

from teleskill.config import Config, num

BLOCKS = "▁▂▃▄▅▆▇█"


def sparkline(values: list[float], lo: float = 0.0, hi: float = 1.0) -> str:
    """One block character per value, scaled from ``lo`` to ``hi``; a space for NaN / missing."""
    out = []
    for v in values:
        if v is None or not math.isfinite(v):
            out.append(" ")
            continue
        f = (min(max(v, lo), hi) - lo) / (hi - lo)
        out.append(BLOCKS[min(int(f * len(BLOCKS)), len(BLOCKS) - 1)])
    return "".join(out)


@dataclass
class DisplayConfig(Config):
    """Settings of :class:`LiveDisplay`.

    Attributes:
        width: ticks shown in each sparkline.
        refresh_hz: terminal redraws per second (wall clock).
        use_rerun: also log to rerun when the ``rerun`` package is installed.
    """

    width: int = num(60, ge=1, le=1000)
    refresh_hz: float = num(5.0, gt=0.0, le=1e9)
    use_rerun: bool = True


class LiveDisplay:
    """Receives every control tick from :class:`teleskill.autonomy.rollout.Rollout` (``update``).

    Args:
        config: :class:`DisplayConfig`.
        stream: where the terminal line goes (default: stderr).
    """

    def __init__(self, config: DisplayConfig | None = None, stream: TextIO | None = None) -> None:
        self.config = config or DisplayConfig()
        self.stream = stream or sys.stderr
        self.xi_hat: deque[float] = deque(maxlen=self.config.width)
        self.speed: deque[float] = deque(maxlen=self.config.width)
        self._last_draw = -math.inf
        self._rr: Any = None
        if self.config.use_rerun and importlib.util.find_spec("rerun") is not None:
            import rerun as rr

            rr.init("teleskill_run", spawn=True)
            self._rr = rr

    @property
    def rerun_enabled(self) -> bool:
        """Whether ticks are logged to rerun."""
        return self._rr is not None

    def line(self, t: float, controller: str) -> str:
        """The status line for the current history."""
        last = next((v for v in reversed(self.xi_hat) if math.isfinite(v)), math.nan)
        s_last = next((v for v in reversed(self.speed) if math.isfinite(v)), math.nan)
        return (f"t={t:6.1f}s {controller:<10} xi_hat {sparkline(list(self.xi_hat))} {last:4.2f} | "
                f"speed {sparkline(list(self.speed))} {s_last:4.2f}")

    def update(self, t: float, xi_hat: float | None, speed_factor: float | None, controller: str) -> None:
        """One tick: loop time ``t`` [s], ``xi_hat`` / ``speed_factor`` (None when not computed)."""
        xh = math.nan if xi_hat is None else float(xi_hat)
        sf = math.nan if speed_factor is None else float(speed_factor)
        self.xi_hat.append(xh)
        self.speed.append(sf)
        if self._rr is not None:
            self._log_rerun(t, xh, sf)
        now = time.monotonic()
        if now - self._last_draw >= 1.0 / self.config.refresh_hz:
            self._last_draw = now
            self.stream.write("\r" + self.line(t, controller))
            self.stream.flush()

    def _log_rerun(self, t: float, xi_hat: float, speed_factor: float) -> None:
        rr = self._rr
        scalar = getattr(rr, "Scalars", None) or rr.Scalar  # rerun >= 0.23 renamed Scalar to Scalars
        if hasattr(rr, "set_time"):  # rerun >= 0.23
            rr.set_time("loop_time", duration=t)
        else:
            rr.set_time_seconds("loop_time", t)
        for name, v in (("xi_hat", xi_hat), ("speed_factor", speed_factor)):
            if math.isfinite(v):
                rr.log(name, scalar(v))

    def close(self) -> None:
        """End the terminal line."""
        self.stream.write("\n")
        self.stream.flush()

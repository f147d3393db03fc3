"""Live display: sparkline scaling, the throttled terminal line, the optional rerun logging."""

import importlib.machinery
import io
import math
import sys
import types

from teleskill.autonomy.display import BLOCKS, DisplayConfig, LiveDisplay, sparkline


def test_sparkline_scales_and_marks_missing():
    assert sparkline([0.0, 1.0, math.nan, 0.5, 2.0, -1.0]) == BLOCKS[0] + BLOCKS[-1] + " " + BLOCKS[4] + BLOCKS[-1] + BLOCKS[0]
    assert sparkline([]) == ""


def test_line_shows_latest_values_and_history_width():
    out = io.StringIO()
    d = LiveDisplay(DisplayConfig(width=5, refresh_hz=1e9, use_rerun=False), stream=out)
    for i in range(8):
        d.update(i / 30, i / 10, 1 / (1 + i / 10), "robot")
    d.update(0.3, None, None, "operator")
    assert len(d.xi_hat) == 5
    last = out.getvalue().split("\r")[-1]
    assert "operator" in last and "0.70" in last and f"{1 / 1.7:4.2f}" in last
    d.close()
    assert out.getvalue().endswith("\n")


def test_redraws_are_throttled():
    out = io.StringIO()
    d = LiveDisplay(DisplayConfig(refresh_hz=0.001, use_rerun=False), stream=out)
    for i in range(50):
        d.update(i, 0.1, 0.9, "robot")
    assert out.getvalue().count("\r") == 1


def test_rerun_logging_when_installed(monkeypatch):
    logged, times = [], []
    rr = types.ModuleType("rerun")
    rr.__spec__ = importlib.machinery.ModuleSpec("rerun", None)
    rr.init = lambda *a, **k: None
    rr.Scalars = lambda v: ("scalar", v)
    rr.set_time = lambda name, duration: times.append((name, duration))
    rr.log = lambda path, value: logged.append((path, value))
    monkeypatch.setitem(sys.modules, "rerun", rr)
    d = LiveDisplay(DisplayConfig(), stream=io.StringIO())
    assert d.rerun_enabled
    d.update(1.5, 0.25, 0.8, "robot")
    d.update(1.6, None, None, "operator")
    assert logged == [("xi_hat", ("scalar", 0.25)), ("speed_factor", ("scalar", 0.8))]
    assert times == [("loop_time", 1.5), ("loop_time", 1.6)]

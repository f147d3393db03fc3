"""Fail-safe latencies of the real-hardware driver against the fake ur_rtde controller (tests/fakes).

Measures, over ``--trials`` runs each: the time from the caller's last ``speed_j`` to the control
thread's ``speedStop`` (stale command, timeout 0.1 s); the time from a dropped connection to
``speedStop`` and a latched fault; the time for a refused connection to raise; and the control
thread's achieved rate. Prints human-readable lines, then one JSON object as the last line.
The fake has no network, so these are the driver's own reaction times, not the controller's.

Usage: ``.venv/bin/python benchmarks/ur_fail_safe.py [--trials 20] [--rate 500]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from fakes import rtde_control, rtde_receive, rtde_world, ur_server  # noqa: E402
from teleskill.errors import ConnectionLostError  # noqa: E402
from teleskill.robots.robotiq import RobotiqConfig
from teleskill.robots.ur_rtde_robot import (
    UR3Config,  # noqa: E402
    UR3Robot,  # noqa: E402
)

sys.modules["rtde_control"], sys.modules["rtde_receive"] = rtde_control, rtde_receive


def _wait(pred, timeout: float = 2.0) -> float:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            raise RuntimeError("timed out")
        time.sleep(0.0005)
    return time.monotonic()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--rate", type=float, default=500.0)
    args = ap.parse_args()
    cfg = UR3Config(host=rtde_world.HOST, rtde_frequency_hz=args.rate)
    stale, drop, refused, silent, rates = [], [], [], [], []
    mute = ur_server.serve_on_free_host(ur_server.silent)  # accepts on 30004, never answers RTDE
    for _ in range(args.trials):
        world = rtde_world.add(rtde_world.HOST)
        robot = UR3Robot(cfg, RobotiqConfig(enabled=False))
        robot.connect()
        robot.speed_j(np.full(6, 0.01))
        t_cmd = time.monotonic()
        n0 = len(world.names())
        t_stop = _wait(lambda r=robot: r.stale_stops > 0)
        rates.append((world.names().count("speedJ")) / max(t_stop - t_cmd, 1e-9))
        stale.append(t_stop - t_cmd)
        robot.speed_j(np.full(6, 0.01))
        _wait(lambda w=world, n=n0: len(w.names()) > n + 2)
        t_drop = time.monotonic()
        world.connected = False
        t_fault = _wait(lambda r=robot: not r.is_connected)
        drop.append(t_fault - t_drop)
        robot.close()
        t0 = time.monotonic()
        try:
            UR3Robot(UR3Config(host="127.0.0.3"), RobotiqConfig(enabled=False)).connect()
        except ConnectionLostError:
            refused.append(time.monotonic() - t0)
        t0 = time.monotonic()
        try:
            UR3Robot(UR3Config(host=mute.host), RobotiqConfig(enabled=False)).connect()
        except ConnectionLostError:
            silent.append(time.monotonic() - t0)
    mute.close()
    res = {
        "control_rate_hz": float(np.median(rates)),
        "stale_to_stop_ms_p50": 1e3 * float(np.median(stale)),
        "stale_to_stop_ms_max": 1e3 * float(np.max(stale)),
        "drop_to_fault_ms_p50": 1e3 * float(np.median(drop)),
        "drop_to_fault_ms_max": 1e3 * float(np.max(drop)),
        "refused_ms_max": 1e3 * float(np.max(refused)),
        "silent_peer_to_error_ms_max": 1e3 * float(np.max(silent)),
        "silent_peer_errors": len(silent),
        "trials": args.trials,
    }
    print(f"control thread {res['control_rate_hz']:.0f} Hz (asked {args.rate:.0f})")
    print(f"stale command -> speedStop: p50 {res['stale_to_stop_ms_p50']:.1f} ms, max {res['stale_to_stop_ms_max']:.1f} ms"
          " (timeout 100 ms)")  # fmt: skip
    print(f"dropped connection -> fault: p50 {res['drop_to_fault_ms_p50']:.1f} ms, max {res['drop_to_fault_ms_max']:.1f} ms")
    print(f"refused connection -> error: max {res['refused_ms_max']:.2f} ms")
    print(f"peer accepting but silent on RTDE -> error: max {res['silent_peer_to_error_ms_max']:.0f} ms "
          f"({len(silent)}/{args.trials}; robot.connect_timeout_s = 1 s)")
    print(json.dumps(res))


if __name__ == "__main__":
    main()

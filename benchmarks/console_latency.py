"""Console figures: hub publish cost in the control loop, JPEG cost, and pause latency through a real browser.

Runs the demo feeder (MuJoCo sim when importable, else the stand-in) behind the console, opens it in
headless Chromium, waits for a help request, optionally saves a screenshot, then clicks "pause robot"
several times and measures click -> hub paused and hub paused -> first zero joint-velocity command.

    .venv/bin/python benchmarks/console_latency.py [--screenshot docs/console.png] [--stand-in]

Last line: one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from teleskill.console.browser import HeadlessChromium
from teleskill.console.feeder import DemoFeeder, FeederConfig
from teleskill.console.hub import ConsoleHub
from teleskill.console.server import _JpegCache, serve_console

STATE = "window.teleskillConsole"


def hub_costs() -> dict:
    hub = ConsoleHub()
    subs = [hub.subscribe(), hub.subscribe()]
    n = 20_000
    t0 = time.perf_counter()
    for k in range(n):
        hub.publish_tick(k / 30, xi_hat=0.3, speed_factor=0.77, mode="forward", gripper=1.0, controller="robot", episode=0, round_index=0, task="pouring")
    tick_us = (time.perf_counter() - t0) / n * 1e6
    img = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    t0 = time.perf_counter()
    for k in range(500):
        hub.publish_frame(img, k / 30)
    frame_us = (time.perf_counter() - t0) / 500 * 1e6
    cache = _JpegCache()
    t0 = time.perf_counter()
    for _ in range(50):
        cache._seq = -1
        cache.encode(hub.latest_frame())
    jpeg_ms = (time.perf_counter() - t0) / 50 * 1e3
    for s in subs:
        hub.unsubscribe(s)
    return {"publish_tick_us": round(tick_us, 2), "publish_frame_240x320_us": round(frame_us, 1),
            "jpeg_240x320_ms": round(jpeg_ms, 2)}


def click(browser: HeadlessChromium, element_id: str) -> float:
    box = browser.evaluate(f"(() => {{ const r = document.getElementById('{element_id}').getBoundingClientRect();"
                           f" return [r.x + r.width / 2, r.y + r.height / 2]; }})()")
    t = time.time()
    for kind in ("mousePressed", "mouseReleased"):
        browser.send("Input.dispatchMouseEvent", {"type": kind, "x": box[0], "y": box[1], "button": "left",
                                                  "clickCount": 1})
    return t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--screenshot", default="", help="save a PNG of the console during a help request")
    ap.add_argument("--stand-in", action="store_true", help="use the kinematic stand-in workcell")
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()

    out = hub_costs()
    hub = ConsoleHub()
    server = serve_console(hub, port=0)
    feeder = DemoFeeder(hub, FeederConfig(episode_s=8.0, rise_at=0.2, use_sim=not args.stand_in)).start()
    click_ms, zero_ms, extra_ticks = [], [], []
    try:
        t0 = time.monotonic()
        browser = HeadlessChromium(width=1280, height=820)
        out["browser_start_s"] = round(time.monotonic() - t0, 2)
        with browser:
            browser.navigate(server.url)
            browser.wait_for(f"{STATE} && {STATE}.connected && {STATE}.frames >= 2", 20)
            browser.wait_for(f"{STATE}.bannerShown", 60)
            if args.screenshot:  # while the help banner is up (before the simulated operator takes over)
                time.sleep(0.3)
                out["screenshot"] = str(browser.screenshot(args.screenshot))
                out["screenshot_banner_shown"] = browser.evaluate(f"{STATE}.bannerShown")
            browser.wait_for(f"{STATE}.events.some(e => e.kind === 'takeover')", 60)
            ticks0, wall0 = feeder.ticks, time.monotonic()
            time.sleep(2.0)
            out["loop_hz"] = round((feeder.ticks - ticks0) / (time.monotonic() - wall0), 1)
            for _ in range(args.trials):
                clicked = click(browser, "pause")
                while not hub.paused:
                    time.sleep(0.0005)
                ev = [e for e in hub.events() if e["kind"] == "pause"][-1]
                time.sleep(0.5)
                after = [(w, qd) for w, _, qd, _ in feeder.commands if w > ev["wall"]]
                click_ms.append((ev["wall"] - clicked) * 1e3)
                zero_ms.append((next(w for w, qd in after if np.all(qd == 0)) - ev["wall"]) * 1e3)
                extra_ticks.append(sum(bool(np.any(qd != 0)) for _, qd in after))
                click(browser, "resume")
                browser.wait_for("document.getElementById('paused-banner').hidden", 5)
                time.sleep(0.5)
    finally:
        feeder.stop()
        server.stop()
    out.update({
        "workcell": type(feeder.workcell).__name__,
        "control_period_ms": round(feeder.robot.control_period_s * 1e3, 1),
        "click_to_hub_paused_ms_median": round(statistics.median(click_ms), 1),
        "click_to_hub_paused_ms_max": round(max(click_ms), 1),
        "paused_to_zero_command_ms_median": round(statistics.median(zero_ms), 1),
        "paused_to_zero_command_ms_max": round(max(zero_ms), 1),
        "nonzero_commands_after_pause_max": max(extra_ticks),
        "trials": args.trials,
    })
    for k, v in out.items():
        print(f"{k}: {v}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()

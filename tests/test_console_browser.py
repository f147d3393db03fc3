"""The console in a real headless Chromium (Debian's ``chromium``), fed by the scripted simulated run."""

import time

import numpy as np
import pytest

from teleskill.console.browser import HeadlessChromium
from teleskill.console.feeder import DemoFeeder, FeederConfig
from teleskill.console.hub import ConsoleHub
from teleskill.console.server import generate_token, serve_console

STATE = "window.teleskillConsole"


@pytest.fixture(scope="module")
def rig():
    hub = ConsoleHub()
    token = generate_token()  # a token on loopback too: proves the page carries it on every request
    server = serve_console(hub, port=0, token=token)
    feeder = DemoFeeder(hub, FeederConfig(episode_s=5.0, rise_at=0.2)).start()
    browser = HeadlessChromium(width=1280, height=820)
    try:
        browser.navigate(server.url)
        yield hub, server, feeder, browser
    finally:
        browser.close()
        feeder.stop()
        server.stop()
    assert feeder.error is None


def click(browser, element_id):
    box = browser.evaluate(f"(() => {{ const r = document.getElementById('{element_id}').getBoundingClientRect();"
                           f" return [r.x + r.width / 2, r.y + r.height / 2]; }})()")
    for kind in ("mousePressed", "mouseReleased"):
        browser.send("Input.dispatchMouseEvent",
                     {"type": kind, "x": box[0], "y": box[1], "button": "left", "clickCount": 1})


def test_page_streams_plot_points_frames_and_shows_help_banner(rig):
    hub, _, _, browser = rig
    browser.wait_for(f"{STATE} && {STATE}.connected", 10)
    first = browser.wait_for(f"{STATE}.points", 10)
    browser.wait_for(f"{STATE}.points >= {first} + 20", 10)  # new points keep arriving
    assert browser.wait_for(f"{STATE}.frames >= 2", 10)  # camera frames load through the token check
    # the size of the last frame that loaded (read at its load event: between frames the <img> may already be
    # fetching the next one, and then its naturalWidth reads 0)
    assert browser.evaluate("document.getElementById('frame-info').textContent") == "320\u00d7240"
    browser.wait_for(f"{STATE}.bannerShown", 15)
    assert browser.evaluate("!document.getElementById('help-banner').hidden")
    assert "asks for help" in browser.evaluate("document.getElementById('help-banner').innerText")
    assert any(e["kind"] == "help_request" for e in hub.events())
    assert browser.evaluate(f"{STATE}.beeps") >= 1  # the WebAudio beep was played
    assert browser.evaluate(f"{STATE}.events.some(e => e.kind === 'help_request')")
    tick = browser.evaluate(f"{STATE}.lastTick")
    assert tick["task"] == "pouring" and tick["controller"] in ("robot", "operator")
    assert browser.evaluate("document.getElementById('episode').textContent") == str(tick["episode"])
    assert browser.console_errors() == []


def test_pause_button_stops_the_robot_within_one_tick_and_resume_restarts(rig):
    hub, _, feeder, browser = rig
    browser.wait_for(f"{STATE}.connected", 10)
    assert not hub.paused and np.any(feeder.commands[-1][2] != 0)
    clicked = time.time()
    click(browser, "pause")
    deadline = time.monotonic() + 5
    while not hub.paused and time.monotonic() < deadline:
        time.sleep(0.002)
    assert hub.paused
    pause_ev = [e for e in hub.events() if e["kind"] == "pause"][-1]
    assert pause_ev["detail"]["source"] == "console" and pause_ev["wall"] >= clicked
    time.sleep(0.4)
    after = [(qd, seen) for w, _, qd, seen in feeder.commands if w > pause_ev["wall"]]
    assert len(after) >= 3
    # within one control tick: at most the command of the tick already in flight is non-zero, every
    # tick that read the pause flag commanded exactly zero
    assert all(np.any(qd != 0) == (not seen) for qd, seen in after)
    assert not after[0][1] or all(seen for _, seen in after[1:])
    assert all(seen for _, seen in after[1:]) and np.all(after[1][0] == 0)
    q = feeder.robot.state().q.copy()
    time.sleep(0.2)
    assert np.allclose(feeder.robot.state().q, q, atol=1e-3)  # holds still while paused (< 1 mrad drift)
    browser.wait_for("!document.getElementById('paused-banner').hidden", 5)
    assert browser.evaluate("document.getElementById('pause').disabled")
    browser.wait_for("document.getElementById('controller').textContent === 'paused'", 5)
    click(browser, "resume")
    browser.wait_for("document.getElementById('paused-banner').hidden", 5)
    assert not hub.paused
    assert [e["kind"] for e in hub.events() if e["kind"] in ("pause", "resume")][-2:] == ["pause", "resume"]
    time.sleep(0.2)
    assert np.any(feeder.commands[-1][2] != 0)  # moving again

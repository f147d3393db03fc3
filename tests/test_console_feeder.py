import time

import numpy as np
import pytest

from teleskill.autonomy.alerts import AlertPolicy
from teleskill.console.feeder import DemoFeeder, FeederConfig
from teleskill.console.hub import ConsoleHub
from teleskill.console.standin import StandInWorkcell
from teleskill.devices.base import ControllerSample, Device
from teleskill.errors import ConnectionLostError


class RecordingDevice(Device):
    def __init__(self):
        self.calls = []

    def connect(self):
        pass

    def read(self, now):
        return ControllerSample(timestamp=now)

    def haptic(self, strength, duration_s=0.05):
        self.calls.append(strength)


def test_scripted_episode_events_and_ticks():
    hub = ConsoleHub()
    dev = RecordingDevice()
    cfg = FeederConfig(realtime=False, episodes=3, episode_s=6.0, use_sim=False)
    feeder = DemoFeeder(hub, cfg, alerts=AlertPolicy(threshold=0.5), device=dev)
    feeder.run()
    assert feeder.error is None
    kinds = [e["kind"] for e in hub.events()]
    one = ["episode_start", "help_request", "takeover", "handback", "episode_end"]
    assert kinds == one * 3
    ends = [e["detail"] for e in hub.events() if e["kind"] == "episode_end"]
    assert [d["success"] for d in ends] == [True, True, False] and ends[2]["failure"] == "bottle fallen"
    help_ev = next(e for e in hub.events() if e["kind"] == "help_request")
    assert help_ev["detail"]["xi_hat"] > cfg.help_threshold
    ticks = hub.ticks()
    assert {t["controller"] for t in ticks} == {"robot", "operator"}
    assert all(t["speed_factor"] is None for t in ticks if t["controller"] == "operator")
    robot_ticks = [t for t in ticks if t["controller"] == "robot"]
    assert all(t["speed_factor"] == pytest.approx(1 / (1 + t["xi_hat"])) for t in robot_ticks)
    assert hub.latest_frame() is not None and hub.latest_frame().image.shape == (240, 320, 3)
    assert 1.0 in dev.calls and 0.6 in dev.calls  # help pattern and threshold pulse reached the device
    assert np.all(feeder.robot.commanded == 0)  # ends at zero velocity


def test_pause_zeroes_the_command_within_one_tick():
    hub = ConsoleHub()
    feeder = DemoFeeder(hub, FeederConfig(realtime=True, use_sim=False)).start()
    try:
        deadline = time.monotonic() + 5
        while feeder.ticks < 10 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert np.any(feeder.robot.commanded != 0)  # moving before the pause
        hub.request_pause()
        wall = hub.events()[-1]["wall"]
        time.sleep(0.3)
        paused_q = feeder.robot.state().q.copy()
        time.sleep(0.2)
        assert np.array_equal(feeder.robot.state().q, paused_q)  # holds still
        after = [(w, qd, seen) for w, _, qd, seen in feeder.commands if w > wall]
        assert len(after) >= 5
        nonzero = [w for w, qd, _ in after if np.any(qd != 0)]
        assert len(nonzero) <= 1  # at most the tick already in flight when the button was pressed
        first_zero = next(w for w, qd, _ in after if np.all(qd == 0))
        assert first_zero - wall <= feeder.robot.control_period_s + 0.05
        assert all(t["controller"] == "paused" for t in hub.ticks()[-5:])
        hub.request_resume()
        time.sleep(0.2)
        assert np.any(feeder.robot.commanded != 0)
    finally:
        feeder.stop()
    assert np.all(feeder.robot.commanded == 0)


class FailingWorkcell(StandInWorkcell):
    def __init__(self):
        super().__init__()
        real = self.robot.sync
        self.calls = 0

        def sync():
            self.calls += 1
            if self.calls == 5:
                raise ConnectionLostError("link dropped")
            real()

        self.robot.sync = sync


def test_robot_error_stops_the_robot_and_is_reported():
    hub = ConsoleHub()
    feeder = DemoFeeder(hub, FeederConfig(realtime=False, use_sim=False), workcell=FailingWorkcell())
    feeder.run(max_ticks=100)
    assert isinstance(feeder.error, ConnectionLostError)
    assert feeder.ticks == 4
    assert np.all(feeder.robot.commanded == 0)


def test_standin_robot_integrates_and_fails_safe():
    cell = StandInWorkcell()
    r = cell.robot
    q0 = r.state().q
    r.speed_j(np.full(6, 0.3))
    r.sync()
    assert r.state().q == pytest.approx(q0 + 0.3 * r.control_period_s)
    r.speed_j(np.array([np.nan, 0, 0, 0, 0, 0]))
    assert np.all(r.commanded == 0)
    img = cell.render("rear", 60, 80)
    assert img.shape == (60, 80, 3) and img.dtype == np.uint8 and img.std() > 0

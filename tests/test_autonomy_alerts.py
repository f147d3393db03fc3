import pytest

from teleskill.autonomy.alerts import AlertPolicy
from teleskill.devices.base import ControllerSample, Device


class FakeDevice(Device):
    def __init__(self, fail=False):
        self.calls = []
        self.fail = fail

    def connect(self):
        pass

    def read(self, now):
        return ControllerSample(timestamp=now)

    def haptic(self, strength, duration_s=0.05):
        self.calls.append((strength, duration_s))
        if self.fail:
            raise OSError("haptic channel gone")


def test_fires_once_on_upward_crossing_with_hysteresis_and_cooldown():
    dev = FakeDevice()
    pol = AlertPolicy(threshold=0.5, hysteresis=0.05, pulse_us=2000, pulse_strength=0.6, cooldown_s=1.0)
    trace = [0.2, 0.4, 0.55, 0.7, 0.6, 0.48, 0.52, 0.3, 0.51]  # dips to 0.48: not re-armed
    fired = [pol.update(x, 0.1 * i, dev) for i, x in enumerate(trace)]
    # 0.55 at t=0.2 fires; 0.52 at t=0.6 is not re-armed; 0.51 at t=0.8 re-armed but inside cooldown
    assert fired == [False, False, True, False, False, False, False, False, False]
    assert dev.calls == [(0.6, pytest.approx(0.002))]
    assert pol.update(0.3, 1.5, dev) is False
    assert pol.update(0.9, 1.6, dev) is True  # re-armed and cooldown over
    assert len(dev.calls) == 2


def test_nan_and_none_do_not_fire():
    dev = FakeDevice()
    pol = AlertPolicy()
    assert not pol.update(float("nan"), 0.0, dev)
    assert not pol.update(None, 0.1, dev)
    assert dev.calls == []


def test_help_request_pattern_is_stronger_and_spread_over_updates():
    dev = FakeDevice()
    pol = AlertPolicy(pulse_strength=0.6, help_pulse_us=3999, help_pulses=3, help_gap_s=0.15)
    pol.update(0.1, 1.0, dev)
    pol.on_help_request(dev)  # at the last update's time
    assert dev.calls == [(1.0, pytest.approx(0.003999))]
    pol.update(0.1, 1.1, dev)
    assert len(dev.calls) == 1  # second pulse due at 1.15
    pol.update(0.1, 1.2, dev)
    pol.update(0.1, 1.35, dev)
    pol.update(0.1, 2.0, dev)
    assert len(dev.calls) == 3
    assert all(s == 1.0 and s > pol.pulse_strength for s, _ in dev.calls)
    pol.on_help_request(dev, t=5.0)
    pol.reset()
    pol.update(0.1, 9.0, dev)
    assert len(dev.calls) == 4  # reset dropped the pending pulses


def test_failing_device_never_raises():
    dev = FakeDevice(fail=True)
    pol = AlertPolicy()
    assert pol.update(0.9, 0.0, dev) is True
    pol.on_help_request(dev, 0.0)
    assert len(dev.calls) == 2


def test_rejects_nonsense_configuration():
    with pytest.raises(ValueError, match="threshold"):
        AlertPolicy(threshold=1.5)
    with pytest.raises(ValueError, match="pulse"):
        AlertPolicy(pulse_us=0)

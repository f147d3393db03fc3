import pytest

from teleskill.inference import HelpMonitor


def test_dwell_then_latch_then_acknowledge():
    m = HelpMonitor(threshold=0.5, dwell_s=1.0, control_hz=10.0)
    fired = [m.update(0.8) for _ in range(11)]  # t = 0.0 .. 1.0: not longer than 1 s yet
    assert not any(fired)
    assert m.update(0.8)  # t = 1.1
    assert m.update(0.1)  # latched even though xi_hat dropped
    m.acknowledge()
    assert not m.update(0.1)
    assert not m.requested


def test_dip_below_threshold_restarts_dwell():
    m = HelpMonitor(threshold=0.5, dwell_s=0.5, control_hz=30.0)
    assert not m.update(0.9, t=0.0)
    assert not m.update(0.9, t=0.4)
    assert not m.update(0.2, t=0.45)
    assert not m.update(0.9, t=0.5)
    assert not m.update(0.9, t=0.9)
    assert m.update(0.9, t=1.01)


def test_reset_and_nan():
    m = HelpMonitor(threshold=0.5, dwell_s=0.0, control_hz=30.0)
    assert not m.update(float("nan"), t=0.0)
    assert m.update(float("nan"), t=0.01)  # NaN counts as uncertain
    m.reset()
    assert not m.requested
    with pytest.raises(ValueError):
        HelpMonitor(dwell_s=-1.0)

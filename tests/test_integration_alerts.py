"""Haptic alerts in the shared-autonomy rollout: threshold pulses and the help pattern on the operator's device."""

import numpy as np
import pytest
import torch

from teleskill.autonomy.alerts import AlertPolicy
from teleskill.autonomy.config import RolloutConfig, RunConfig
from teleskill.autonomy.rollout import Rollout
from teleskill.autonomy.takeover import OperatorTakeover, TakeoverConfig
from teleskill.config import apply_overrides
from teleskill.devices.base import ControllerSample, Device
from teleskill.errors import ConfigError
from teleskill.inference.config import InferenceConfig
from teleskill.inference.policy import ConservativeSkillPolicy
from teleskill.sim import make_workcell
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN

TINY = HSNConfig(horizon=4, nz=6, image_size=(32, 32), feature_dim=8, prior_hidden=32, prior_layers=2,
                 decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16)


def tiny_policy(**kw):
    torch.manual_seed(0)
    model = HSN(TINY)
    std = np.ones(9)
    std[:3] = 0.05
    model.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), std)
    return ConservativeSkillPolicy(model.eval(), InferenceConfig(k=4, **kw))


class HapticRecorder(Device):
    """A fresh controller sample every read with the trigger released (the robot keeps control);
    records each haptic call as (loop time of the last read, strength, duration [s])."""

    def __init__(self):
        self.haptics = []
        self.now = 0.0

    def connect(self):
        pass

    def read(self, now):
        self.now = now
        return ControllerSample(timestamp=now)

    def haptic(self, strength, duration_s=0.05):
        self.haptics.append((self.now, strength, duration_s))


@pytest.fixture(scope="module")
def wc():
    cell = make_workcell("pouring", seed=0)
    yield cell
    cell.close()


def _run(wc, alerts, threshold=0.5, help_threshold=0.0, eps=2e-3):
    dev = HapticRecorder()
    cfg = RolloutConfig(max_duration_s=1.0, record_size=(32, 32), alerts=alerts, alert_threshold=threshold)
    sup = OperatorTakeover(dev, TakeoverConfig(help_haptic=False))
    # the scenario's xi_hat trace (crossing 0.5 both ways with eps = 3) was set up with the authors' z source
    policy = tiny_policy(help_threshold=help_threshold, help_dwell_s=0.1, eps=eps, z_source="sample_mean")
    return Rollout(wc, policy, supervisor=sup, config=cfg).run(4), dev


def test_help_request_plays_the_pattern_on_the_operator_device(wc):
    res, dev = _run(wc, alerts=True)
    assert res.help_requests == 1 and res.help[0].outcome == "unanswered"  # nobody took over: it holds
    policy = AlertPolicy()
    help_pulses = [h for h in dev.haptics if h[1] == 1.0]
    assert len(help_pulses) == policy.help_pulses
    assert help_pulses[0][0] == pytest.approx(res.help[0].time)
    # pulse k fires on the first tick at least k gaps after the request
    delays = np.array([h[0] for h in help_pulses]) - res.help[0].time
    due = policy.help_gap_s * np.arange(policy.help_pulses)
    assert np.all(delays >= due - 1e-6) and np.all(delays < due + res.control_period_s + 1e-6)
    assert all(d == pytest.approx(policy.help_pulse_us * 1e-6) for _, _, d in help_pulses)


def test_threshold_crossing_buzzes_once_and_alerts_can_be_off(wc):
    # eps = 3 puts this untrained policy's xi_hat around 0.3..0.7: it crosses 0.5 more than once
    res, dev = _run(wc, alerts=True, threshold=0.5, help_threshold=1.0, eps=3.0)
    xi_hat = np.nan_to_num(np.array(res.xi_hat), nan=-1.0)
    crossed = np.flatnonzero(xi_hat >= 0.5)
    assert res.help_requests == 0 and crossed.size > 0 and np.any(xi_hat < 0.45)
    pulses = [h for h in dev.haptics if h[1] == AlertPolicy().pulse_strength]
    assert len(pulses) == 1 and len(dev.haptics) == 1  # cooldown 2 s > the 1 s episode
    t_cross = res.control_period_s * crossed[0]
    assert pulses[0][0] == pytest.approx(t_cross, abs=1e-6)

    res_off, dev_off = _run(wc, alerts=False)
    assert res_off.help_requests == 1 and dev_off.haptics == []


def test_run_config_switches_alerts():
    cfg = apply_overrides(RunConfig(), ["rollout.alerts=false", "rollout.alert_threshold=0.7"])
    assert cfg.rollout.alerts is False and cfg.rollout.alert_threshold == 0.7
    with pytest.raises(ConfigError, match="alert_threshold"):
        Rollout(object(), object(), config=RolloutConfig(alert_threshold=1.5))

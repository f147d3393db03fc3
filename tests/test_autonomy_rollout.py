"""Rollout on the MuJoCo workcell: takeover corrections, help requests, console pause, fail-safe stops."""

import math

import numpy as np
import pytest
import torch

from teleskill.autonomy.config import RolloutConfig
from teleskill.autonomy.hardware import HardwareCell
from teleskill.autonomy.rollout import Rollout
from teleskill.autonomy.takeover import OperatorTakeover
from teleskill.cameras.base import Frame
from teleskill.console.hub import ConsoleHub
from teleskill.constraints import mode_base_joints
from teleskill.data.repository import Repository
from teleskill.devices.base import ControllerSample, Device
from teleskill.geometry.frames import VRCalibration
from teleskill.inference.config import InferenceConfig
from teleskill.inference.policy import ConservativeSkillPolicy
from teleskill.operator.human_factors import HumanFactors
from teleskill.operator.supervisor import Supervisor
from teleskill.sim import make_workcell
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN

TINY = HSNConfig(horizon=4, nz=6, image_size=(32, 32), feature_dim=8, prior_hidden=32, prior_layers=2,
                 decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16,
                 # the pre-keypoint conv encoder: these tests rely on how this untrained net behaves
                 conv_pool="avg", conv_channels=(32, 64, 128, 128), conv_strides=(2, 2, 2, 2))
FAST = RolloutConfig(max_duration_s=3.0, record_size=(32, 32))


def tiny_model(seed=0):
    """An untrained (deliberately bad) tiny HSN with a normaliser so its actions are a few cm/s."""
    torch.manual_seed(seed)
    model = HSN(TINY)
    std = np.ones(9)
    std[:3] = 0.05
    model.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), std)
    return model.eval()


def tiny_policy(**kw):
    return ConservativeSkillPolicy(tiny_model(), InferenceConfig(k=4, **kw))


@pytest.fixture(scope="module")
def wc():
    cell = make_workcell("pouring", seed=0)
    yield cell
    cell.close()


class Spy:
    """Records every speed_j/stop on the workcell's robot, in order; optional hook per sync."""

    def __init__(self, monkeypatch, robot, on_sync=None):
        self.calls: list[tuple[str, float, np.ndarray]] = []
        self.ticks = 0
        speed_j, stop, sync = robot.speed_j, robot.stop, robot.sync

        def _speed_j(qd, accel=1.2):
            self.calls.append(("speed_j", robot.state().timestamp, np.array(qd, dtype=float)))
            speed_j(qd, accel)

        def _stop():
            self.calls.append(("stop", robot.state().timestamp, np.zeros(6)))
            stop()

        def _sync():
            sync()
            self.ticks += 1
            if on_sync is not None:
                on_sync(self.ticks)

        monkeypatch.setattr(robot, "speed_j", _speed_j)
        monkeypatch.setattr(robot, "stop", _stop)
        monkeypatch.setattr(robot, "sync", _sync)


def test_takeover_records_correction_frames(wc, tmp_path):
    repo = Repository(tmp_path / "repo")
    sup = Supervisor(wc, task="pouring", seed=0)
    res = Rollout(wc, tiny_policy(help_enabled=False), supervisor=sup, repository=repo, config=FAST).run(0)
    assert res.takeovers >= 1 and res.correction_steps > 0 and res.robot_steps > 0
    assert res.source == "correction" and res.episode_id is not None
    row = repo.row(res.episode_id)
    assert row.source == "correction" and row.n_interventions >= 1
    ep = repo.load(res.episode_id)
    actors = np.array(ep.actor)
    corr = actors == "correction"
    assert corr.sum() > 0 and (actors == "robot").sum() > 0
    assert ep.intervention[corr].all() and not ep.intervention[actors == "robot"].any()
    assert np.isnan(ep.xi[corr]).all() and np.isfinite(ep.xi[actors == "robot"][:-1]).all()
    # every correction frame comes after the first takeover, and the episode ends with the done step
    first_takeover = next(e["time"] for e in res.events if e["kind"] == "takeover")
    assert ep.sim_time[corr].min() >= first_takeover - 1e-9
    assert ep.done[-1] and ep.done.sum() == 1
    assert len(ep.action) <= res.steps + 1


def test_help_request_stops_robot_until_supervisor_answers(wc, monkeypatch):
    delay = 0.3
    sup = Supervisor(wc, factors=HumanFactors(reaction_delay_s=delay), task="pouring", seed=1)
    spy = Spy(monkeypatch, wc.robot)
    cfg = RolloutConfig(max_duration_s=1.5, record_size=(32, 32))
    res = Rollout(wc, tiny_policy(help_threshold=0.0, help_dwell_s=0.05), supervisor=sup, config=cfg).run(1)
    assert res.help_requests >= 1
    h = res.help[0]
    assert h.outcome == "takeover" and h.answered_at is not None
    period = wc.robot.control_period_s
    assert delay - 1e-6 <= h.response_delay_s <= delay + period + 1e-6
    held = [qd for kind, t, qd in spy.calls if kind == "speed_j" and h.time <= t < h.answered_at]
    assert len(held) >= round(delay / period) - 1 and all(np.all(qd == 0) for qd in held)
    assert any(e["kind"] == "help_request" for e in res.events)


def test_help_request_without_supervisor_waits_then_continues(wc):
    cfg = RolloutConfig(max_duration_s=1.0, record_size=(32, 32), help_wait_s=0.2)
    res = Rollout(wc, tiny_policy(help_threshold=0.0, help_dwell_s=0.05), config=cfg).run(2)
    assert res.help_requests >= 2 and res.help[0].outcome == "waited"
    assert res.help[1].time - res.help[0].time >= 0.2
    assert res.success is False and res.failure == "timeout"


def test_console_pause_gives_zero_velocity_on_next_tick(wc, monkeypatch):
    hub = ConsoleHub()

    def on_sync(tick):
        if tick == 6:
            hub.request_pause()
        if tick == 12:
            hub.request_resume()

    spy = Spy(monkeypatch, wc.robot, on_sync)
    cfg = RolloutConfig(max_duration_s=0.8, record_size=(32, 32))
    res = Rollout(wc, tiny_policy(help_enabled=False), hub=hub, config=cfg).run(3)
    cmds = [qd for kind, _, qd in spy.calls if kind == "speed_j"]
    assert res.actor[6:12] == ["paused"] * 6 and res.actor[12] == "robot" and res.paused_steps == 6
    assert all(np.all(qd == 0) for qd in cmds[6:12])
    assert any(np.any(qd != 0) for qd in cmds[:6])
    kinds = [e["kind"] for e in hub.events()]
    assert kinds[0] == "episode_start" and "pause" in kinds and kinds[-1] == "episode_end"
    assert [t["controller"] for t in hub.ticks()][6:12] == ["paused"] * 6


class ExplodingPolicy:
    """Wraps a policy and raises on its n-th act()."""

    def __init__(self, policy, n):
        self.policy, self.n, self.calls = policy, n, 0
        self.image_size = policy.image_size

    def reset(self, seed=None):
        self.policy.reset(seed)

    def resume(self, last_action=None):
        self.policy.resume(last_action)

    def acknowledge_help(self):
        self.policy.acknowledge_help()

    def act(self, image, state):
        self.calls += 1
        if self.calls == self.n:
            raise RuntimeError("boom")
        return self.policy.act(image, state)


def test_exception_in_policy_stops_robot_and_discards_episode(wc, tmp_path, monkeypatch):
    repo = Repository(tmp_path / "repo")
    spy = Spy(monkeypatch, wc.robot)
    pol = ExplodingPolicy(tiny_policy(help_enabled=False), 8)
    res = Rollout(wc, pol, repository=repo, config=FAST).run(4)
    assert res.success is False and res.failure == "error: RuntimeError: boom"
    assert res.steps == 7 and pol.calls == 8
    assert spy.calls[-1][0] == "stop"  # nothing commanded after the stop
    assert sum(kind == "speed_j" for kind, _, _ in spy.calls) == 7  # one command per completed tick
    assert repo.episodes() == [] and not list((tmp_path / "repo").rglob("*.partial"))


class TriggerDevice(Device):
    """A controller held still at the TCP's orientation; the trigger is pressed between two times [s]
    counted from the first read."""

    def __init__(self, robot, on_from, on_until):
        self.robot, self.on_from, self.on_until = robot, on_from, on_until
        self.haptics = 0
        self.t0 = None

    def connect(self):
        pass

    def read(self, now):
        self.t0 = now if self.t0 is None else self.t0
        trig = 1.0 if self.on_from <= now - self.t0 < self.on_until else 0.0
        quat = VRCalibration().from_robot_orientation(self.robot.state().tcp_quat)
        return ControllerSample(timestamp=now, trigger=trig, orientation=quat)

    def haptic(self, strength, duration_s=0.05):
        self.haptics += 1


class StillCamera:
    def __init__(self, wc):
        self.wc = wc

    def read(self):
        return Frame(image=self.wc.render("rear", 48, 64), timestamp=0.0)


def test_hardware_path_ramps_engages_and_hands_back(wc):
    """On 'hardware' (no evaluator) success is unknown; trigger held = operator in control."""
    wc.reset(5)
    cell = HardwareCell(wc.robot, {"rear": StillCamera(wc)}, "pouring")
    dev = TriggerDevice(wc.robot, 0.3, 0.6)
    cfg = RolloutConfig(max_duration_s=1.0, record_size=(32, 32))
    res = Rollout(cell, tiny_policy(help_enabled=False), supervisor=OperatorTakeover(dev), config=cfg).run(5)
    q0 = mode_base_joints(wc.robot.mode)
    assert res.success is None and res.failure is None
    assert res.takeovers == 1 and res.handbacks == 1 and res.correction_steps >= 8
    assert [e["reason"] for e in res.events] == ["trigger", "trigger_released"]
    assert math.isclose(res.events[0]["time"] - res.events[1]["time"], -0.3, abs_tol=0.05)
    assert np.max(np.abs(np.asarray(wc.robot.state().q) - q0)) < 0.8


def test_nan_state_holds_still_and_keeps_the_recording_clean(wc, tmp_path, monkeypatch):
    repo = Repository(tmp_path / "repo")
    robot = wc.robot
    state = robot.state
    spy = Spy(monkeypatch, robot)

    def bad_state():
        st = state()
        if 0.3 <= st.timestamp < 0.35:
            st.q = np.full(6, np.nan)
        return st

    monkeypatch.setattr(robot, "state", bad_state)
    cfg = RolloutConfig(max_duration_s=1.0, record_size=(32, 32), help_wait_s=0.2)
    res = Rollout(wc, tiny_policy(help_enabled=False), repository=repo, config=cfg).run(6)
    assert res.help_requests == 1 and "NaN" in res.help[0].fault and res.help[0].outcome == "waited"
    h = res.help[0]
    held = [qd for kind, t, qd in spy.calls if kind == "speed_j" and h.time <= t < h.time + 0.2]
    assert len(held) >= 6 and all(np.all(qd == 0) for qd in held)
    ep = repo.load(res.episode_id)
    assert np.isfinite(ep.state).all() and np.isfinite(ep.action).all()
    assert res.failure == "timeout" and len(ep.action) < res.steps

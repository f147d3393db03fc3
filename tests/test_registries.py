"""A new workcell and a new operator device: one class each, one registration line, and ``teleskill run``
drives them (``build_session`` -> ``run_episodes``) through the same loop as the built-in ones."""

import numpy as np
import pytest
import torch

from teleskill.autonomy.cells import CELLS, make_cell
from teleskill.autonomy.config import RolloutConfig, RunConfig
from teleskill.autonomy.run import build_session, run_episodes
from teleskill.autonomy.takeover import OperatorTakeover
from teleskill.console.standin import StandInRobot
from teleskill.devices.base import ControllerSample, Device
from teleskill.devices.factory import DEVICES, make_device
from teleskill.errors import ConfigError
from teleskill.inference.config import InferenceConfig
from teleskill.inference.policy import ConservativeSkillPolicy
from teleskill.protocols import Supervisor, Workcell
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN


class ToyCell:
    """A workcell made of a joint-velocity integrator and a grey camera (no task evaluator)."""

    def __init__(self, cfg, wcfg):
        self.robot = StandInRobot()
        self.robot.connect()
        self.task_name = cfg.task
        self.safety_events = []
        self.resets: list[int | None] = []
        self.closed = False

    def reset(self, seed=None):
        self.resets.append(seed)
        self.robot.move_j(np.zeros(6))

    def render(self, camera="rear", height=None, width=None):
        return np.full((height or 8, width or 8, 3), 128, np.uint8)

    def evaluate(self):
        return None

    def close(self):
        self.closed = True
        self.robot.close()


class IdleHandDevice(Device):
    """A human who holds the controller still with the trigger released (never takes over)."""

    def __init__(self, wcfg, **options):
        self.connected = False

    def connect(self):
        self.connected = True

    def read(self, now):
        return ControllerSample(timestamp=now, trigger=0.0)


@pytest.fixture
def registered():
    CELLS.register("toy", ToyCell)
    DEVICES.register("idle_hand", IdleHandDevice)
    yield
    CELLS._factories.pop("toy")
    DEVICES._factories.pop("idle_hand")


def tiny_policy():
    torch.manual_seed(0)
    model = HSN(HSNConfig(horizon=4, nz=6, image_size=(16, 16), feature_dim=8, prior_hidden=16, prior_layers=1,
                          decoder_hidden=16, decoder_layers=1, encoder_rnn_hidden=8))
    return ConservativeSkillPolicy(model.eval(), InferenceConfig(k=2, help_enabled=False))


def test_a_registered_workcell_and_device_run_through_build_session(registered):
    cfg = RunConfig(task="pouring", robot="toy", operator="idle_hand", episodes=2, seed=7, display=False,
                    rollout=RolloutConfig(max_duration_s=0.2, record_size=(16, 16)))
    session = build_session(cfg, tiny_policy())
    cell = session.rollout.workcell
    assert isinstance(cell, ToyCell) and isinstance(cell, Workcell)
    sup = session.rollout.supervisor
    assert isinstance(sup, OperatorTakeover) and isinstance(sup, Supervisor)
    assert isinstance(sup.device, IdleHandDevice) and sup.device.connected
    results = run_episodes(session)
    session.close()
    assert cell.resets == [7, 8] and cell.closed
    assert [(r.success, r.failure) for r in results] == [(None, None)] * 2  # no evaluator: success unknown
    assert all(r.robot_steps > 0 and r.correction_steps == 0 for r in results)  # the policy drove, nobody took over


def test_unknown_names_list_the_registered_ones(registered):
    with pytest.raises(ConfigError, match="toy"):
        make_cell("nope", RunConfig(), None)
    with pytest.raises(ConfigError, match="idle_hand"):
        make_device("nope")
    with pytest.raises(ConfigError, match="trace"):
        make_device("replay")

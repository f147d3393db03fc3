"""Scripted operator in the MuJoCo workcell: seeded episodes succeed through the real teleop step."""

import numpy as np
import pytest

from teleskill.operator.collect import CollectConfig, EpisodeRunner
from teleskill.operator.demonstrator import ScriptedOperator
from teleskill.operator.human_factors import HumanFactors
from teleskill.sim import make_workcell


@pytest.mark.parametrize(("task", "seeds", "dynamic"), [
    ("pouring", [1001, 1003], False),  # 1003: closing fingers once jolted the bottle and flung beads out
    ("pick_place", [0, 1], False),
    ("pick_place", [2], True),
    ("multi_skill", [2], False),  # seed 2 starts in the wrong mode: a trackpad switch is needed
])
def test_demonstrator_succeeds_without_safety_events(task, seeds, dynamic):
    runner = EpisodeRunner(CollectConfig(task=task, dynamic=dynamic), None)
    for seed in seeds:
        ep = runner.run(seed)
        assert ep.success, (task, seed, ep)
        assert ep.safety_events == 0
        assert ep.reason == "operator"  # ended by its own menu press
        assert ep.sim_time_s < 20.0
    if task == "multi_skill":
        assert "forward" in [p[1] for p in runner.operator.log.presses] or "downward" in [
            p[1] for p in runner.operator.log.presses]


def test_operator_only_reads_the_simulator():
    wc = make_workcell("pick_place", seed=4)
    op = ScriptedOperator(wc, "pick_place", HumanFactors(), seed=4)
    q0 = wc.robot.state().q.copy()
    samples = [op.read(wc.time + k / 30) for k in range(20)]
    np.testing.assert_array_equal(wc.robot.state().q, q0)  # reading never moves the arm
    for s in samples:
        assert np.isclose(np.linalg.norm(s.orientation), 1.0)
        assert s.trigger == 1.0
    # the tracking-frame velocity maps back to a base-frame velocity toward the fruit (down and over it)
    v = op.calibration.to_robot_velocity(samples[-1].linear_velocity)
    assert np.linalg.norm(v) > 0.01


def test_same_seed_same_demonstration():
    runner = EpisodeRunner(CollectConfig(task="pick_place"), None)
    a = runner.run(5)
    pa = list(runner.operator.log.phases)
    b = runner.run(5)
    assert a.steps == b.steps and pa == runner.operator.log.phases

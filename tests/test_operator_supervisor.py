"""Supervisor: a mistake-making driver fails alone; the supervisor predicts, takes over after its delay."""

import pytest

from teleskill.operator.human_factors import HumanFactors
from teleskill.operator.mistake_study import run_supervised_episode
from teleskill.operator.supervisor import Supervisor
from teleskill.sim import make_workcell


def test_supervisor_prevents_the_missed_grasp_and_hands_back_on_track():
    alone = run_supervised_episode("pick_place", 9, supervise=False, max_episode_s=12)
    assert alone.mistake == "poor_approach" and not alone.success
    helped = run_supervised_episode("pick_place", 9, supervise=True, max_episode_s=25)
    assert helped.takeovers, "the supervisor never took over"
    t, reason = helped.takeovers[0]
    assert reason == "approach_off_target"  # predicted on the way down, before the fingers close
    assert 1.0 < t < 4.0
    assert helped.success and helped.safety_events == 0, helped


def test_help_request_answered_after_delay_and_events_recorded():
    wc = make_workcell("pouring", seed=1)
    sup = Supervisor(wc, HumanFactors(reaction_delay_s=0.3), task="pouring", seed=1)
    sup.on_help_request(0.0)
    assert not sup.update(0.1).takeover
    d = sup.update(0.31)
    assert d.takeover and d.reason == "help_request"
    kinds = [e.kind for e in sup.events]
    assert kinds == ["help_request", "takeover"]
    sample = sup.device.read(0.35)
    assert sample.trigger == 1.0  # the supervisor's device now drives


def test_gripper_state_is_read_from_the_finger_motion():
    wc = make_workcell("pick_place", seed=2)
    sup = Supervisor(wc, HumanFactors(), task="pick_place", seed=2)
    sup.update(0.0)
    assert not sup.gripper_closed()  # fully open, not moving
    wc.robot.set_gripper(0.0)
    for _ in range(4):
        wc.robot.sync()
        sup.update(wc.time)
    assert sup.gripper_closed() and wc.robot.state().gripper > 0.5  # closing: closed, though still wide
    wc.robot.set_gripper(1.0)
    for _ in range(3):
        wc.robot.sync()
        sup.update(wc.time)
    assert not sup.gripper_closed() and wc.robot.state().gripper < 0.95  # opening: open, though not yet wide


@pytest.mark.parametrize(("task", "seed"), [("pick_place", 3), ("pouring", 4)])
def test_no_takeover_of_a_driver_that_makes_no_mistake(task, seed):
    out = run_supervised_episode(task, seed, supervise=True, mistake_rate=0.0, max_episode_s=25)
    assert out.success and out.takeovers == [], out  # no false alarm on a good approach and grasp


@pytest.mark.parametrize(("wrist_rad_s", "alarm"), [(0.0, True), (0.3, False)])
def test_no_progress_is_a_still_hand_not_one_turning_in_place(wrist_rad_s, alarm):
    """A hand that neither moves nor turns for no_progress_s (4 s) is a hazard; one turning in place (a pour)
    makes progress, though its TCP stays within no_progress_m."""
    wc = make_workcell("pouring", seed=1)
    sup = Supervisor(wc, HumanFactors(reaction_delay_s=0.0), task="pouring", seed=1)
    reasons = set()
    for _ in range(150):  # 5 s
        wc.robot.speed_j([0.0, 0.0, 0.0, 0.0, 0.0, wrist_rad_s])
        wc.robot.sync()
        reasons.add(sup.update(wc.time).reason)
    assert ("no_progress" in reasons) == alarm, reasons


def test_pick_place_approach_check_predicts_the_landing_and_knows_the_closing_axis():
    """Off-target means where the descent meets the grasp height, not where the hand is now; along the
    fingers' closing axis (the flange x axis) the closing fingers centre the fruit, so more offset is tolerated."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    wc = make_workcell("pick_place", seed=0)
    sup = Supervisor(wc, HumanFactors(), task="pick_place", seed=0)
    c = sup.config
    fruit = np.array([0.33, -0.10, 0.035])
    objects = {"fruit_apple": (fruit, np.array([0.0, 0.0, 0.0, 1.0]))}
    down = Rotation.from_euler("x", 180, degrees=True).as_quat()  # closing axis = base x
    closing = Rotation.from_quat(down).as_matrix()[:2, 0]
    across = np.array([-closing[1], closing[0]])
    z = fruit[2] + 0.03  # inside the watched last 5 cm

    def hazard(offset_xy, v, quat=down, height=z):
        tcp = np.array([*(fruit[:2] + offset_xy), height])
        return sup._approach_off_target(objects, tcp, np.asarray(v, float), quat)

    straight = [0.0, 0.0, -0.05]
    assert not hazard(0.02 * closing, straight)  # 2 cm along the closing axis: the fingers centre it
    assert hazard(0.02 * across, straight)  # 2 cm across it: the pads hit the fruit off-centre
    assert hazard(0.04 * closing, straight)  # beyond the closing tolerance
    assert not hazard(0.02 * across, [*(-0.02 * across / 0.03 * 0.05), -0.05])  # slanting onto the fruit
    assert not hazard(0.02 * across, straight, height=fruit[2] + c.approach_watch_m + 0.02)  # still high above
    assert not hazard(0.02 * across, [0.0, 0.0, 0.05])  # rising, not descending

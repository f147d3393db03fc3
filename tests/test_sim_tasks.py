"""Tasks: the gripper holds the bottle through a lift, a scripted pour succeeds, a drop is flagged,
a scripted pick-and-place succeeds, multi_skill draws both scenes and both start modes."""

import numpy as np
import pytest

from teleskill.sim import SimConfig, make_workcell
from teleskill.sim.cartesian import R_DOWNWARD, R_FORWARD, move_tcp, rot_x, wait


@pytest.fixture(scope="module")
def pour_wc():
    w = make_workcell("pouring", seed=3)
    yield w
    w.close()


def _grasp_and_lift_bottle(wc, lift=0.10):
    r = wc.robot
    pb, _ = wc.object_poses()["bottle"]
    gh = wc.task_info()["grasp_height"]
    assert move_tcp(r, [pb[0] - 0.10, pb[1], gh], R_FORWARD)
    assert move_tcp(r, [pb[0], pb[1], gh], R_FORWARD, max_speed=0.08)
    r.set_gripper(0.0)
    wait(r, 1.0)
    assert move_tcp(r, [pb[0], pb[1], gh + lift], R_FORWARD, max_speed=0.1)
    return pb


def test_gripper_holds_bottle_through_lift_and_pour_succeeds(pour_wc):
    wc = pour_wc
    wc.reset(3)
    pb = _grasp_and_lift_bottle(wc)
    bottle_now, _ = wc.object_poses()["bottle"]
    assert wc.task.held("bottle")
    assert bottle_now[2] > pb[2] + 0.08  # lifted with the gripper (<= 2 cm slip)
    assert wc.evaluate().flags["bottle_lifted"]
    pc, _ = wc.object_poses()["cup"]
    mouth = wc.task_info()["bottle_height"] - wc.task_info()["grasp_height"]
    phi = np.radians(135)  # the forward mode's roll limit
    goal = [pc[0], pc[1] - mouth * np.sin(phi), 0.185]
    assert move_tcp(wc.robot, goal, R_FORWARD, max_speed=0.1)
    assert wc.evaluate().beads_in_cup == 0.0
    for k in range(1, 7):
        move_tcp(wc.robot, goal, rot_x(-phi * k / 6) @ R_FORWARD, max_ang_speed=0.8)
    wait(wc.robot, 2.0)
    status = wc.evaluate()
    assert status.success, status
    assert status.beads_in_cup >= 0.8
    assert not status.flags["bottle_dropped"] and not wc.robot.estopped


def test_dropping_the_bottle_is_a_failure():
    cfg = SimConfig()
    cfg.pouring.n_beads = 20
    wc = make_workcell("pouring", config=cfg, seed=4)
    try:
        _grasp_and_lift_bottle(wc, lift=0.12)
        assert wc.evaluate().failure is None
        wc.robot.set_gripper(1.0)
        wait(wc.robot, 1.5)
        status = wc.evaluate()
        assert status.flags["bottle_dropped"]
        assert status.failure == "bottle_dropped" and not status.success
    finally:
        wc.close()


def test_scripted_pick_and_place_succeeds():
    wc = make_workcell("pick_place", seed=5)
    try:
        r = wc.robot
        info = wc.task_info()
        pf, _ = wc.object_poses()["fruit"]
        pbk, _ = wc.object_poses()["basket"]
        gh = max(info["grasp_height"], 0.04)
        assert move_tcp(r, [pf[0], pf[1], 0.13], R_DOWNWARD)
        assert move_tcp(r, [pf[0], pf[1], gh], R_DOWNWARD, max_speed=0.08)
        r.set_gripper(0.0)
        wait(r, 1.0)
        assert move_tcp(r, [pf[0], pf[1], 0.14], R_DOWNWARD, max_speed=0.1)
        assert wc.task.held(info["object"])
        assert move_tcp(r, [pbk[0], pbk[1], 0.14], R_DOWNWARD, max_speed=0.1)
        assert not wc.evaluate().success
        r.set_gripper(1.0)
        wait(r, 1.5)
        status = wc.evaluate()
        assert status.success, status
        assert not r.estopped, wc.safety_events
    finally:
        wc.close()


def test_multi_skill_draws_both_tasks_and_start_modes():
    cfg = SimConfig()
    cfg.pouring.n_beads = 10
    cfg.pouring.settle_s = 0.05
    wc = make_workcell("multi_skill", config=cfg, seed=0)
    try:
        seen = set()
        for seed in range(12):
            wc.reset(seed)
            seen.add((wc.task_name, wc.robot.mode))
            assert set(wc.object_poses()) >= ({"bottle", "cup"} if wc.task_name == "pouring" else {"fruit", "basket"})
            assert wc.render("rear", 32, 32).shape == (32, 32, 3)
        assert {t for t, _ in seen} == {"pouring", "pick_place"}
        assert {m for _, m in seen} == {"forward", "downward"}
    finally:
        wc.close()


def test_dropped_fruit_is_a_failure_only_out_of_reach():
    wc = make_workcell("pick_place", seed=5)
    try:
        task = wc.task
        task.flags["fruit_lifted"] = task.flags["fruit_dropped"] = True  # as after a drop
        status = wc.evaluate()
        assert status.flags["fruit_dropped"] and status.failure is None  # lies on the table within reach
        task.set_free_pose(task.target, np.array([0.60, -0.10, 0.04]))  # beyond the downward box (x <= 0.44)
        import mujoco

        mujoco.mj_forward(wc.model, wc.data)
        assert wc.evaluate().failure == "fruit_dropped"
    finally:
        wc.close()



def test_missed_grasp_and_drop_onsets_are_timed(pour_wc):
    wc = pour_wc
    wc.reset(3)
    assert wc.evaluate().onsets == {}
    wc.robot.set_gripper(0.0)  # close on nothing, far from the bottle
    wait(wc.robot, 1.0)
    on = wc.evaluate().onsets
    assert set(on) == {"grasp_missed"} and 0.0 < on["grasp_missed"] <= wc.time
    t_missed = on["grasp_missed"]
    wait(wc.robot, 0.2)
    assert wc.evaluate().onsets["grasp_missed"] == t_missed  # latched at its first time
    wc.reset(3)
    assert wc.evaluate().onsets == {}  # a new episode forgets

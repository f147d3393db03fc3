"""Planner recovery: the corrector's plan goes back when the state contradicts a passed phase."""

import numpy as np

from teleskill.operator.planner import NOMINAL_QUAT, Observation, PlannerConfig, TaskPlanner

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def _pick_obs(t, tcp, gripper, fruit):
    objects = {"fruit": (np.asarray(fruit, float), IDENTITY), "basket": (np.array([0.33, 0.12, 0.0]), IDENTITY)}
    return Observation(t, np.asarray(tcp, float), NOMINAL_QUAT["downward"], gripper, "downward", objects)


def _planner(task, recover=True):
    return TaskPlanner(task, PlannerConfig(recover=recover, recover_after_s=0.3))


def test_lost_object_after_the_grasp_goes_back_to_the_approach():
    p = _planner("pick_place")
    p.index = p.phases.index("lift")
    fruit = [0.30, -0.10, 0.035]
    # holding: closed on the fruit, the fruit at the TCP -> no step back, however long
    for k in range(20):
        assert p.recover(_pick_obs(0.05 * k, [0.30, -0.10, 0.05], 0.75, fruit)) is None
    assert p.phase == "lift"
    # closed on nothing: a step back only once the contradiction lasted recover_after_s
    assert p.recover(_pick_obs(1.0, [0.30, -0.10, 0.06], 0.0, fruit)) is None
    assert p.recover(_pick_obs(1.2, [0.30, -0.10, 0.06], 0.0, fruit)) is None and p.phase == "lift"
    assert p.recover(_pick_obs(1.31, [0.30, -0.10, 0.06], 0.0, fruit)) == "object_lost"
    assert p.phase == "hover" and p.recoveries == [(1.31, "object_lost")]
    # the new hover waypoint is over the fruit where it lies now, with the gripper to be opened
    moved = [0.36, -0.05, 0.035]
    tgt = p.target(_pick_obs(1.4, [0.30, -0.10, 0.06], 0.0, moved))
    np.testing.assert_allclose(tgt.pos[:2], moved[:2])
    assert not tgt.grip_closed


def test_fruit_moving_away_during_the_descent_rises_again():
    p = _planner("pick_place")
    p.index = p.phases.index("descend")
    tcp = [0.30, -0.10, 0.07]
    assert p.recover(_pick_obs(0.0, tcp, 1.0, [0.31, -0.10, 0.035])) is None  # 1 cm: follow it
    assert p.recover(_pick_obs(0.1, tcp, 1.0, [0.35, -0.10, 0.035])) is None
    assert p.recover(_pick_obs(0.45, tcp, 1.0, [0.35, -0.10, 0.035])) == "object_moved"
    assert p.phase == "hover"


def test_pouring_bottle_pushed_aside_on_the_final_approach():
    p = _planner("pouring")
    p.index = p.phases.index("pregrasp")
    bottle, cup = np.array([0.47, -0.11, 0.0]), np.array([0.47, 0.03, 0.0])

    def obs(t, b):
        return Observation(t, np.array([0.44, -0.11, 0.07]), NOMINAL_QUAT["forward"], 1.0, "forward",
                           {"bottle": (b, IDENTITY), "cup": (cup, IDENTITY)})

    assert p.recover(obs(0.0, bottle)) is None  # only the approach distance along x: on track
    assert p.recover(obs(0.5, bottle)) is None
    assert p.recover(obs(0.6, bottle + [0, 0.05, 0])) is None
    assert p.recover(obs(1.0, bottle + [0, 0.05, 0])) == "object_moved"
    assert p.phase == "approach"
    tgt = p.target(obs(1.0, bottle + [0, 0.05, 0]))  # stand-off behind and above the bottle's new place
    assert tgt.pos[0] < bottle[0] - 0.05 and abs(tgt.pos[1] - (bottle[1] + 0.05)) < 1e-9
    assert tgt.pos[2] > 0.07


def test_standoff_offset_moves_the_standoff_but_not_the_grasp():
    bottle, cup = np.array([0.50, -0.11, 0.0]), np.array([0.47, 0.03, 0.0])  # stand-off inside the box
    pour = {"bottle": (bottle, IDENTITY), "cup": (cup, IDENTITY)}
    fruit = [0.30, -0.10, 0.035]
    offset = np.array([0.01, -0.02, 0.005])
    for task, objects, standoff_phase, grasp_phase in (
        ("pouring", pour, "approach", "pregrasp"),
        ("pick_place", None, "hover", "descend"),
    ):
        plain, jittered = _planner(task), _planner(task)
        jittered.standoff_offset = offset
        for p in (plain, jittered):
            p.task = task

        def obs(p, objects=objects):
            if objects is None:
                return _pick_obs(0.0, [0.3, -0.1, 0.2], 1.0, fruit)
            return Observation(0.0, np.array([0.3, -0.1, 0.2]), NOMINAL_QUAT["forward"], 1.0, "forward", objects)
        for p in (plain, jittered):
            p.index = p.phases.index(standoff_phase)
        np.testing.assert_allclose(jittered.target(obs(jittered)).pos - plain.target(obs(plain)).pos, offset)
        for p in (plain, jittered):
            p.index = p.phases.index(grasp_phase)
        np.testing.assert_allclose(jittered.target(obs(jittered)).pos, plain.target(obs(plain)).pos)


def test_the_demonstrator_plan_never_goes_back():
    p = _planner("pick_place", recover=False)
    p.index = p.phases.index("lift")
    tgt = p.update(_pick_obs(0.0, [0.30, -0.10, 0.06], 0.0, [0.30, -0.10, 0.035]), grip_closed=True)
    p.update(_pick_obs(1.0, [0.30, -0.10, 0.06], 0.0, [0.30, -0.10, 0.035]), grip_closed=True)
    assert p.phase in ("lift", "carry") and p.recoveries == [] and tgt.grip_closed


def test_object_out_of_reach_ends_the_episode():
    p = _planner("pick_place")
    p.index = p.phases.index("hover")
    far = [0.60, -0.10, 0.035]  # beyond the downward box (x <= 0.44)
    assert p.recover(_pick_obs(0.0, [0.40, -0.10, 0.12], 1.0, far)) is None
    assert p.recover(_pick_obs(0.4, [0.40, -0.10, 0.12], 1.0, far)) == "unreachable"
    assert p.phase == "end" and p.target(_pick_obs(0.5, [0.40, -0.10, 0.12], 1.0, far)).end


def test_regrasp_opens_in_place_then_approaches_again():
    p = _planner("pick_place")
    tcp, fruit = [0.36, -0.06, 0.047], [0.372, -0.06, 0.035]  # closed 1.2 cm beside the fruit's centre
    p.regrasp(_pick_obs(0.0, tcp, 0.75, fruit))
    assert p.phase == "descend" and p.recoveries == [(0.0, "regrasp")]
    tgt = p.update(_pick_obs(0.0, tcp, 0.75, fruit), grip_closed=True)
    np.testing.assert_allclose(tgt.pos, tcp)  # set down where it is, not a move toward the fruit
    assert not tgt.grip_closed
    assert p.update(_pick_obs(0.3, tcp, 0.9, fruit), grip_closed=False) and p.phase == "descend"  # dwell
    p.update(_pick_obs(0.6, tcp, 1.0, fruit), grip_closed=False)
    assert p.phase == "descend"  # still opening (dwell 0.5 s from 0.3 s)
    p.update(_pick_obs(0.85, tcp, 1.0, fruit), grip_closed=False)
    assert p.phase == "hover"
    np.testing.assert_allclose(p.target(_pick_obs(0.7, tcp, 1.0, fruit)).pos[:2], fruit[:2])

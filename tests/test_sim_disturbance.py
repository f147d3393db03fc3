"""Dynamic scenes: the scripted hand moves the target (mocap) or the object (weld) continuously."""

import numpy as np
import pytest

from teleskill.sim import SimConfig, make_workcell


@pytest.mark.parametrize("which, body", [("target", "basket"), ("object", None)])
def test_disturbance_moves_continuously(which, body):
    cfg = SimConfig()
    cfg.disturbance.start_time_s = (0.1, 0.2)
    cfg.disturbance.distance_m = (0.05, 0.05)
    cfg.disturbance.speed_m_s = 0.05
    cfg.disturbance.target = which
    wc = make_workcell("pick_place", config=cfg, seed=2, dynamic=True)
    try:
        name = body or wc.task_info()["object"]
        p0 = wc.object_poses()[name][0]
        track = [p0]
        for _ in range(60):
            wc.robot.sync()
            track.append(wc.object_poses()[name][0])
        track = np.array(track)
        steps = np.linalg.norm(np.diff(track[:, :2], axis=0), axis=1)
        moved = np.linalg.norm(track[-1, :2] - p0[:2])
        assert moved == pytest.approx(0.05, abs=0.005)
        assert steps.max() <= cfg.disturbance.speed_m_s * wc.robot.control_period_s * 1.3  # no jump
        assert (steps > 1e-4).sum() > 20  # it moved over many ticks
    finally:
        wc.close()


def _assert_basket_stays(config=None):
    """A static pick-and-place workcell: the basket does not move over 30 ticks."""
    wc = make_workcell("pick_place", config=config, seed=2)
    try:
        p0 = wc.object_poses()["basket"][0]
        for _ in range(30):
            wc.robot.sync()
        np.testing.assert_allclose(wc.object_poses()["basket"][0], p0)
    finally:
        wc.close()


def test_static_scene_does_not_move():
    _assert_basket_stays()


def test_a_dynamic_workcell_leaves_the_callers_config_static():
    """An experiment passes one SimConfig to every arm: a dynamic arm must not turn the static arms after it
    dynamic (it did: the workcell switched the shared config's disturbance on, and a later static pick-and-place
    arm reproduced the dynamic one tick for tick)."""
    cfg = SimConfig()
    cfg.disturbance.start_time_s = (0.1, 0.2)
    dyn = make_workcell("pick_place", config=cfg, seed=2, dynamic=True)
    dyn.close()
    assert not cfg.disturbance.enabled
    _assert_basket_stays(cfg)

import numpy as np
import pytest

from teleskill.errors import SafetyStop
from teleskill.robots.base import Robot, RobotState
from teleskill.robots.engage import check_engage, joint_mismatch, ramp_to


class KinematicRobot(Robot):
    """Integrates the commanded velocity over one control period per sync; optional stuck joint."""

    control_period_s = 0.01

    def __init__(self, q, stuck_joint: int | None = None):
        super().__init__()
        self.q = np.asarray(q, dtype=float)
        self.qd = np.zeros(6)
        self.stuck = stuck_joint
        self.max_step = 0.0
        self.stops = 0

    def connect(self):
        pass

    def close(self):
        pass

    @property
    def is_connected(self):
        return True

    def state(self):
        return RobotState(self.q.copy(), np.zeros(3), np.array([0, 0, 0, 1.0]), 1.0, self.mode, 0.0)

    def speed_j(self, qd, accel=1.2):
        self.qd = np.asarray(qd, dtype=float)

    def move_j(self, q, speed=1.05, accel=1.4):
        self.q = np.asarray(q, dtype=float)

    def set_gripper(self, opening):
        pass

    def stop(self):
        self.qd = np.zeros(6)
        self.stops += 1

    def sync(self):
        step = self.qd * self.control_period_s
        if self.stuck is not None:
            step[self.stuck] = 0.0
        self.max_step = max(self.max_step, float(np.max(np.abs(step))))
        self.q = self.q + step


def test_large_mismatch_refused_small_accepted():
    q = np.zeros(6)
    start = np.array([0.0, 0.0, 0.9, 0.0, 0.0, 0.0])
    with pytest.raises(SafetyStop, match="joint 2 is 0.90 rad"):
        check_engage(q, start)
    check_engage(q, start, margin_rad=1.0)
    check_engage(q, np.full(6, 0.79))
    with pytest.raises(SafetyStop):
        check_engage(q, np.full(6, np.nan))


def test_mismatch_is_not_wrapped():
    d = joint_mismatch(np.zeros(6), np.array([2 * np.pi, 0, 0, 0, 0, 0]))
    assert d[0] == pytest.approx(2 * np.pi)


def test_ramp_arrives_in_small_steps_then_engage_passes():
    robot = KinematicRobot(np.zeros(6))
    target = np.array([0.5, -0.3, 1.2, 0.0, 0.1, -1.0])
    ticks = ramp_to(robot, target, step_rad=0.01)
    assert 120 <= ticks <= 130  # 1.2 rad at 0.01 rad per tick
    assert robot.max_step <= 0.01 + 1e-12
    np.testing.assert_allclose(robot.q, target, atol=1e-3)
    np.testing.assert_array_equal(robot.qd, np.zeros(6))
    check_engage(robot.state().q, target)


def test_ramp_that_cannot_arrive_stops_and_raises():
    robot = KinematicRobot(np.zeros(6), stuck_joint=1)
    with pytest.raises(SafetyStop, match="did not arrive"):
        ramp_to(robot, np.array([0, 0.2, 0, 0, 0, 0]))
    assert robot.stops >= 1
    np.testing.assert_array_equal(robot.qd, np.zeros(6))

import sys
import threading
import time

import numpy as np
import pytest

from fakes import rtde_control, rtde_receive, rtde_world, ur_server
from fakes.robotiq_server import FakeRobotiqServer
from teleskill.errors import ConnectionLostError, SafetyStop
from teleskill.robots.robotiq import RobotiqConfig
from teleskill.robots.ur_rtde_robot import UR3Config, UR3Robot

HOST = rtde_world.HOST


@pytest.fixture
def fake_ur(monkeypatch):
    monkeypatch.setitem(sys.modules, "rtde_control", rtde_control)
    monkeypatch.setitem(sys.modules, "rtde_receive", rtde_receive)
    rtde_world.WORLDS.clear()
    world = rtde_world.add(HOST, q=np.array([0.0, -1.4, -2.0, -2.9, -1.57, 0.0]))
    yield world
    rtde_world.WORLDS.clear()


@pytest.fixture
def robot(fake_ur):
    r = UR3Robot(UR3Config(host=HOST, rtde_frequency_hz=250.0), RobotiqConfig(enabled=False))
    r.connect()
    yield r
    r.close()


def _wait_for(pred, timeout=1.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return False


def test_connect_sets_tcp_and_watchdog(robot, fake_ur):
    assert robot.is_connected
    assert fake_ur.tcp == [0.0, 0.0, 0.127, 0.0, 0.0, 0.0]
    assert fake_ur.watchdog_hz == 10.0
    assert _wait_for(lambda: fake_ur.kicks > 3)


def test_connection_refused_is_clear_and_fast(fake_ur):
    r = UR3Robot(UR3Config(host="127.0.0.2"), RobotiqConfig(enabled=False))
    t0 = time.monotonic()
    with pytest.raises(ConnectionLostError, match=r"127\.0\.0\.2:30004.*remote control"):
        r.connect()
    assert time.monotonic() - t0 < 1.0
    assert not r.is_connected


def test_no_host_says_what_to_set():
    with pytest.raises(ConnectionLostError, match="set robot.host in your workcell file"):
        UR3Robot(UR3Config(host=""), RobotiqConfig(enabled=False)).connect()


def test_missing_ur_rtde_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "rtde_control", None)  # import raises ImportError
    with pytest.raises(ConnectionLostError, match=r"pip install 'teleskill\[ur\]'"):
        UR3Robot(UR3Config(host=HOST), RobotiqConfig(enabled=False)).connect()


def test_state_converts_axis_angle_to_xyzw(robot, fake_ur):
    fake_ur.tcp_pose = [0.4, 0.1, 0.2, 0.0, 0.0, np.pi / 2]
    s = robot.state()
    np.testing.assert_allclose(s.tcp_pos, [0.4, 0.1, 0.2])
    np.testing.assert_allclose(s.tcp_quat, [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-9)
    assert s.vector().shape == (16,)
    np.testing.assert_allclose(s.q, fake_ur.q, atol=0.01)


def test_speed_j_forwarded_then_stale_command_becomes_zero(robot, fake_ur):
    qd = np.array([0.1, 0.0, 0.0, 0.0, 0.0, -0.1])
    robot.speed_j(qd)
    assert _wait_for(lambda: fake_ur.last("speedJ") is not None)
    sent, accel, dt = fake_ur.last("speedJ")
    np.testing.assert_allclose(sent, qd)
    assert accel == 1.2 and dt == pytest.approx(1 / 250)
    # no new command: after the 0.1 s timeout the thread stops the arm on its own
    assert _wait_for(lambda: robot.stale_stops == 1, timeout=0.5)
    t_stop = time.monotonic()
    time.sleep(0.05)
    assert "speedJ" not in fake_ur.names(since=t_stop)
    np.testing.assert_array_equal(fake_ur.qd, np.zeros(6))


def test_non_finite_and_excess_speed_are_made_safe(robot, fake_ur):
    robot.speed_j(np.array([np.nan, 0, 0, 0, 0, 0]))
    assert _wait_for(lambda: fake_ur.last("speedJ") is not None)
    assert fake_ur.last("speedJ")[0] == [0.0] * 6
    robot.speed_j(np.full(6, 10.0))
    assert _wait_for(lambda: fake_ur.last("speedJ")[0] == [1.0] * 6)


def test_drop_mid_motion_stops_and_sends_nothing_more(robot, fake_ur):
    qd = np.full(6, 0.05)
    for _ in range(5):
        robot.speed_j(qd)
        robot.sync()
    t_drop = time.monotonic()
    fake_ur.connected = False
    assert _wait_for(lambda: not robot.is_connected)
    t_fault = time.monotonic()
    assert "speedStop" in fake_ur.names(since=t_drop)
    with pytest.raises(ConnectionLostError, match="reconnect"):
        robot.speed_j(qd)
    with pytest.raises(ConnectionLostError):
        robot.sync()
    time.sleep(0.05)
    motion = {"speedJ", "moveJ"}
    late = [n for n in fake_ur.names(since=t_fault) if n in motion]
    assert late == []
    # explicit reconnection brings it back
    fake_ur.connected = True
    robot.reconnect()
    robot.speed_j(qd)
    assert _wait_for(lambda: fake_ur.last("speedJ") is not None and robot.is_connected)


def test_keyboard_interrupt_in_caller_stops_arm(fake_ur):
    r = UR3Robot(UR3Config(host=HOST, rtde_frequency_hz=250.0), RobotiqConfig(enabled=False))
    with pytest.raises(KeyboardInterrupt):
        with r:
            r.speed_j(np.full(6, 0.05))
            r.sync()
            raise KeyboardInterrupt
    assert fake_ur.names()[-3:].count("speedStop") >= 1
    assert "disconnect" in fake_ur.names()
    np.testing.assert_array_equal(fake_ur.qd, np.zeros(6))
    assert not any(t.name == "ur-rtde-control" and t.is_alive() for t in threading.enumerate())


def test_safety_limit_violation_stops(robot, fake_ur):
    fake_ur.q_limit = 1.0  # the current configuration is outside
    with pytest.raises(SafetyStop, match="safety limits"):
        robot.speed_j(np.full(6, 0.1))
    assert fake_ur.last("speedStop") is not None
    assert fake_ur.last("speedJ") is None


def test_move_j_reaches_target_and_resumes_speed_control(robot, fake_ur):
    target = np.array([0.1, -1.5, -2.0, -2.9, -1.57, 0.2])
    robot.move_j(target)
    assert fake_ur.last("moveJ")[0] == pytest.approx(target.tolist())
    np.testing.assert_allclose(robot.state().q, target, atol=1e-6)
    with pytest.raises(SafetyStop):
        robot.move_j(np.full(6, 7.0))


def test_sync_paces_the_callers_loop(robot):
    robot.control_period_s = 0.02
    t0 = time.monotonic()
    for _ in range(10):
        robot.sync()
    elapsed = time.monotonic() - t0
    assert 0.17 < elapsed < 0.6  # upper bound loose: a loaded CI machine


def test_gripper_through_urcap(fake_ur):
    srv = FakeRobotiqServer(host=HOST)
    try:
        r = UR3Robot(UR3Config(host=HOST, gripper_port=srv.port), RobotiqConfig())
        r.connect()
        r.set_gripper(0.0)
        assert srv.vars["POS"] == 227
        assert r.state().gripper == pytest.approx(0.0)
        r.close()
    finally:
        srv.close()


def test_gripper_failure_stops_the_arm(fake_ur):
    srv = FakeRobotiqServer(host=HOST)
    try:
        r = UR3Robot(UR3Config(host=HOST, gripper_port=srv.port, rtde_frequency_hz=250.0), RobotiqConfig())
        r.connect()
        r.speed_j(np.full(6, 0.05))
        srv.mode = "malformed"
        with pytest.raises(ConnectionLostError, match="PSO xx"):
            r.state()
        assert fake_ur.last("speedStop") is not None
        with pytest.raises(ConnectionLostError):
            r.speed_j(np.full(6, 0.05))
        r.close()
    finally:
        srv.close()


# -- issue 19 item 1: deadlines; item 6: rtde_port -------------------------------------------------------


@pytest.fixture
def silent_controller(fake_ur):
    """A loopback address whose RTDE port accepts and never answers (a wrong device, a half-booted box)."""
    with ur_server.serve_on_free_host(ur_server.silent) as srv:
        yield srv


def test_connect_to_a_silent_rtde_port_fails_within_the_deadline(silent_controller):
    """ur_rtde's constructors wait forever on such a peer (the fake waits HANG_S = 5 s): connect must not."""
    r = UR3Robot(UR3Config(host=silent_controller.host, connect_timeout_s=0.5), RobotiqConfig(enabled=False))
    t0 = time.monotonic()
    with pytest.raises(ConnectionLostError, match=rf"{silent_controller.host}:30004.*protocol-version request"):
        r.connect()
    assert time.monotonic() - t0 < 1.5
    assert not r.is_connected and silent_controller.connections == 1


def test_ctrl_c_during_connect_releases_and_leaves_nothing_running(silent_controller):
    import os
    import signal

    r = UR3Robot(UR3Config(host=silent_controller.host, connect_timeout_s=5.0), RobotiqConfig(enabled=False))
    # a shell that starts the suite in the background leaves SIGINT ignored: install Python's handler here
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            r.connect()
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    assert time.monotonic() - t0 < 2.0
    assert not r.is_connected
    assert not any(t.name == "ur-rtde-control" and t.is_alive() for t in threading.enumerate())


def test_garbage_on_the_rtde_port_is_named(fake_ur):
    with ur_server.serve_on_free_host(ur_server.garbage) as srv:
        r = UR3Robot(UR3Config(host=srv.host), RobotiqConfig(enabled=False))
        with pytest.raises(ConnectionLostError, match="RTDE"):
            r.connect()


def test_a_gripper_trickling_bytes_without_a_line_end_hits_the_request_deadline(fake_ur):
    """One byte every 0.2 s never trips a per-recv timeout of 0.5 s; the request's own deadline must."""
    import socket as socket_mod

    srv = socket_mod.socket()
    srv.bind((HOST, 0))
    srv.listen(1)
    stop = threading.Event()

    def trickle():
        conn, _ = srv.accept()
        with conn:
            t_end = time.monotonic() + 3.0  # bounded: a driver without a request deadline gets a reset at 3 s
            while not stop.is_set() and time.monotonic() < t_end:
                try:
                    conn.sendall(b"x")
                except OSError:
                    return
                time.sleep(0.2)

    th = threading.Thread(target=trickle, daemon=True)
    th.start()
    from teleskill.robots.robotiq import RobotiqGripper

    g = RobotiqGripper(HOST, srv.getsockname()[1], timeout_s=0.5)
    g.connect()
    t0 = time.monotonic()
    try:
        with pytest.raises(ConnectionLostError, match="did not answer"):
            g.opening()
        assert time.monotonic() - t0 < 1.2
    finally:
        stop.set()
        g.close()
        srv.close()
        th.join(timeout=1.0)


def test_rtde_port_other_than_30004_is_refused_not_ignored():
    """ur_rtde's interfaces take no port: robot.rtde_port = 40004 used to be ignored (it connected to 30004)."""
    from teleskill.errors import ConfigError

    with pytest.raises(ConfigError, match=r"rtde_port = 40004.*30004 only"):
        UR3Config(host=HOST, rtde_port=40004)

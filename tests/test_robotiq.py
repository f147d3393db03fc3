import time

import pytest

from fakes.robotiq_server import FakeRobotiqServer
from teleskill.errors import ConnectionLostError
from teleskill.robots.robotiq import RAW_CLOSED, RAW_OPEN, RobotiqGripper, opening_to_raw, raw_to_opening


@pytest.fixture
def server():
    srv = FakeRobotiqServer()
    yield srv
    srv.close()


@pytest.fixture
def gripper():
    made: list[RobotiqGripper] = []

    def make(*args, **kwargs) -> RobotiqGripper:
        made.append(RobotiqGripper(*args, **kwargs))
        return made[-1]

    yield make
    for g in made:
        g.close()


def test_raw_mapping_endpoints_and_roundtrip():
    assert opening_to_raw(1.0) == RAW_OPEN
    assert opening_to_raw(0.0) == RAW_CLOSED
    assert opening_to_raw(2.0) == RAW_OPEN  # clipped
    for x in (0.0, 0.25, 0.5, 0.9, 1.0):
        assert abs(raw_to_opening(opening_to_raw(x)) - x) < 1 / 224


def test_activate_set_and_read(server, gripper):
    g = gripper("127.0.0.1", server.port, speed=0.5, force=1.0)
    g.activate()
    assert server.vars["ACT"] == 1 and server.vars["GTO"] == 1
    assert server.vars["SPE"] == 128 and server.vars["FOR"] == 255
    g.set_opening(0.0)
    assert server.vars["POS"] == RAW_CLOSED
    assert g.opening() == pytest.approx(0.0)
    g.set_opening(0.5)
    assert g.opening() == pytest.approx(0.5, abs=1 / 224)
    assert "GET STA" in server.requests
    g.close()
    assert not g.is_connected


def test_malformed_reply_is_a_clear_error(server, gripper):
    server.mode = "malformed"
    g = gripper("127.0.0.1", server.port)
    g.connect()
    with pytest.raises(ConnectionLostError) as e:
        g.opening()
    msg = str(e.value)
    assert f"127.0.0.1:{server.port}" in msg and "PSO xx" in msg


def test_nak_to_set_is_a_clear_error(server, gripper):
    server.mode = "nak"
    g = gripper("127.0.0.1", server.port)
    g.connect()
    with pytest.raises(ConnectionLostError, match="expected 'ack'"):
        g.set_opening(1.0)


def test_silent_server_times_out_with_host_port(server, gripper):
    server.mode = "silent"
    g = gripper("127.0.0.1", server.port, timeout_s=0.2)
    g.connect()
    t0 = time.monotonic()
    with pytest.raises(ConnectionLostError, match=f"127.0.0.1:{server.port}.*did not answer"):
        g.opening()
    assert time.monotonic() - t0 < 1.0
    assert not g.is_connected


def test_connection_refused_is_quick_and_clear(gripper):
    srv = FakeRobotiqServer()
    port = srv.port
    srv.close()
    g = gripper("127.0.0.1", port)
    t0 = time.monotonic()
    with pytest.raises(ConnectionLostError, match="URCap"):
        g.connect()
    assert time.monotonic() - t0 < 1.0


def test_missing_host_says_what_to_set(gripper):
    with pytest.raises(ConnectionLostError, match="robot.host"):
        gripper("").connect()


def test_invalid_opening_rejected(server, gripper):
    g = gripper("127.0.0.1", server.port)
    g.connect()
    with pytest.raises(ValueError):
        g.set_opening(float("nan"))

import sys

import numpy as np
import pytest

from fakes import pyrealsense2 as fake_rs
from teleskill.cameras.realsense import RealSenseCamera, RealSenseConfig, list_serials
from teleskill.errors import ConnectionLostError


@pytest.fixture
def rs(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", fake_rs)
    return fake_rs.reset()


def test_rgb_frames_with_timestamps(rs):
    cam = RealSenseCamera(RealSenseConfig(serial="000111", width=64, height=48, fps=30))
    f1, f2 = cam.read(), cam.read()
    assert f1.image.shape == (48, 64, 3) and f1.image.dtype == np.uint8 and f1.channel_order == "RGB"
    assert f2.timestamp - f1.timestamp == pytest.approx(1 / 30)
    assert ("color", 64, 48, "rgb8", 30) in rs.enabled and ("device", "000111") in rs.enabled
    cam.close()
    assert list_serials() == ["000111"]


def test_missing_package_camera_and_serial(rs, monkeypatch):
    rs.serials = []
    with pytest.raises(ConnectionLostError, match="no RealSense camera found"):
        RealSenseCamera().connect()
    rs.serials = ["222"]
    with pytest.raises(ConnectionLostError, match="camera.serial"):
        RealSenseCamera("333").connect()
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    with pytest.raises(ConnectionLostError, match=r"pip install 'teleskill\[realsense\]'"):
        RealSenseCamera().connect()


def test_no_frame_is_a_clear_error(rs):
    cam = RealSenseCamera(width=64, height=48)
    cam.connect()
    rs.deliver = False
    with pytest.raises(ConnectionLostError, match="no frame within"):
        cam.read()

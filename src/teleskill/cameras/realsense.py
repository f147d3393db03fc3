"""Intel RealSense colour camera (the paper: D435, 640x480 at 30 fps) through pyrealsense2.

The colour stream is requested as ``rgb8``, so frames are RGB like everywhere in teleskill. Frame
timestamps are the camera's (``get_timestamp()``, milliseconds, global-time domain when the device
supports it) converted to seconds.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from teleskill.cameras.base import Camera, Frame
from teleskill.config import Config, num
from teleskill.errors import ConnectionLostError


@dataclass
class RealSenseConfig(Config):
    """The RealSense colour camera (the paper: D435, 640x480 at 30 fps): the ``[camera]`` section of the
    workcell file.

    Attributes:
        serial: camera serial number; empty = the first camera found.
        width: image width [px].
        height: image height [px].
        fps: frame rate [Hz].
        timeout_s: longest wait for one frame [s].
    """

    serial: str = ""
    width: int = num(640, ge=1, le=8192)
    height: int = num(480, ge=1, le=8192)
    fps: int = num(30, ge=1, le=1000)
    timeout_s: float = num(1.0, gt=0.0, le=60.0)


def _import_rs() -> ModuleType:
    try:
        return importlib.import_module("pyrealsense2")
    except ImportError as e:
        raise ConnectionLostError("pyrealsense2 is not installed: pip install 'teleskill[realsense]'") from e


def list_serials() -> list[str]:
    """Serial numbers of the RealSense cameras plugged in (ConnectionLostError without pyrealsense2)."""
    rs = _import_rs()
    return [d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()]


class RealSenseCamera(Camera):
    """A RealSense colour stream.

    Args:
        serial: camera serial number ("" = the first camera found), or a whole ``[camera]`` section
            (:class:`RealSenseConfig`).
        width: image width [px].
        height: image height [px].
        fps: frame rate [Hz].
        timeout_s: longest wait for one frame [s].
    """

    def __init__(
        self,
        serial: str | RealSenseConfig = "",
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        timeout_s: float = 1.0,
    ) -> None:
        if isinstance(serial, RealSenseConfig):
            c = serial
            serial, width, height, fps, timeout_s = c.serial, c.width, c.height, c.fps, c.timeout_s
        self.serial, self.width, self.height, self.fps, self.timeout_s = serial, width, height, fps, timeout_s
        self._rs: ModuleType | None = None
        self._pipeline = None

    @property
    def name(self) -> str:
        return f"RealSense {self.serial or '(first found)'} {self.width}x{self.height}@{self.fps}"

    def connect(self) -> None:
        """Start the colour stream. ConnectionLostError when the package or the camera is missing."""
        if self._pipeline is not None:
            return
        rs = _import_rs()
        serials = [d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()]
        if not serials:
            raise ConnectionLostError(
                "no RealSense camera found: plug it into a USB 3 port (check `rs-enumerate-devices`)"
            )
        if self.serial and self.serial not in serials:
            raise ConnectionLostError(
                f"RealSense camera {self.serial} not found (connected: {serials}); "
                "fix camera.serial in your workcell file"
            )
        cfg = rs.config()
        if self.serial:
            cfg.enable_device(self.serial)
        cfg.enable_stream(rs.stream.color, self.width, self.height, rs.format.rgb8, self.fps)
        pipeline = rs.pipeline()
        try:
            pipeline.start(cfg)
        except RuntimeError as e:
            raise ConnectionLostError(
                f"{self.name} could not start ({e}); check the camera supports this resolution and frame "
                "rate (camera.width/height/fps) and that no other program uses it"
            ) from e
        self._rs, self._pipeline = rs, pipeline

    def read(self) -> Frame:
        """The next colour frame, RGB uint8 (H, W, 3); connects on first use."""
        if self._pipeline is None:
            self.connect()
        try:
            frames = self._pipeline.wait_for_frames(int(self.timeout_s * 1000))
            color = frames.get_color_frame()
            if not color:
                raise RuntimeError("the frame set holds no colour frame")
            image = np.asanyarray(color.get_data()).copy()
            stamp = float(color.get_timestamp()) / 1000.0
        except RuntimeError as e:
            self.close()
            raise ConnectionLostError(
                f"{self.name} delivered no frame within {self.timeout_s} s ({e}); check the USB cable"
            ) from e
        if image.shape != (self.height, self.width, 3) or image.dtype != np.uint8:
            raise ConnectionLostError(
                f"{self.name} delivered a {image.dtype} image of shape {image.shape}, expected uint8 "
                f"({self.height}, {self.width}, 3)"
            )
        return Frame(image=image, timestamp=stamp, channel_order="RGB")

    def close(self) -> None:
        """Stop the stream (idempotent, never raises)."""
        pipeline, self._pipeline = self._pipeline, None
        if pipeline is not None:
            try:
                pipeline.stop()
            except RuntimeError:
                pass

"""Fake ``pyrealsense2`` with configurable devices; tests drive it through :data:`STATE`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class camera_info:  # noqa: N801 - mirrors the real module
    serial_number = "serial_number"


class stream:  # noqa: N801
    color = "color"


class format:  # noqa: N801, A001
    rgb8 = "rgb8"


@dataclass
class FakeRS:
    serials: list[str] = field(default_factory=lambda: ["000111"])
    deliver: bool = True
    enabled: list[tuple] = field(default_factory=list)
    stamp_ms: float = 1000.0


STATE = FakeRS()


def reset() -> FakeRS:
    global STATE
    STATE = FakeRS()
    return STATE


class _Device:
    def __init__(self, serial: str) -> None:
        self._serial = serial

    def get_info(self, what: str) -> str:
        return self._serial


class context:  # noqa: N801
    def query_devices(self) -> list[_Device]:
        return [_Device(s) for s in STATE.serials]


class config:  # noqa: N801
    def __init__(self) -> None:
        self.size = (640, 480)

    def enable_device(self, serial: str) -> None:
        STATE.enabled.append(("device", serial))

    def enable_stream(self, kind: str, width: int, height: int, fmt: str, fps: int) -> None:
        STATE.enabled.append((kind, width, height, fmt, fps))
        self.size = (width, height)


class _Color:
    def __init__(self, w: int, h: int) -> None:
        self._img = np.full((h, w, 3), 7, dtype=np.uint8)

    def __bool__(self) -> bool:
        return True

    def get_data(self) -> np.ndarray:
        return self._img

    def get_timestamp(self) -> float:
        STATE.stamp_ms += 1000.0 / 30
        return STATE.stamp_ms


class _Frames:
    def __init__(self, w: int, h: int) -> None:
        self._c = _Color(w, h)

    def get_color_frame(self) -> _Color:
        return self._c


class pipeline:  # noqa: N801
    def start(self, cfg: config) -> None:
        self._size = cfg.size

    def wait_for_frames(self, timeout_ms: int = 5000) -> _Frames:
        if not STATE.deliver:
            raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
        return _Frames(*self._size)

    def stop(self) -> None:
        pass

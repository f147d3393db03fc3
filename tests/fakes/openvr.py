"""Fake ``openvr`` (pyopenvr) with one controller; tests drive it through :data:`STATE`."""

from __future__ import annotations

from dataclasses import dataclass, field

VRApplication_Other = 4
TrackingUniverseStanding = 1
k_unMaxTrackedDeviceCount = 64
TrackedDeviceClass_Invalid = 0
TrackedDeviceClass_HMD = 1
TrackedDeviceClass_Controller = 2


class error_code:  # noqa: N801 - mirrors the real module's namespace
    class InitError(Exception):
        pass

    class InitError_Init_PathRegistryNotFound(InitError):
        pass


class _Vec:
    def __init__(self, *xs: float) -> None:
        self.v = list(xs)


class _Axis:
    def __init__(self, x: float = 0.0, y: float = 0.0) -> None:
        self.x, self.y = x, y


class _Matrix34:
    def __init__(self, rows: list[list[float]]) -> None:
        self.m = rows


class _Pose:
    def __init__(self, state: FakeVR) -> None:
        self.mDeviceToAbsoluteTracking = _Matrix34([row[:] for row in state.matrix])
        self.vVelocity = _Vec(*state.velocity)
        self.bPoseIsValid = state.pose_valid
        self.bDeviceIsConnected = state.connected


class _ControllerState:
    def __init__(self, state: FakeVR) -> None:
        self.rAxis = [_Axis(*state.trackpad), _Axis(state.trigger, 0.0)] + [_Axis() for _ in range(3)]
        self.ulButtonPressed = state.buttons


@dataclass
class FakeVR:
    steamvr_running: bool = True
    controller_index: int | None = 3
    matrix: list[list[float]] = field(
        default_factory=lambda: [[1.0, 0.0, 0.0, 0.1], [0.0, 1.0, 0.0, 1.2], [0.0, 0.0, 1.0, -0.3]]
    )
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pose_valid: bool = True
    connected: bool = True
    trigger: float = 0.0
    trackpad: tuple[float, float] = (0.0, 0.0)
    buttons: int = 0
    haptics: list[tuple[int, int, int]] = field(default_factory=list)
    shutdowns: int = 0


STATE = FakeVR()


def reset() -> FakeVR:
    global STATE
    STATE = FakeVR()
    return STATE


class _System:
    def getTrackedDeviceClass(self, index: int) -> int:
        if index == 0:
            return TrackedDeviceClass_HMD
        if index == STATE.controller_index:
            return TrackedDeviceClass_Controller
        return TrackedDeviceClass_Invalid

    def getDeviceToAbsoluteTrackingPose(self, origin: int, predicted: float, poses: int) -> list[_Pose]:
        return [_Pose(STATE) for _ in range(poses)]

    def getControllerState(self, index: int) -> tuple[bool, _ControllerState]:
        return index == STATE.controller_index and STATE.connected, _ControllerState(STATE)

    def triggerHapticPulse(self, index: int, axis: int, duration_us: int) -> None:
        STATE.haptics.append((index, axis, duration_us))


def init(application_type: int, startup_info: object = None) -> _System:
    if not STATE.steamvr_running:
        raise error_code.InitError_Init_PathRegistryNotFound("Init_PathRegistryNotFound (110)")
    return _System()


def shutdown() -> None:
    STATE.shutdowns += 1

"""The HTC VIVE controller over OpenVR (pyopenvr), read without the headset display.

Per :meth:`ViveDevice.read`: the pose of the first controller found, from
``getDeviceToAbsoluteTrackingPose(TrackingUniverseStanding, 0, k_unMaxTrackedDeviceCount)``
(3x4 matrix -> position [m] + quaternion xyzw, OpenVR's standing universe, y up) and OpenVR's own
``vVelocity`` [m/s]; buttons from ``getControllerState``: trigger = ``rAxis[1].x``, trackpad =
``rAxis[0]`` (x, y), and bits of ``ulButtonPressed``: trackpad pressed = bit 32, menu = bit 1,
grip = bit 2. A lost pose or a disconnected controller gives ``tracking_valid=False`` with zero
velocity and the trigger released; button semantics are :mod:`teleskill.teleop.buttons`' job.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from types import ModuleType

import numpy as np
from scipy.spatial.transform import Rotation

from teleskill.config import Config, num
from teleskill.devices.base import ControllerSample, Device
from teleskill.errors import ConfigError, ConnectionLostError
from teleskill.geometry.frames import VRCalibration

BIT_MENU = 1
BIT_GRIP = 2
BIT_TRACKPAD = 32

_STEAMVR_HINT = (
    "start SteamVR, switch the VIVE controller on and check it shows as tracked in the SteamVR "
    "window, then retry (or use --device keyboard at a desk without VR)"
)


@dataclass
class ViveConfig(Config):
    """The VIVE controller, its calibration to the robot base frame and its dead-man trigger: the ``[vr]``
    section of the workcell file.

    ``trigger_threshold`` is the one dead-man threshold: the teleop step (``TeleopConfig.vr``) and the
    takeover supervisor (``TakeoverConfig.vr``) read it from here.

    Attributes:
        calibration_a: 3x3 rotation from the tracking frame to the robot base frame (row-major; default
            ``robot = (vr_z, vr_x, vr_y)``, :mod:`teleskill.geometry.frames`).
        calibration_b: 3x3 fixed controller-to-tool rotation (row-major); ``R_tool = A @ R_vr @ B``.
        trigger_threshold: trigger value (0..1) above which the dead man is held.
        predicted_s: pose prediction horizon passed to OpenVR [s] (0 = now).
        haptic_max_us: pulse length at full haptic strength [us] (OpenVR's legacy limit is 3999).
    """

    calibration_a: list[list[float]] = num(VRCalibration().A, ge=-1.0, le=1.0)
    calibration_b: list[list[float]] = num(VRCalibration().B, ge=-1.0, le=1.0)
    trigger_threshold: float = num(0.5, ge=0.0, lt=1.0)
    predicted_s: float = num(0.0, ge=0.0, le=1.0)
    haptic_max_us: int = num(3999, ge=1, le=3999)

    def check(self) -> None:
        for name in ("calibration_a", "calibration_b"):
            m = getattr(self, name)
            if len(m) != 3 or any(len(row) != 3 for row in m):
                raise ConfigError(f"vr.{name} must be a 3x3 matrix (three rows of three numbers)")
        try:  # a proper rotation each: finite, orthonormal, det +1 (what teleop needs)
            self.calibration()
        except ConfigError as e:
            raise ConfigError(f"vr.calibration_a/b: {e}") from None

    def calibration(self) -> VRCalibration:
        """The tracking-frame -> base-frame calibration of these matrices."""
        return VRCalibration(self.calibration_a, self.calibration_b)


def _rows(matrix: object) -> list[list[float]]:
    m = getattr(matrix, "m", matrix)
    return [[float(m[i][j]) for j in range(4)] for i in range(3)]


def _vec3(vec: object) -> np.ndarray:
    v = getattr(vec, "v", vec)
    return np.array([float(v[0]), float(v[1]), float(v[2])])


class ViveDevice(Device):
    """The first VIVE controller SteamVR tracks, as a :class:`Device`."""

    def __init__(self, config: ViveConfig | None = None) -> None:
        self.config = config or ViveConfig()
        self._ovr: ModuleType | None = None
        self._vr = None
        self._index: int | None = None
        self._last_orientation = np.array([0.0, 0.0, 0.0, 1.0])

    @property
    def controller_index(self) -> int | None:
        """OpenVR device index of the controller in use."""
        return self._index

    def connect(self) -> None:
        """Initialise OpenVR and find a controller. ConnectionLostError (one clear message) when the
        ``openvr`` package, SteamVR or the controller is missing."""
        if self._vr is not None:
            return
        try:
            ovr = importlib.import_module("openvr")
        except ImportError as e:
            raise ConnectionLostError("the openvr package is not installed: pip install 'teleskill[vr]'") from e
        try:
            vr = ovr.init(ovr.VRApplication_Other)
        except ovr.error_code.InitError as e:
            raise ConnectionLostError(f"SteamVR is not running or not installed (OpenVR: {e!r}); {_STEAMVR_HINT}") from None
        self._ovr, self._vr = ovr, vr
        self._index = self._find_controller()
        if self._index is None:
            self.close()
            raise ConnectionLostError(f"SteamVR runs but no VIVE controller is connected; {_STEAMVR_HINT}")

    def _find_controller(self) -> int | None:
        ovr = self._ovr
        for i in range(ovr.k_unMaxTrackedDeviceCount):
            if self._vr.getTrackedDeviceClass(i) == ovr.TrackedDeviceClass_Controller:
                return i
        return None

    def _invalid(self, now: float) -> ControllerSample:
        return ControllerSample(timestamp=now, orientation=self._last_orientation.copy(), tracking_valid=False)

    def read(self, now: float) -> ControllerSample:
        """The controller at loop time ``now`` [s]; never raises for a lost stream."""
        if self._vr is None:
            return self._invalid(now)
        ovr = self._ovr
        try:
            if self._index is None:
                self._index = self._find_controller()
                if self._index is None:
                    return self._invalid(now)
            poses = self._vr.getDeviceToAbsoluteTrackingPose(
                ovr.TrackingUniverseStanding, self.config.predicted_s, ovr.k_unMaxTrackedDeviceCount
            )
            pose = poses[self._index]
            ok, st = self._vr.getControllerState(self._index)
            if not ok or not pose.bDeviceIsConnected:
                self._index = None  # look for the controller again next tick
                return self._invalid(now)
            m = np.array(_rows(pose.mDeviceToAbsoluteTracking))
            velocity = _vec3(pose.vVelocity)
            pressed = int(st.ulButtonPressed)
            trigger = float(st.rAxis[1].x)
            pad = (float(st.rAxis[0].x), float(st.rAxis[0].y))
        except Exception:  # a driver hiccup is a lost sample, never an exception in the control loop
            return self._invalid(now)
        buttons = {
            "grip": bool(pressed >> BIT_GRIP & 1),
            "menu": bool(pressed >> BIT_MENU & 1),
            "trackpad_pressed": bool(pressed >> BIT_TRACKPAD & 1),
            "trackpad": pad if all(math.isfinite(x) for x in pad) else (0.0, 0.0),
        }
        finite = bool(np.all(np.isfinite(m)) and np.all(np.isfinite(velocity)) and math.isfinite(trigger))
        if not (pose.bPoseIsValid and finite):
            return ControllerSample(
                timestamp=now, orientation=self._last_orientation.copy(), tracking_valid=False, **buttons
            )
        self._last_orientation = Rotation.from_matrix(m[:, :3]).as_quat()
        return ControllerSample(
            timestamp=now,
            linear_velocity=velocity,
            orientation=self._last_orientation.copy(),
            position=m[:, 3].copy(),
            trigger=min(max(trigger, 0.0), 1.0),
            **buttons,
        )

    def haptic(self, strength: float, duration_s: float = 0.05) -> None:
        """One haptic pulse of ``strength`` 0..1 (pulse length ``strength * haptic_max_us``). Never raises."""
        if self._vr is None or self._index is None or not math.isfinite(strength):
            return
        us = int(min(max(strength, 0.0), 1.0) * self.config.haptic_max_us)
        try:
            self._vr.triggerHapticPulse(self._index, 0, us)
        except Exception:  # haptics are a courtesy; a failure must not stop the loop
            pass

    def close(self) -> None:
        """Shut OpenVR down (idempotent, never raises)."""
        ovr, self._vr, self._index = self._ovr, None, None
        if ovr is not None:
            try:
                ovr.shutdown()
            except Exception:  # releasing must never raise
                pass

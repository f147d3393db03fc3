"""Operator input devices behind one interface (:class:`teleskill.devices.base.Device`): the HTC VIVE
over OpenVR, a keyboard, a replay of a recorded controller trace, and the simulated operator."""

from teleskill.devices.base import ControllerSample, Device

__all__ = ["ControllerSample", "Device"]

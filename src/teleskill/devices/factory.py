"""``make_device``: the operator device named in a config (``vive``, ``keyboard``, ``replay``, or a registered one).

A device factory takes the workcell config (VR calibration, trigger) and keyword options::

    @DEVICES.register("glove")
    class GloveDevice(Device):
        def __init__(self, wcfg: WorkcellConfig, **options): ...
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from teleskill.devices.base import Device
from teleskill.errors import ConfigError
from teleskill.registry import Registry
from teleskill.workcell_config import WorkcellConfig

#: device name -> factory ``(wcfg, **options) -> Device``.
DEVICES: Registry[Device] = Registry("device")


@DEVICES.register("vive")
def _vive(wcfg: WorkcellConfig, **options: Any) -> Device:
    from teleskill.devices.vive import ViveDevice

    return ViveDevice(wcfg.vr)


@DEVICES.register("keyboard")
def _keyboard(wcfg: WorkcellConfig, **options: Any) -> Device:
    from teleskill.devices.keyboard import KeyboardConfig, KeyboardDevice

    return KeyboardDevice(KeyboardConfig(calibration_a=wcfg.vr.calibration_a, calibration_b=wcfg.vr.calibration_b))


@DEVICES.register("replay")
def _replay(wcfg: WorkcellConfig, trace: str | Path | None = None, **options: Any) -> Device:
    if trace is None:
        raise ConfigError("device replay needs a recorded controller trace (--trace FILE)")
    from teleskill.devices.replay import ReplayDevice

    return ReplayDevice(trace)


def make_device(name: str, wcfg: WorkcellConfig | None = None, **options: Any) -> Device:
    """The (unconnected) device ``name``; ``options`` go to its factory (``trace=`` for ``replay``).

    Raises:
        ConfigError: an unknown name (the message lists the registered ones) or a missing option.
    """
    return DEVICES.make(name, wcfg or WorkcellConfig(), **options)

"""``make_camera``: the camera named in a config (``realsense``, or a registered one).

A camera factory takes the workcell config and returns an unopened :class:`teleskill.cameras.base.Camera`.
Simulated cameras are rendered by the simulated workcell (``SimWorkcell.render``), not made here.
"""

from __future__ import annotations

from teleskill.cameras.base import Camera
from teleskill.registry import Registry
from teleskill.workcell_config import WorkcellConfig

#: camera name -> factory ``(wcfg) -> Camera``.
CAMERAS: Registry[Camera] = Registry("camera")


@CAMERAS.register("realsense")
def _realsense(wcfg: WorkcellConfig) -> Camera:
    from teleskill.cameras.realsense import RealSenseCamera

    return RealSenseCamera(wcfg.camera)


def make_camera(name: str = "realsense", wcfg: WorkcellConfig | None = None) -> Camera:
    """The (unopened) camera ``name`` configured by ``wcfg`` (defaults when None).

    Raises:
        ConfigError: an unknown name (the message lists the registered ones).
    """
    return CAMERAS.make(name, wcfg or WorkcellConfig())

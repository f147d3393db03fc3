"""Cameras behind one interface (:class:`teleskill.cameras.base.Camera`): the RealSense colour stream
(:mod:`teleskill.cameras.realsense`) and the simulator's rendered cameras."""

from teleskill.cameras.base import Camera, Frame

__all__ = ["Camera", "Frame"]

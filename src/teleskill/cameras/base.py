"""The camera interface shared by the RealSense driver and the simulator's cameras."""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np


@dataclass
class Frame:
    """One colour image.

    Attributes:
        image: pixels, ``uint8`` array of shape (H, W, 3), channel order given by ``channel_order``.
        timestamp: capture time [s] (the camera's clock converted to seconds).
        channel_order: ``"RGB"`` everywhere in teleskill.
    """

    image: np.ndarray
    timestamp: float
    channel_order: str = "RGB"


class Camera(abc.ABC):
    """A colour camera: ``connect()``, then ``read()`` frames, then ``close()``."""

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the camera; raise :class:`teleskill.errors.ConnectionLostError` with a clear message."""

    @abc.abstractmethod
    def read(self) -> Frame:
        """The next frame (blocks at most the camera's frame timeout)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the camera (idempotent, never raises)."""

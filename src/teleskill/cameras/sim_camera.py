"""A camera of the simulated workcell behind the :class:`teleskill.cameras.base.Camera` interface."""

from __future__ import annotations

from typing import TYPE_CHECKING

from teleskill.cameras.base import Camera, Frame

if TYPE_CHECKING:
    from teleskill.sim.workcell import SimWorkcell


class SimCamera(Camera):
    """Renders one of the workcell's cameras (``"rear"``: the policy's view, ``"front"``: evaluation view).

    Args:
        workcell: the simulated workcell.
        name: camera name.
        height, width: image size [px].
    """

    def __init__(self, workcell: SimWorkcell, name: str = "rear", height: int = 128, width: int = 128) -> None:
        self.workcell, self.name, self.height, self.width = workcell, name, height, width

    def connect(self) -> None:
        """Nothing to open: the workcell renders on demand."""

    def close(self) -> None:
        """Nothing to release (the workcell owns the renderers)."""

    def read(self) -> Frame:
        """RGB uint8 (height, width, 3) at the current simulation time."""
        return Frame(image=self.workcell.render(self.name, self.height, self.width), timestamp=self.workcell.time)

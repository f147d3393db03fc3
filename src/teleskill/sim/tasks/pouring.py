"""Pouring: grasp the bottle of beads, lift it, tip it over the cup; success when the beads are in the cup.

Flags (latched over the episode): ``bottle_lifted``, ``bottle_dropped`` (lifted, then lost by the
gripper while falling or tipped), ``bottle_fallen`` (lying tipped on the table, not held),
``beads_spilled`` (more than ``spill_fraction`` of the beads on the table outside the cup).
"""

from __future__ import annotations

import numpy as np

from teleskill.sim.scene import (
    BOTTLE_RADIUS,
    BOTTLE_TOP,
    CUP_HEIGHT,
    CUP_RADIUS,
    NECK_RADIUS,
    ObjectSet,
)
from teleskill.sim.tasks.base import Task, TaskStatus

#: height of the recommended grasp point (TCP) above the bottle's bottom [m].
BOTTLE_GRASP_HEIGHT = 0.07


def _bead_lattice(n: int, radius: float) -> np.ndarray:
    """``n`` bead centres inside the bottle, bottle frame [m], shape (n, 3)."""
    pitch = 2 * radius * 1.05
    ring = [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1), (2, 0), (-2, 0), (0, 2), (0, -2)]
    inner = BOTTLE_RADIUS - 0.004 - radius
    layer = [(i * pitch, j * pitch) for i, j in ring if np.hypot(i * pitch, j * pitch) <= inner]
    z0 = 0.008 + radius + 0.001
    return np.array([(*layer[k % len(layer)], z0 + pitch * (k // len(layer))) for k in range(n)])


class PouringTask(Task):
    """Pour the beads from the bottle into the cup (forward configuration)."""

    name = "pouring"
    mode = "forward"
    objects = ObjectSet(pouring=True)
    failure_flags = ("bottle_dropped", "bottle_fallen", "beads_spilled")

    def bind(self, model, data, robot) -> None:  # noqa: ANN001 - see Task.bind
        super().bind(model, data, robot)
        p = self.cfg.pouring
        self._beads = np.array([model.body(f"bead{i}").id for i in range(p.n_beads)])
        self._bottle = model.body("bottle").id
        self._lattice = _bead_lattice(p.n_beads, p.bead_radius_m)

    def randomise(self, rng: np.random.Generator) -> None:
        p = self.cfg.pouring
        bottle = np.array([rng.uniform(*p.bottle_x), rng.uniform(*p.bottle_y), 0.0])
        cup = np.array([rng.uniform(*p.cup_x), rng.uniform(*p.cup_y), 0.0])
        self.set_free_pose("bottle", bottle)
        self.set_mocap_pos("cup", cup)
        for k, b in enumerate(self._beads):
            j = self.model.body_jntadr[b]
            adr, dadr = self.model.jnt_qposadr[j], self.model.jnt_dofadr[j]
            self.data.qpos[adr : adr + 3] = bottle + self._lattice[k]
            self.data.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)
            self.data.qvel[dadr : dadr + 6] = 0.0
        self._bottle_z0 = 0.0
        self.flags = {f: False for f in ("bottle_lifted", *self.failure_flags)}

    def settle(self) -> None:
        import mujoco

        for _ in range(round(self.cfg.pouring.settle_s / self.model.opt.timestep)):
            mujoco.mj_step(self.model, self.data)

    def _bead_fractions(self) -> tuple[float, float]:
        pos = self.data.xpos[self._beads]
        cup = self.data.mocap_pos[self.model.body_mocapid[self.model.body("cup").id]]
        rel = pos - cup
        in_cup = (np.hypot(rel[:, 0], rel[:, 1]) < CUP_RADIUS - 0.004) & (rel[:, 2] > 0) & (rel[:, 2] < CUP_HEIGHT + 0.01)
        bpos, bmat = self.data.xpos[self._bottle], self.data.xmat[self._bottle].reshape(3, 3)
        local = (pos - bpos) @ bmat
        in_bottle = (np.hypot(local[:, 0], local[:, 1]) < BOTTLE_RADIUS) & (local[:, 2] > -0.005) & (
            local[:, 2] < BOTTLE_TOP + 0.005
        )
        spilled = ~in_cup & ~in_bottle & (pos[:, 2] < 0.03)
        n = len(self._beads)
        return float(in_cup.sum()) / n, float(spilled.sum()) / n

    def _tilt(self) -> float:
        """Angle between the bottle axis and the vertical [rad]."""
        return float(np.arccos(np.clip(self.data.xmat[self._bottle].reshape(3, 3)[2, 2], -1.0, 1.0)))

    def observe(self) -> None:
        z = float(self.data.xpos[self._bottle][2])
        held = self.held("bottle")
        tilt = self._tilt()
        if z > self._bottle_z0 + 0.03:
            self.flags["bottle_lifted"] = True
        if self.flags["bottle_lifted"] and not held and (self.body_velocity("bottle")[2] < -0.3 or tilt > np.pi / 4):
            self.flags["bottle_dropped"] = True
        if not held and tilt > np.pi / 3 and z < 0.06:
            self.flags["bottle_fallen"] = True
        _, spilled = self._bead_fractions()
        if spilled > self.cfg.pouring.spill_fraction:
            self.flags["beads_spilled"] = True

    def evaluate(self) -> TaskStatus:
        in_cup, spilled = self._bead_fractions()
        success = in_cup >= self.cfg.pouring.success_fraction
        return TaskStatus(
            success=success,
            failure=None if success else self.status_failure(),
            flags=dict(self.flags),
            beads_in_cup=in_cup,
            beads_spilled=spilled,
            object_in_target=success,
        )

    def object_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {"bottle": self.body_pose("bottle"), "cup": self.body_pose("cup")}

    def task_info(self) -> dict:
        return {
            "task": self.name,
            "mode": self.mode,
            "object": "bottle",
            "target": "cup",
            "grasp_height": BOTTLE_GRASP_HEIGHT,
            "bottle_radius": BOTTLE_RADIUS,
            "bottle_height": BOTTLE_TOP,
            "neck_radius": NECK_RADIUS,
            "cup_radius": CUP_RADIUS,
            "cup_height": CUP_HEIGHT,
            "n_beads": self.cfg.pouring.n_beads,
        }

    @property
    def disturbance_bodies(self) -> dict[str, str]:
        return {"target": "cup", "object": "bottle"}

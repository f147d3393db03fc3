"""Safety monitor of the simulated arm: self-collision, table collision, object collision, joint limits, over-speed.

It classifies MuJoCo contacts by what they touch. Adjacent links never collide (MuJoCo filters
parent-child pairs, and the wrist 1 / wrist 3 pair is excluded in the scene because the real wrist is
built so they cannot meet). Finger pads and finger links may touch objects; any other robot geom
touching an object is an ``object_collision``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from teleskill.sim.config import SafetyConfig
from teleskill.sim.gripper import FINGER_BODIES
from teleskill.sim.scene import BEAD_CT, OBJECT_CT, ROBOT_CT, TABLE_CT

#: event kinds that latch an emergency stop (``object_collision`` only when configured).
ESTOP_KINDS: frozenset[str] = frozenset({"self_collision", "table_collision", "joint_limit", "over_speed"})

_OTHER, _TABLE, _ARM, _FINGER, _OBJECT, _BEAD = range(6)


@dataclass(frozen=True)
class SafetyEvent:
    """One safety event.

    Attributes:
        kind: ``self_collision``, ``table_collision``, ``object_collision``, ``joint_limit`` or ``over_speed``.
        time: simulation time [s].
        detail: human-readable description (which geoms or joint).
    """

    kind: str
    time: float
    detail: str


class SafetyMonitor:
    """Checks one MuJoCo state for safety events.

    Args:
        model: the compiled workcell.
        arm_qpos_adr: qpos addresses of the 6 arm joints, shape (6,).
        arm_dof_adr: qvel addresses of the 6 arm joints, shape (6,).
        q_limits: (6, 2) joint ranges [rad].
        qd_max: UR3 joint speed limits [rad/s], shape (6,).
        cfg: thresholds.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        arm_qpos_adr: np.ndarray,
        arm_dof_adr: np.ndarray,
        q_limits: np.ndarray,
        qd_max: np.ndarray,
        cfg: SafetyConfig,
    ) -> None:
        self.cfg = cfg
        self._model = model
        self._qadr, self._dadr = arm_qpos_adr, arm_dof_adr
        self._q_lo = q_limits[:, 0] + cfg.joint_limit_margin_rad
        self._q_hi = q_limits[:, 1] - cfg.joint_limit_margin_rad
        self._qd_max = qd_max * cfg.over_speed_factor
        finger_ids = {model.body(b).id for b in FINGER_BODIES}
        cls = np.full(model.ngeom, _OTHER, dtype=np.int8)
        for g in range(model.ngeom):
            ct = int(model.geom_contype[g])
            if ct == TABLE_CT:
                cls[g] = _TABLE
            elif ct == ROBOT_CT:
                cls[g] = _FINGER if int(model.geom_bodyid[g]) in finger_ids else _ARM
            elif ct == OBJECT_CT:
                cls[g] = _OBJECT
            elif ct == BEAD_CT:
                cls[g] = _BEAD
        self._cls = cls
        self._touching: set[tuple[int, int]] = set()
        self._active: set[str] = set()

    def reset(self) -> None:
        """Forget contacts and conditions seen so far (new episode)."""
        self._touching.clear()
        self._active.clear()

    def _name(self, g: int) -> str:
        return self._model.geom(g).name or f"geom{g}"

    def check(self, data: mujoco.MjData) -> list[SafetyEvent]:
        """Events that start in the current state (each condition is reported at its onset only)."""
        events: list[SafetyEvent] = []
        t = float(data.time)
        n = data.ncon
        if n:
            g1 = np.asarray(data.contact.geom1[:n])
            g2 = np.asarray(data.contact.geom2[:n])
            c1, c2 = self._cls[g1], self._cls[g2]
            robot1 = (c1 == _ARM) | (c1 == _FINGER)
            robot2 = (c2 == _ARM) | (c2 == _FINGER)
            for i in np.flatnonzero(robot1 & robot2)[:1]:
                events.append(SafetyEvent("self_collision", t, f"{self._name(g1[i])} touches {self._name(g2[i])}"))
            for i in np.flatnonzero((robot1 & (c2 == _TABLE)) | (robot2 & (c1 == _TABLE)))[:1]:
                events.append(SafetyEvent("table_collision", t, f"{self._name(g1[i])} touches {self._name(g2[i])}"))
            hits = np.flatnonzero(((c1 == _ARM) & (c2 == _OBJECT)) | ((c2 == _ARM) & (c1 == _OBJECT)))
            now = {(int(g1[i]), int(g2[i])) for i in hits}
            for pair in sorted(now - self._touching):
                events.append(SafetyEvent("object_collision", t, f"{self._name(pair[0])} touches {self._name(pair[1])}"))
            self._touching = now
        else:
            self._touching = set()
        q = data.qpos[self._qadr]
        bad = np.flatnonzero((q < self._q_lo) | (q > self._q_hi))
        if bad.size:
            j = int(bad[0])
            events.append(SafetyEvent("joint_limit", t, f"joint {j} at {q[j]:.3f} rad is at its limit"))
        qd = data.qvel[self._dadr]
        fast = np.flatnonzero(np.abs(qd) > self._qd_max)
        if fast.size:
            j = int(fast[0])
            events.append(SafetyEvent("over_speed", t, f"joint {j} at {qd[j]:.2f} rad/s exceeds its speed limit"))
        kinds = {e.kind for e in events if e.kind != "object_collision"}
        fresh = [e for e in events if e.kind == "object_collision" or e.kind not in self._active]
        self._active = kinds
        return fresh

    def is_estop(self, event: SafetyEvent) -> bool:
        """Whether ``event`` latches an emergency stop."""
        return event.kind in ESTOP_KINDS or (event.kind == "object_collision" and self.cfg.estop_on_object_collision)

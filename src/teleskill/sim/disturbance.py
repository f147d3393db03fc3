"""Dynamic scenes: a scripted "hand" moves the target container or the object along a straight path.

The motion is continuous (updated every physics substep, smooth speed profile with cosine ramps) and
never teleports. A container (cup, basket) is a mocap body and is moved directly; a free object
(bottle, fruit) is welded to the mocap hand for the duration of the motion.
"""

from __future__ import annotations

import mujoco
import numpy as np

from teleskill.sim.config import DisturbanceConfig

#: time of each cosine speed ramp at the start and end of the motion [s].
RAMP_S = 0.5
#: where the hand waits, out of every camera's view [m].
HAND_PARK = (2.5, 2.5, -0.7)


class Disturbance:
    """One episode's scripted motion.

    Args:
        model, data: the compiled scene.
        cfg: timing, distance, speed and which body moves.
        bodies: ``{"target": mocap container, "object": free body}`` of the current task.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, cfg: DisturbanceConfig, bodies: dict[str, str]) -> None:
        if cfg.target not in ("target", "object"):
            from teleskill.errors import ConfigError

            raise ConfigError(f"disturbance.target must be 'target' or 'object', not {cfg.target!r}")
        self.model, self.data, self.cfg = model, data, cfg
        self.body = bodies[cfg.target]
        self._bid = model.body(self.body).id
        self._hand = int(model.body_mocapid[model.body("hand").id])
        self._mocap = int(model.body_mocapid[self._bid])
        self._weld = model.equality(f"hand_{self.body}").id if self._mocap < 0 else -1
        self.active = False
        self.finished = False

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the start time, direction and distance for a new episode."""
        c = self.cfg
        self.t_start = float(rng.uniform(*c.start_time_s))
        self.distance = float(rng.uniform(*c.distance_m))
        # containers stand on the +y side of the workspace, objects on the -y side: move away from each other
        lo = 0.0 if self.cfg.target == "target" else np.pi
        ang = float(rng.uniform(lo, lo + np.pi))
        self.direction = np.array([np.cos(ang), np.sin(ang), 0.0])
        self.duration = self.distance / c.speed_m_s + RAMP_S
        self.active = False
        self.finished = False
        if self._weld >= 0:
            self.data.eq_active[self._weld] = 0
        self._park_hand()

    def _park_hand(self) -> None:
        self.data.mocap_pos[self._hand] = HAND_PARK

    def _progress(self, t: float) -> float:
        """Distance travelled along the path at time ``t`` [m]: speed ramps up and down with cosines."""
        v, tr, dur = self.cfg.speed_m_s, RAMP_S, self.duration
        tau = float(np.clip(t - self.t_start, 0.0, dur))

        def ramp_dist(x: float) -> float:  # distance covered during the first x seconds of the ramp-up
            return v * (x / 2 - tr / (2 * np.pi) * np.sin(np.pi * x / tr))

        if tau < tr:
            return ramp_dist(tau)
        if tau > dur - tr:
            return self.distance - ramp_dist(dur - tau)
        return ramp_dist(tr) + v * (tau - tr)

    def __call__(self, data: mujoco.MjData) -> None:
        """Substep hook: advance the motion to the time of the coming physics step."""
        if not self.cfg.enabled or self.finished:
            return
        t = float(data.time) + float(self.model.opt.timestep)
        if t < self.t_start:
            return
        if not self.active:
            self.active = True
            self._p0 = data.xpos[self._bid].copy()
            if self._weld >= 0:
                data.mocap_pos[self._hand] = self._p0
                data.mocap_quat[self._hand] = data.xquat[self._bid]
                self.model.eq_data[self._weld, 3:6] = 0.0
                self.model.eq_data[self._weld, 6:10] = (1.0, 0.0, 0.0, 0.0)
                data.eq_active[self._weld] = 1
        p = self._p0 + self._progress(t) * self.direction
        if self._weld >= 0:
            data.mocap_pos[self._hand] = p
        else:
            data.mocap_pos[self._mocap] = p
            data.mocap_pos[self._hand] = p - self.direction * 0.07 + np.array([0.0, 0.0, 0.05])
        if t >= self.t_start + self.duration:
            self.finished = True
            if self._weld >= 0:
                data.eq_active[self._weld] = 0
            self._park_hand()

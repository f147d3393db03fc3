"""Pick-and-place: pick the target toy fruit and drop it into the basket (downward configuration).

Both fruits (apple and orange) are on the table; one is the episode's target (``pick_place.target``:
the apple by default, the orange, or drawn per episode). Success: the
target fruit is inside the basket and the gripper is open. Flags (latched, the episode's history):
``fruit_lifted``, ``fruit_dropped`` (lifted, then lost by the gripper outside the basket while falling),
``fruit_off_table``.

A drop is not the end of the task: a fruit lying on the table within the downward mode's reach can be
picked up again (a supervisor's correction does exactly that). So :attr:`TaskStatus.failure` is
``fruit_off_table`` once the fruit left the table, and ``fruit_dropped`` only while a dropped fruit lies
out of reach (outside the downward workspace box in x/y); the ``fruit_dropped`` flag itself stays set.
"""

from __future__ import annotations

import numpy as np

from teleskill.constraints.limits import MODE_LIMITS
from teleskill.errors import ConfigError
from teleskill.sim.scene import APPLE_RADIUS, BASKET_HALF, BASKET_HEIGHT, ORANGE_SIZE, ObjectSet
from teleskill.sim.tasks.base import Task, TaskStatus

FRUITS: tuple[str, str] = ("apple", "orange")
#: resting height of each fruit's centre above the table [m].
FRUIT_HEIGHT = {"apple": APPLE_RADIUS, "orange": ORANGE_SIZE[2]}


class PickPlaceTask(Task):
    """Put the target fruit into the basket (downward configuration)."""

    name = "pick_place"
    mode = "downward"
    objects = ObjectSet(pick_place=True)
    failure_flags = ("fruit_dropped", "fruit_off_table")

    def randomise(self, rng: np.random.Generator) -> None:
        p = self.cfg.pick_place
        draw = FRUITS[int(rng.integers(len(FRUITS)))]  # always drawn: the rest of the episode's randomness stays put
        if p.target not in (*FRUITS, "random"):
            raise ValueError(f"pick_place.target {p.target!r} is unknown; use apple, orange or random")
        self.target = draw if p.target == "random" else p.target
        fixed = len(p.distractor_xy) == 2  # the other fruit waits at a fixed spot
        spots: list[np.ndarray] = []
        for _ in range(1000):
            xy = np.array([rng.uniform(*p.fruit_x), rng.uniform(*p.fruit_y)])
            if all(np.linalg.norm(xy - s) >= p.min_separation_m for s in spots):
                spots.append(xy)
                if len(spots) == (1 if fixed else len(FRUITS)):
                    break
        else:
            raise ConfigError(
                f"cannot place {len(FRUITS)} fruits {p.min_separation_m} m apart in x {p.fruit_x}, y {p.fruit_y}: "
                "widen pick_place.fruit_x / fruit_y or lower pick_place.min_separation_m"
            )
        if fixed:
            ti = FRUITS.index(self.target)
            spots = [spots[0], np.asarray(p.distractor_xy, dtype=float)]
            spots = spots if ti == 0 else spots[::-1]
        for name, xy in zip(FRUITS, spots, strict=True):
            yaw = rng.uniform(-np.pi, np.pi)
            self.set_free_pose(name, np.array([*xy, FRUIT_HEIGHT[name] + 0.001]), (np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)))
        self.set_mocap_pos("basket", np.array([rng.uniform(*p.basket_x), rng.uniform(*p.basket_y), 0.0]))
        self.flags = {f: False for f in ("fruit_lifted", *self.failure_flags)}

    def _in_basket(self) -> bool:
        f = self.data.xpos[self.model.body(self.target).id]
        b = self.data.mocap_pos[self.model.body_mocapid[self.model.body("basket").id]]
        rel = f - b
        return bool(np.all(np.abs(rel[:2]) < BASKET_HALF) and 0.0 < rel[2] < BASKET_HEIGHT + 0.02)

    def _reachable(self) -> bool:
        """The target fruit lies where the downward configuration's TCP can reach it (x/y box)."""
        (x0, x1), (y0, y1), _ = MODE_LIMITS[self.mode].box()
        x, y = self.data.xpos[self.model.body(self.target).id][:2]
        return bool(x0 <= x <= x1 and y0 <= y <= y1)

    def _failure(self) -> str | None:
        if self.flags["fruit_off_table"]:
            return "fruit_off_table"
        if self.flags["fruit_dropped"] and not self._reachable():
            return "fruit_dropped"
        return None

    def observe(self) -> None:
        z = float(self.data.xpos[self.model.body(self.target).id][2])
        if z > FRUIT_HEIGHT[self.target] + 0.03:
            self.flags["fruit_lifted"] = True
        if (
            self.flags["fruit_lifted"]
            and not self.held(self.target)
            and not self._in_basket()
            and self.body_velocity(self.target)[2] < -0.3
        ):
            self.flags["fruit_dropped"] = True
        if z < -0.05:
            self.flags["fruit_off_table"] = True

    def evaluate(self) -> TaskStatus:
        inside = self._in_basket()
        success = inside and self.robot.gripper_opening() > 0.5 and not self.held(self.target)
        return TaskStatus(
            success=success,
            failure=None if success else self._failure(),
            flags=dict(self.flags),
            object_in_target=inside,
        )

    def object_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        poses = {name: self.body_pose(name) for name in FRUITS}
        poses["fruit"] = poses[self.target]
        poses["basket"] = self.body_pose("basket")
        return poses

    def task_info(self) -> dict:
        return {
            "task": self.name,
            "mode": self.mode,
            "object": self.target,
            "target": "basket",
            "grasp_height": FRUIT_HEIGHT[self.target],
            "fruit_radius": APPLE_RADIUS if self.target == "apple" else ORANGE_SIZE[0],
            "basket_half_width": BASKET_HALF,
            "basket_height": BASKET_HEIGHT,
        }

    @property
    def disturbance_bodies(self) -> dict[str, str]:
        return {"target": "basket", "object": self.target}

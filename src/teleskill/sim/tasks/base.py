"""What every simulated task provides: object placement, progress flags, success evaluation.

A task is bound to one compiled scene (``bind``), places its objects at reset (``randomise``), updates
its latched flags once per control period (``observe``) and reports a :class:`TaskStatus`.
Poses are in the robot base frame (= world frame; z = 0 is the table top), quaternions xyzw.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import mujoco
import numpy as np

from teleskill.geometry.rotations import matrix_to_quat
from teleskill.sim.config import SimConfig
from teleskill.sim.gripper import FINGER_BODIES
from teleskill.sim.robot import SimRobot
from teleskill.sim.scene import ObjectSet


@dataclass
class TaskStatus:
    """Outcome of the episode so far.

    Attributes:
        success: the task goal holds now.
        failure: name of the first failure flag raised (None when there is none or on success).
        flags: every latched progress / failure flag by name.
        beads_in_cup: fraction of the beads inside the cup (pouring; 0 otherwise).
        beads_spilled: fraction of the beads on the table outside the cup (pouring; 0 otherwise).
        object_in_target: the manipulated object (bead fraction aside) is inside its target container.
        onsets: simulation time [s] at which each failure event (:attr:`Task.event_flags`) first latched.
    """

    success: bool
    failure: str | None
    flags: dict[str, bool] = field(default_factory=dict)
    beads_in_cup: float = 0.0
    beads_spilled: float = 0.0
    object_in_target: bool = False
    onsets: dict[str, float] = field(default_factory=dict)


class Task(abc.ABC):
    """One manipulation task in the workcell.

    Attributes:
        name: registry name.
        mode: configuration mode the task is demonstrated in (``forward`` / ``downward``).
        objects: the objects its scene needs.
    """

    name: str = ""
    mode: str = "forward"
    objects: ObjectSet = ObjectSet()
    #: failure flags in priority order (the first one set is ``TaskStatus.failure``).
    failure_flags: tuple[str, ...] = ()
    #: pad opening (0 closed .. 1 open) below which a closed gripper that holds nothing missed its grasp.
    missed_grasp_opening: float = 0.04

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        self.flags: dict[str, bool] = {}
        self.onsets: dict[str, float] = {}

    @property
    def event_flags(self) -> tuple[str, ...]:
        """The failure events whose onset is timed: ``grasp_missed`` (the gripper closed on nothing; not an
        episode end, a retry may follow) and the failure flags."""
        return ("grasp_missed", *self.failure_flags)

    def reset_onsets(self) -> None:
        """Forget the onset times (every episode start)."""
        self.onsets = {}

    def track_onsets(self) -> None:
        """Latch ``grasp_missed`` and note the simulation time at which each event flag first held
        (a tick hook, after :meth:`observe`)."""
        obj = self.disturbance_bodies["object"]
        if self.robot.gripper_opening() < self.missed_grasp_opening and not self.held(obj):
            self.flags["grasp_missed"] = True
        for name in self.event_flags:
            if self.flags.get(name) and name not in self.onsets:
                self.onsets[name] = float(self.data.time)

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData, robot: SimRobot) -> None:
        """Attach to the compiled scene that holds this task's objects."""
        self.model, self.data, self.robot = model, data, robot
        self._finger_ids = np.array([model.body(b).id for b in FINGER_BODIES])

    # -- helpers --------------------------------------------------------------------------------------
    def body_pose(self, body: str) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] (3,) and quaternion xyzw (4,) of ``body`` in the base frame."""
        b = self.model.body(body).id
        return self.data.xpos[b].copy(), matrix_to_quat(self.data.xmat[b].reshape(3, 3))

    def set_free_pose(self, body: str, pos: np.ndarray, quat_wxyz: np.ndarray = (1.0, 0.0, 0.0, 0.0)) -> None:
        """Place a free-joint body at rest at ``pos`` [m] with orientation ``quat_wxyz`` (MuJoCo order)."""
        b = self.model.body(body).id
        j = self.model.body_jntadr[b]
        adr, dadr = self.model.jnt_qposadr[j], self.model.jnt_dofadr[j]
        self.data.qpos[adr : adr + 3] = pos
        self.data.qpos[adr + 3 : adr + 7] = quat_wxyz
        self.data.qvel[dadr : dadr + 6] = 0.0

    def set_mocap_pos(self, body: str, pos: np.ndarray) -> None:
        """Place a mocap body (cup, basket) at ``pos`` [m]."""
        self.data.mocap_pos[self.model.body_mocapid[self.model.body(body).id]] = pos

    def held(self, body: str) -> bool:
        """Whether both fingers touch ``body`` now (a grasp)."""
        d = self.data
        n = d.ncon
        if n == 0:
            return False
        bid = self.model.body(body).id
        b1 = self.model.geom_bodyid[np.asarray(d.contact.geom1[:n])]
        b2 = self.model.geom_bodyid[np.asarray(d.contact.geom2[:n])]
        touching = np.concatenate([b2[b1 == bid], b1[b2 == bid]])
        return bool(np.all(np.isin(self._finger_ids, touching)))

    def body_velocity(self, body: str) -> np.ndarray:
        """Linear velocity [m/s] (3,) of a free-joint body in the base frame."""
        j = self.model.body_jntadr[self.model.body(body).id]
        dadr = self.model.jnt_dofadr[j]
        return self.data.qvel[dadr : dadr + 3].copy()

    def status_failure(self) -> str | None:
        for f in self.failure_flags:
            if self.flags.get(f):
                return f
        return None

    # -- the task -----------------------------------------------------------------------------------
    @abc.abstractmethod
    def randomise(self, rng: np.random.Generator) -> None:
        """Place the objects for a new episode (seeded) and reset the flags; the arm is already placed."""

    def settle(self) -> None:  # noqa: B027 - optional hook
        """Physics run after placement so objects come to rest (default: nothing)."""

    @abc.abstractmethod
    def observe(self) -> None:
        """Update the latched flags from the current state (called once per control period)."""

    @abc.abstractmethod
    def evaluate(self) -> TaskStatus:
        """The episode's outcome so far."""

    @abc.abstractmethod
    def object_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Privileged object poses: name -> (position [m] (3,), quaternion xyzw (4,)), base frame."""

    @abc.abstractmethod
    def task_info(self) -> dict:
        """Static facts a scripted operator needs (object/target names, grasp heights [m], sizes [m])."""

    @property
    @abc.abstractmethod
    def disturbance_bodies(self) -> dict[str, str]:
        """``{"target": container body (mocap), "object": manipulated free body}``."""

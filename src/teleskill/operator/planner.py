"""Task phases and waypoints of the simulated operator, computed from privileged simulator state.

A plan is an ordered list of phases; each phase turns the current :class:`Observation` (robot state
and object poses, base frame) into a :class:`Target`: the TCP pose to reach, the gripper state and
configuration mode to be in, a tolerance and a dwell time. :class:`TaskPlanner` advances to the next
phase once the target is reached and its dwell time has passed. Waypoints are recomputed from the
latest (delayed) object poses every tick, so moving objects are followed.

With ``PlannerConfig.recover`` on (the supervisor's corrector), the plan also goes *back* when the
state says a passed phase no longer holds (:meth:`TaskPlanner.recover`): the object slipped out of or
was never in the gripper after the grasp (re-approach it where it lies now, open, grasp again), or it
moved away from under a hand that is already low (rise and approach again).

Tool orientation conventions (base frame, the constraint module's base rpy):

* forward: tool z along base +x (the gripper points away from the robot), tool y up;
  pouring rolls the tool about its z axis (the constraint's alpha, up to 135 deg);
* downward: tool z along base -z (the gripper points at the table).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from teleskill.config import Config, num
from teleskill.operator.human_factors import Mistake

#: nominal tool orientations (xyzw) of the two configuration modes.
NOMINAL_QUAT: dict[str, np.ndarray] = {
    "forward": Rotation.from_euler("ZYX", [90.0, 0.0, 90.0], degrees=True).as_quat(),
    "downward": Rotation.from_euler("ZYX", [90.0, 0.0, 180.0], degrees=True).as_quat(),
}


@dataclass
class Observation:
    """What the operator perceives this tick (base frame, metres, xyzw).

    Attributes:
        time: loop time [s].
        tcp_pos: TCP position (3,).
        tcp_quat: TCP orientation (4,).
        gripper: opening 0 = closed .. 1 = open.
        mode: configuration mode of the robot.
        objects: object name -> (position (3,), quaternion xyzw (4,)).
    """

    time: float
    tcp_pos: np.ndarray
    tcp_quat: np.ndarray
    gripper: float
    mode: str
    objects: dict[str, tuple[np.ndarray, np.ndarray]]


@dataclass
class Target:
    """One waypoint.

    Attributes:
        pos: TCP position to reach (3,) [m].
        quat: TCP orientation to reach (4,) xyzw.
        grip_closed: gripper state to be in.
        mode: configuration mode to be in.
        tol_m: position tolerance [m].
        tol_rad: orientation tolerance [rad].
        dwell_s: time to stay once reached [s] (e.g. while the gripper closes).
        end: the plan is finished: press the menu button (save and reset).
        max_speed: cap on the hand speed in this phase [m/s], or None for the operator's own.
    """

    pos: np.ndarray
    quat: np.ndarray
    grip_closed: bool
    mode: str
    tol_m: float = 0.01
    tol_rad: float = 0.08
    dwell_s: float = 0.0
    end: bool = False
    max_speed: float | None = None


@dataclass
class PouringGeometry(Config):
    """Where to hold and tilt the bottle, relative to object origins (base frame) [m, rad].

    Attributes:
        grasp_height_m: TCP height above the bottle's origin at the grasp.
        approach_back_m: stand-off behind the bottle (along -x) before the grasp.
        approach_up_m: the stand-off is this much above the grasp height (the final approach descends
            slightly, so the palm never sweeps along the bottle wall).
        approach_tol_m: position tolerance of the stand-off [m] (the final approach starts from a
            well-aligned hand).
        final_speed_mps: hand speed cap of the final approach to the grasp.
        lift_m: lift height above the grasp height.
        mouth_above_tcp_m: distance from the TCP to the bottle mouth along the bottle axis.
        mouth_above_cup_m: height of the tilted mouth above the cup origin.
        pour_angle_rad: roll about the tool axis while pouring.
        pour_hold_s: time to hold the tilted bottle while the beads fall.
        pour_speed_mps: hand speed cap while the bottle is full and moving.
    """

    grasp_height_m: float = num(0.07, ge=0.0, le=0.5)
    approach_back_m: float = num(0.10, ge=0.0, le=0.5)
    approach_up_m: float = num(0.02, ge=-0.2, le=0.5)
    approach_tol_m: float = num(0.008, gt=0.0, le=0.2)
    final_speed_mps: float = num(0.06, gt=0.0, le=2.0)
    lift_m: float = num(0.10, ge=0.0, le=0.5)
    mouth_above_tcp_m: float = num(0.085, ge=0.0, le=0.5)
    mouth_above_cup_m: float = num(0.145, ge=0.0, le=0.5)
    pour_angle_rad: float = num(math.radians(125.0), ge=0.0, le=3.15)
    pour_hold_s: float = num(1.5, ge=0.0, le=60.0)
    pour_speed_mps: float = num(0.12, gt=0.0, le=2.0)


@dataclass
class PickPlaceGeometry(Config):
    """Heights of the pick-and-place motion (TCP z in the base frame) [m].

    Attributes:
        hover_z: height above the fruit before descending.
        grasp_dz: TCP height above the fruit's origin at the grasp.
        carry_z: height while carrying.
        release_dz: TCP height above the basket origin at release.
    """

    hover_z: float = num(0.12, ge=-0.5, le=1.0)
    grasp_dz: float = num(0.0, ge=-0.2, le=0.5)
    carry_z: float = num(0.13, ge=-0.5, le=1.0)
    release_dz: float = num(0.10, ge=-0.2, le=0.5)


@dataclass
class PlannerConfig(Config):
    """Geometry of both tasks and the names of the objects in the simulator.

    Attributes:
        pouring: pouring geometry.
        pick_place: pick-and-place geometry.
        bottle, cup, basket: object names; fruits are the objects whose name starts with ``fruit_prefix``.
        grasp_dwell_s: time for the gripper to close/open once in place [s].
        box_margin_m: waypoints stay this far inside the mode's workspace box [m].
        recover: go back to an earlier phase when the state contradicts a passed one
            (:meth:`TaskPlanner.recover`; the supervisor's corrector has it on, the demonstrator off).
        hold_tol_m: the object's grasp point within this of the TCP, gripper closed on something,
            counts as held [m].
        empty_grip: a closed gripper opening below this (0..1) has closed on nothing.
        retarget_m: a lowered hand more than this (horizontally) from its grasp point goes up and
            approaches again [m].
        recover_after_s: a contradiction must last this long before the plan goes back [s] (the
            delayed view of a fast lift must not look like a drop).
        reach_tol_m: how far outside the mode's box (x/y) an object still counts as reachable [m].
    """

    pouring: PouringGeometry = field(default_factory=PouringGeometry)
    pick_place: PickPlaceGeometry = field(default_factory=PickPlaceGeometry)
    bottle: str = "bottle"
    cup: str = "cup"
    basket: str = "basket"
    fruit_prefix: str = "fruit"
    grasp_dwell_s: float = num(0.5, ge=0.0, le=60.0)
    box_margin_m: float = num(0.004, ge=0.0, le=0.2)
    recover: bool = False
    hold_tol_m: float = num(0.04, gt=0.0, le=0.5)
    empty_grip: float = num(0.04, ge=0.0, le=1.0)
    retarget_m: float = num(0.03, gt=0.0, le=0.5)
    recover_after_s: float = num(0.3, ge=0.0, le=60.0)
    reach_tol_m: float = num(0.015, ge=0.0, le=0.5)


def roll_about_base_x(quat: np.ndarray, angle: float) -> np.ndarray:
    """``quat`` rotated by ``angle`` [rad] about the base x axis (xyzw)."""
    return (Rotation.from_rotvec([angle, 0.0, 0.0]) * Rotation.from_quat(quat)).as_quat()


def recognise_task(objects: dict) -> str:
    """``pouring`` when a bottle is in the scene, else ``pick_place`` (multi-skill episodes)."""
    return "pouring" if any(name.startswith("bottle") for name in objects) else "pick_place"


class TaskPlanner:
    """Phase logic of one task.

    Args:
        task: ``pouring``, ``pick_place`` or ``multi_skill`` (recognised from the first observation).
        config: :class:`PlannerConfig`.
        mistake: this episode's :class:`Mistake` (applied to the grasp waypoint), or None.
    """

    def __init__(self, task: str, config: PlannerConfig | None = None, mistake: Mistake | None = None):
        self.requested_task = task
        self.config = config or PlannerConfig()
        self.mistake = mistake
        #: offset of the stand-off waypoint (pouring's approach, pick-and-place's hover) [m, base frame];
        #: set per episode by the operator (``HumanFactors.standoff_jitter_m``); the grasp stays exact.
        self.standoff_offset = np.zeros(3)
        self.reset()

    def reset(self, mistake: Mistake | None = None) -> None:
        self.mistake = mistake if mistake is not None else self.mistake
        self.task: str | None = None if self.requested_task == "multi_skill" else self.requested_task
        self.index = 0
        self._reached_at: float | None = None
        self._phase_start = 0.0
        self._fruit: str | None = None
        self._anchor: np.ndarray | None = None  # TCP position when the grasp closed
        self._doubt_since: float | None = None  # since when the state contradicts the phase (recover)
        #: (time [s], reason) of each step back made by :meth:`recover`.
        self.recoveries: list[tuple[float, str]] = []
        self._putdown: np.ndarray | None = None  # where a poorly grasped object is set down (regrasp)

    @property
    def phases(self) -> tuple[str, ...]:
        if self.task == "pouring":
            return ("mode", "approach", "pregrasp", "grasp", "lift", "carry", "tilt", "pour", "upright", "end")
        return ("mode", "hover", "descend", "grasp", "lift", "carry", "lower", "release", "retreat", "end")

    @property
    def phase(self) -> str:
        return self.phases[min(self.index, len(self.phases) - 1)]

    def phase_elapsed(self, now: float) -> float:
        return now - self._phase_start

    # -- pouring ---------------------------------------------------------------------------------
    def _pouring(self, phase: str, obs: Observation) -> Target:
        c, g = self.config, self.config.pouring
        bottle = obs.objects[c.bottle][0]
        cup = obs.objects[c.cup][0]
        q0 = NOMINAL_QUAT["forward"]
        grasp = bottle + np.array([0.0, 0.0, g.grasp_height_m])
        if self.mistake is not None and self.mistake.kind == "poor_approach":
            grasp = grasp + self.mistake.offset
        side = 1.0 if cup[1] >= grasp[1] else -1.0  # pour toward the cup: mouth moves to +y when side > 0
        # mouth offset after a roll of angle a: (0, side*L sin a, L cos a)
        a = g.pour_angle_rad
        over_cup = cup + np.array([0.0, -side * g.mouth_above_tcp_m * math.sin(a), 0.0])
        over_cup[2] = cup[2] + g.mouth_above_cup_m - g.mouth_above_tcp_m * math.cos(a)
        carry = over_cup.copy()
        if self.mistake is not None and self.mistake.kind == "overshoot":
            carry = carry + self.mistake.offset
        tilted = roll_about_base_x(q0, -side * a)
        dw = c.grasp_dwell_s
        if phase == "mode":
            return Target(obs.tcp_pos.copy(), q0, False, "forward", tol_m=1.0, tol_rad=math.pi)
        if phase == "approach":
            standoff = grasp + np.array([-g.approach_back_m, 0, g.approach_up_m]) + self.standoff_offset
            return Target(standoff, q0, False, "forward", tol_m=g.approach_tol_m)
        if phase == "pregrasp":
            if self._putdown is not None:  # regrasp: open where the bottle stands, then approach again
                return Target(self._putdown, q0, False, "forward", tol_m=0.02, dwell_s=dw)
            return Target(grasp, q0, False, "forward", tol_m=0.006, max_speed=g.final_speed_mps)
        if phase == "grasp":
            return Target(grasp, q0, True, "forward", tol_m=0.02, dwell_s=dw)
        if phase == "lift":  # straight up from where the grasp closed (the bottle now moves with the hand)
            anchor = self._anchor if self._anchor is not None else grasp
            return Target(anchor + np.array([0, 0, g.lift_m]), q0, True, "forward", tol_m=0.02,
                          max_speed=g.pour_speed_mps)
        if phase == "carry":
            return Target(carry, q0, True, "forward", tol_m=0.01, max_speed=g.pour_speed_mps)
        if phase == "tilt":
            return Target(over_cup, tilted, True, "forward", tol_m=0.02, tol_rad=0.1)
        if phase == "pour":
            return Target(over_cup, tilted, True, "forward", tol_m=0.03, tol_rad=0.2, dwell_s=g.pour_hold_s)
        if phase == "upright":
            return Target(over_cup, q0, True, "forward", tol_m=0.03, tol_rad=0.25)
        return Target(obs.tcp_pos.copy(), q0, True, "forward", tol_m=1.0, tol_rad=math.pi, end=True)

    # -- pick and place ----------------------------------------------------------------------------
    def _pick_fruit(self, obs: Observation) -> str:
        c = self.config
        if self._fruit is None or self._fruit not in obs.objects:
            basket = obs.objects[c.basket][0]
            fruits = sorted(n for n in obs.objects if n.startswith(c.fruit_prefix))
            if not fruits:
                raise KeyError(f"no object named {c.fruit_prefix}* in the scene: {sorted(obs.objects)}")
            # the fruit farthest from the basket (not already inside it)
            self._fruit = max(fruits, key=lambda n: float(np.linalg.norm(obs.objects[n][0][:2] - basket[:2])))
        return self._fruit

    def _pick_place(self, phase: str, obs: Observation) -> Target:
        c, g = self.config, self.config.pick_place
        q0 = NOMINAL_QUAT["downward"]
        fruit = obs.objects[self._pick_fruit(obs)][0]
        basket = obs.objects[c.basket][0]
        grasp = fruit + np.array([0.0, 0.0, g.grasp_dz])
        if self.mistake is not None and self.mistake.kind == "poor_approach":
            grasp = grasp + self.mistake.offset
        hover = np.array([grasp[0], grasp[1], g.hover_z]) + self.standoff_offset
        release = basket + np.array([0.0, 0.0, g.release_dz])
        if self.mistake is not None and self.mistake.kind == "overshoot":
            grasp = grasp + self.mistake.offset
        dw = self.config.grasp_dwell_s
        if phase == "mode":
            return Target(obs.tcp_pos.copy(), obs.tcp_quat.copy(), False, "downward", tol_m=1.0, tol_rad=math.pi)
        if phase == "hover":
            return Target(hover, q0, False, "downward", tol_m=0.012)
        if phase == "descend":
            if self._putdown is not None:  # regrasp: open where the fruit is, then hover and descend again
                return Target(self._putdown, q0, False, "downward", tol_m=0.02, dwell_s=dw)
            return Target(grasp, q0, False, "downward", tol_m=0.006)
        if phase == "grasp":
            return Target(grasp, q0, True, "downward", tol_m=0.02, dwell_s=dw)
        if phase == "lift":
            anchor = self._anchor if self._anchor is not None else grasp
            return Target(np.array([anchor[0], anchor[1], g.carry_z]), q0, True, "downward", tol_m=0.015)
        if phase == "carry":
            return Target(np.array([release[0], release[1], g.carry_z]), q0, True, "downward", tol_m=0.012)
        if phase == "lower":
            return Target(release, q0, True, "downward", tol_m=0.01)
        if phase == "release":
            return Target(release, q0, False, "downward", tol_m=0.03, dwell_s=dw)
        if phase == "retreat":
            return Target(np.array([release[0], release[1], g.carry_z]), q0, False, "downward", tol_m=0.02)
        return Target(obs.tcp_pos.copy(), q0, False, "downward", tol_m=1.0, tol_rad=math.pi, end=True)

    def grasp_point(self, obs: Observation) -> np.ndarray:
        """Where the TCP holds the task object now (3,) [m]: on the bottle axis at the grasp height, or
        the fruit's centre."""
        if self.task == "pouring":
            pos, quat = obs.objects[self.config.bottle]
            axis = Rotation.from_quat(quat).apply([0.0, 0.0, 1.0])
            return pos + self.config.pouring.grasp_height_m * axis
        return obs.objects[self._pick_fruit(obs)][0] + np.array([0.0, 0.0, self.config.pick_place.grasp_dz])

    def holding(self, obs: Observation) -> bool:
        """The gripper is closed on the task object (its grasp point within ``hold_tol_m`` of the TCP)."""
        c = self.config
        return c.empty_grip < obs.gripper < 0.95 and float(
            np.linalg.norm(self.grasp_point(obs) - obs.tcp_pos)) < c.hold_tol_m

    def reachable(self, obs: Observation) -> bool:
        """The object's grasp point lies inside the task mode's workspace box in x/y (``reach_tol_m`` slack)."""
        from teleskill.constraints.limits import MODE_LIMITS

        (x0, x1), (y0, y1), _ = MODE_LIMITS["forward" if self.task == "pouring" else "downward"].box()
        x, y = self.grasp_point(obs)[:2]
        tol = self.config.reach_tol_m
        return bool(x0 - tol <= x <= x1 + tol and y0 - tol <= y <= y1 + tol)

    def recover(self, obs: Observation) -> str | None:
        """Go back to the approach when a passed phase no longer holds; returns why, or None.

        * after the grasp (lift .. the last phase that carries the object): the object is not in the
          closed gripper (missed, slipped, dropped) -> approach it again where it lies now;
        * while the gripper closes: it closed on nothing -> approach again;
        * on the final approach / descent: the object moved more than ``retarget_m`` away from under
          the hand -> back to the approach waypoint (rise first instead of sweeping along the table);
        * the object, not held, lies out of the mode's reach (:meth:`reachable`) -> the ``end`` phase:
          the operator ends the episode instead of retrying forever.
        """
        if self.task is None:
            self.task = recognise_task(obs.objects)
        phase = self.phase
        carry = ("lift", "carry", "tilt", "pour", "upright") if self.task == "pouring" else ("lift", "carry", "lower")
        start = "approach" if self.task == "pouring" else "hover"
        final = "pregrasp" if self.task == "pouring" else "descend"
        reason = None
        holding = self.holding(obs)
        if phase != "end" and not holding and not self.reachable(obs):
            reason = "unreachable"  # e.g. knocked out of the mode's box: nothing left to retry, end the episode
        elif phase in carry and not holding:
            reason = "object_lost"
        elif phase == "grasp" and obs.gripper <= self.config.empty_grip:
            reason = "grasp_missed"
        elif phase == final and self._putdown is None:
            err = self.grasp_point(obs) - obs.tcp_pos
            if float(np.linalg.norm(err[1:] if self.task == "pouring" else err[:2])) > self.config.retarget_m:
                reason = "object_moved"  # pouring: sideways or vertical; pick-and-place: horizontal
        if reason is None:
            self._doubt_since = None
            return None
        if self._doubt_since is None:
            self._doubt_since = obs.time
        if obs.time - self._doubt_since < self.config.recover_after_s:
            return None
        self._doubt_since = None
        self.index = self.phases.index("end" if reason == "unreachable" else start)
        self._reached_at = None
        self._phase_start = obs.time
        self._anchor = None
        self.recoveries.append((obs.time, reason))
        return reason

    def regrasp(self, obs: Observation) -> None:
        """The object is held badly (off-centre, low above the table): open the gripper where it is, then
        approach it again from the approach waypoint and grasp it properly."""
        if self.task is None:
            self.task = recognise_task(obs.objects)
        self.index = self.phases.index("pregrasp" if self.task == "pouring" else "descend")
        self._putdown = obs.tcp_pos.copy()
        self._reached_at = None
        self._doubt_since = None
        self._phase_start = obs.time
        self.recoveries.append((obs.time, "regrasp"))

    def held_object(self) -> str:
        """Name of the object this plan grasps (the bottle, or the chosen fruit)."""
        return self.config.bottle if self.task == "pouring" else (self._fruit or "")

    def resume(self, obs: Observation, holding: bool) -> None:
        """Jump to the phase that fits the current state (used by a supervisor taking over).

        Args:
            obs: the current observation.
            holding: the task object is in the closed gripper.
        """
        if self.task is None:
            self.task = recognise_task(obs.objects)
        if self.task == "pick_place":
            self._fruit = None
            self._pick_fruit(obs)
        if not holding:
            name = "approach" if self.task == "pouring" else "hover"
        elif self.task == "pouring":
            name = "carry"
        else:
            name = "lift"
        self.index = self.phases.index(name) if obs.mode == self.target(obs).mode else 0
        self._anchor = obs.tcp_pos.copy()
        self._reached_at = None
        self._doubt_since = None
        self._putdown = None
        self._phase_start = obs.time

    # -- progression -------------------------------------------------------------------------------
    def target(self, obs: Observation) -> Target:
        """The current phase's target (no progression), inside the mode's workspace box.

        Waypoints are clipped to the Table I box inset by ``box_margin_m``: the operator aims where
        the constrained arm can actually go (e.g. a grasp just above the downward mode's floor).
        """
        from teleskill.constraints.limits import MODE_LIMITS

        if self.task is None:
            self.task = recognise_task(obs.objects)
        tgt = self._pouring(self.phase, obs) if self.task == "pouring" else self._pick_place(self.phase, obs)
        m = self.config.box_margin_m
        lo, hi = np.array(MODE_LIMITS[tgt.mode].box()).T
        tgt.pos = np.clip(tgt.pos, lo + m, hi - m)
        return tgt

    def update(self, obs: Observation, grip_closed: bool) -> Target:
        """Advance past the current phase when it is reached, and return the target to pursue now.

        A phase is reached when the robot is in the target's mode, the operator's gripper state
        (``grip_closed``, what the operator last commanded) matches, the TCP is within tolerance and
        the dwell time has passed. At most one phase is passed per call.
        """
        if self.config.recover:
            self.recover(obs)
        tgt = self.target(obs)
        if tgt.end:
            return tgt
        pos_err = float(np.linalg.norm(tgt.pos - obs.tcp_pos))
        rot_err = (Rotation.from_quat(tgt.quat) * Rotation.from_quat(obs.tcp_quat).inv()).magnitude()
        reached = (obs.mode == tgt.mode and grip_closed == tgt.grip_closed
                   and pos_err <= tgt.tol_m and rot_err <= tgt.tol_rad)
        if not reached:
            self._reached_at = None
            return tgt
        if self._reached_at is None:
            self._reached_at = obs.time
        if obs.time - self._reached_at < tgt.dwell_s:
            return tgt
        if self.phase == "grasp":
            self._anchor = obs.tcp_pos.copy()
        if self._putdown is not None:  # set down and opened: approach again
            self._putdown = None
            self.index = self.phases.index("approach" if self.task == "pouring" else "hover") - 1
        self.index += 1
        self._reached_at = None
        self._phase_start = obs.time
        return self.target(obs)

"""A simulated human supervisor for shared autonomy: watch, predict trouble, take over, hand back.

While the robot acts on its own, :meth:`Supervisor.update` looks at the privileged simulator state and
predicts a failure or safety event within ``lookahead_s`` (linear extrapolation of TCP and joint
motion, bottle tilt away from the cup, a held bottle carried into the cup's wall, a grasp closing on
nothing, a dropped or knocked object, no progress) and, before the fingers close or the lift starts, an
open hand approaching beside the object (or, pouring, past the bottle's axis) and a grasp closed
off-centre while still low: these end in a knocked, missed or dropped object when nobody steps in.
After its reaction delay it takes over (an off-centre grasp: set down, open, grasp again): :attr:`Supervisor.device` (a
:class:`ScriptedOperator` resumed from the current state, mistakes off) then holds the trigger and
drives the task with the demonstrator's phase logic, re-planned from the objects as they are at the
take-over and going back to retry whenever the state contradicts the plan (a missed grasp, an object
that moved or dropped; ``PlannerConfig.recover``). It hands back (trigger released) only when the
task is back on track: the object is held in the closed gripper and the correction has reached
``handback_phase`` (the carry, after a successful lift) with no hazard in sight. A take-over later in
the task (while carrying, pouring or placing) is finished under the supervisor's control: handing the
last move back to the policy that just went wrong makes no sense. Every take-over, hand-back and
answered help request is an :class:`SupervisorEvent`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from teleskill.config import Config, num
from teleskill.geometry.rotations import quat_angle, quat_to_matrix
from teleskill.operator.demonstrator import ScriptedOperator
from teleskill.operator.human_factors import HumanFactors
from teleskill.operator.planner import PlannerConfig, recognise_task


@dataclass
class SupervisorConfig(Config):
    """Thresholds of the supervisor's predictions.

    Attributes:
        lookahead_s: how far ahead TCP and joint motion are extrapolated [s].
        floor_margin_m: predicted TCP height below the mode's lower z limit by more than this is a hazard [m].
        joint_margin_rad: predicted joint position within this of a joint limit is a hazard [rad].
        tilt_hazard_rad: a bottle tilted more than this while its mouth is not over the cup is a hazard [rad].
        cup_radius_m: horizontal distance from the cup centre that counts as "over the cup" [m].
        mouth_offset_m: bottle origin to mouth distance along the bottle axis [m].
        cup_rim_m: height of the cup's rim above its origin, plus a margin [m].
        cup_clear_radius_m: a held upright bottle whose bottom is predicted closer than this (horizontally)
            to the cup's axis and below its rim is about to hit the cup [m] (cup + bottle radius + margin).
        hold_radius_m: object origin within this of the TCP (gripper closed) counts as held [m].
        empty_grip: gripper opening below this while closed means the grasp missed (0..1).
        knock_speed_mps: an object not held moving faster than this was knocked [m/s].
        no_progress_s: TCP moving less than ``no_progress_m`` and turning less than ``no_progress_rad`` for this
            long is a hazard [s] (a pour turns the hand in place: that is progress).
        no_progress_m: see ``no_progress_s`` [m].
        no_progress_rad: see ``no_progress_s`` [rad].
        approach_offset_m: an open hand approaching the object's grasp point more than this off it is a
            hazard [m] (see :meth:`Supervisor._approach_off_target`).
        approach_closing_offset_m: pick-and-place: the same along the fingers' closing axis [m]; closing fingers
            centre the fruit along it (a policy that descended 2.1 cm off along it corrected and grasped).
        approach_watch_m: pick-and-place: the descent is watched from this height above the grasp height
            down [m] (there the fingertips are a few cm above the fruit's top).
        approach_back_m: pouring: how far behind the bottle the final approach is watched [m].
        approach_speed_mps: the hand counts as approaching when it moves toward the object faster [m/s].
        approach_level_m: pouring: the final approach is watched within this of the grasp height [m].
        finger_reach_m: pouring: a hand further than this sideways passes the bottle (no hazard) [m].
        approach_lookahead_s: pouring: the final approach's TCP is extrapolated this far ahead [s].
        approach_past_m: pouring: an approach predicted to end more than this past the bottle's axis is a
            hazard [m] (the palm is ~8 mm behind the bottle's surface at a centred grasp).
        poor_grasp_m: a closed grasp this far off the object's grasp point, while still low, is a hazard [m].
        low_m: "low" for ``poor_grasp_m``: the TCP at most this far above the grasp height of an object
            standing on the table [m] (an object already lifted is never set down in mid-air).
        handback_phase: the phase in which the correction hands back, once it got there (from an
            earlier phase) with the object held and no hazard in sight.
        min_control_s: shortest correction [s].
    """

    lookahead_s: float = num(0.5, ge=0.0, le=3600.0)
    floor_margin_m: float = num(0.005, ge=0.0, le=10.0)
    joint_margin_rad: float = num(0.05, ge=0.0, le=10.0)
    tilt_hazard_rad: float = num(math.radians(30.0), ge=0.0, le=3.2)
    cup_radius_m: float = num(0.04, ge=0.0, le=10.0)
    mouth_offset_m: float = num(0.155, ge=0.0, le=10.0)
    cup_rim_m: float = num(0.095, ge=0.0, le=10.0)
    cup_clear_radius_m: float = num(0.10, ge=0.0, le=10.0)
    hold_radius_m: float = num(0.09, ge=0.0, le=10.0)
    empty_grip: float = num(0.04, ge=0.0, le=1.0)
    knock_speed_mps: float = num(0.15, ge=0.0, le=10.0)
    no_progress_s: float = num(4.0, ge=0.0, le=3600.0)
    no_progress_m: float = num(0.01, ge=0.0, le=10.0)
    no_progress_rad: float = num(0.1, ge=0.0, le=3.2)
    approach_offset_m: float = num(0.015, ge=-1.0, le=1.0)
    approach_closing_offset_m: float = num(0.03, ge=0.0, le=1.0)
    approach_watch_m: float = num(0.05, ge=0.0, le=10.0)
    approach_back_m: float = num(0.08, ge=0.0, le=10.0)
    approach_speed_mps: float = num(0.01, ge=0.0, le=10.0)
    approach_level_m: float = num(0.035, ge=0.0, le=10.0)
    finger_reach_m: float = num(0.08, ge=0.0, le=10.0)
    approach_lookahead_s: float = num(0.25, ge=0.0, le=3600.0)
    approach_past_m: float = num(0.005, ge=-1.0, le=1.0)
    poor_grasp_m: float = num(0.01, ge=0.0, le=10.0)
    low_m: float = num(0.03, ge=0.0, le=10.0)
    handback_phase: str = "carry"
    min_control_s: float = num(1.0, ge=0.0, le=3600.0)


@dataclass
class SupervisorDecision:
    """Whether the supervisor is in control this tick, and why."""

    takeover: bool
    reason: str | None = None


@dataclass
class SupervisorEvent:
    """A take-over, hand-back or help request: loop time [s], kind and reason."""

    time: float
    kind: str
    reason: str


@dataclass
class _Pending:
    due: float
    reason: str


class Supervisor:
    """Watches an autonomous robot in ``workcell`` and corrects it through a :class:`ScriptedOperator`.

    Args:
        workcell: a :class:`teleskill.sim.SimWorkcell`.
        factors: the supervisor's :class:`HumanFactors` (its reaction delay; mistakes are turned off).
        lookahead_s: prediction horizon [s] (overrides ``config.lookahead_s`` when given).
        task: ``pouring``, ``pick_place`` or ``multi_skill``.
        config: :class:`SupervisorConfig`.
        planner_config: the demonstrator's task geometry.
        seed: seeds the corrector's tremor.
    """

    #: the simulated expert never ends an episode with the menu button (the Supervisor protocol's field).
    episode_event: str | None = None

    def __init__(self, workcell: Any, factors: HumanFactors | None = None, lookahead_s: float | None = None,
                 task: str = "multi_skill", config: SupervisorConfig | None = None,
                 planner_config: PlannerConfig | None = None, seed: int = 0):
        self.workcell = workcell
        self.factors = dataclasses.replace(factors or HumanFactors(), mistake_rate=0.0)
        self.config = config or SupervisorConfig()
        if lookahead_s is not None:
            self.config = dataclasses.replace(self.config, lookahead_s=lookahead_s)
        self.task = task
        self.planner_config = planner_config or PlannerConfig()
        # the corrector re-plans from what it sees: it goes back and retries when a grasp misses or the object
        # moves or drops (PlannerConfig.recover)
        self.device = ScriptedOperator(workcell, task, self.factors, seed,
                                       planner_config=dataclasses.replace(self.planner_config, recover=True))
        self.reset(seed)

    def reset(self, seed: int) -> None:
        """Forget the previous episode (call after ``workcell.reset``)."""
        self.device.reset(seed)
        self.events: list[SupervisorEvent] = []
        self.in_control = False
        self._pending: _Pending | None = None
        self._since = 0.0
        self._phase_at_takeover = 0
        self._held: set[str] = set()
        self._prev_objects: dict[str, np.ndarray] = {}
        self._prev_t: float | None = None
        self._progress: tuple[float, np.ndarray, np.ndarray] | None = None  # (time, TCP position, TCP xyzw)
        self._last_tcp: np.ndarray | None = None
        self._last_gripper: float | None = None
        self._closed_seen: bool | None = None
        self._failure_seen: str | None = None
        self._safety_seen = len(getattr(self.workcell, "safety_events", []))
        self.reason: str | None = None

    # -- perception --------------------------------------------------------------------------------
    def _task_objects(self, objects: dict) -> list[str]:
        c = self.planner_config
        task = self.task if self.task != "multi_skill" else recognise_task(objects)
        if task == "pouring":
            return [c.bottle]
        return [n for n in objects if n.startswith(c.fruit_prefix)]

    def gripper_closed(self) -> bool:
        """Whether the gripper is commanded closed, as a person sees it (updated by :meth:`update`): closing
        or opening while its fingers move, else closed when not fully open (a gripper that just started to
        open is open, however small its opening still is)."""
        if self._closed_seen is None:
            return bool(self.workcell.robot.state().gripper < 0.95)
        return self._closed_seen

    def _watch_gripper(self) -> None:
        g = float(self.workcell.robot.state().gripper)
        prev, self._last_gripper = self._last_gripper, g
        self._closed_seen = g < prev if prev is not None and abs(g - prev) > 0.03 else g < 0.95

    def holding(self) -> bool:
        """A task object is in the closed gripper."""
        st = self.workcell.robot.state()
        objects = self.workcell.object_poses()
        gripping = self.config.empty_grip < st.gripper < 0.95  # closed on something, not on nothing
        return gripping and any(
            np.linalg.norm(np.asarray(objects[n][0]) - st.tcp_pos) < self.config.hold_radius_m
            for n in self._task_objects(objects)
        )

    def predict(self, now: float) -> str | None:
        """The hazard expected within the look-ahead, or None (see the module docstring)."""
        from teleskill.constraints.limits import MODE_LIMITS

        c = self.config
        wc = self.workcell
        st = wc.robot.state()
        objects = {n: (np.asarray(p, float), np.asarray(q, float)) for n, (p, q) in wc.object_poses().items()}
        dt = None if self._prev_t is None else max(now - self._prev_t, 1e-6)
        self._prev_t = now
        events = getattr(wc, "safety_events", [])
        if len(events) > self._safety_seen:
            self._safety_seen = len(events)
            return "safety_event"
        status = wc.evaluate()
        failure = getattr(status, "failure", None)
        if failure and failure != self._failure_seen:  # flags latch: react to each new one once
            self._failure_seen = failure
            return "task_failure"
        if getattr(status, "success", False):
            return None
        qd = np.asarray(st.qd, float)
        q_next = np.asarray(st.q, float) + qd * c.lookahead_s
        from teleskill.kinematics.ur_params import UR_PARAMS

        p = UR_PARAMS["ur3"]
        if np.any(q_next < np.asarray(p.q_min) + c.joint_margin_rad) or np.any(
            q_next > np.asarray(p.q_max) - c.joint_margin_rad
        ):
            return "joint_limit"
        tcp = np.asarray(st.tcp_pos, float)
        last_tcp, self._last_tcp = self._last_tcp, tcp
        if last_tcp is not None and dt is not None:
            vz = (tcp[2] - last_tcp[2]) / dt  # TCP velocity by finite difference
            if tcp[2] + vz * c.lookahead_s < MODE_LIMITS[st.mode].z[0] - c.floor_margin_m:
                return "tcp_toward_table"
        closed = st.gripper < 0.95
        for name in self._task_objects(objects):
            pos, quat = objects[name]
            near = np.linalg.norm(pos - tcp) < c.hold_radius_m
            if near and closed:
                self._held.add(name)
            if name in self._held and not (near and closed):
                self._held.discard(name)
                if pos[2] < tcp[2] - 0.02:  # fell out of the gripper (a release leaves it level)
                    return "object_dropped"
            if dt is not None and name in self._prev_objects and not (near and closed):
                speed = np.linalg.norm(pos - self._prev_objects[name]) / dt
                if speed > c.knock_speed_mps:
                    self._prev_objects[name] = pos
                    return "object_knocked"
            self._prev_objects[name] = pos
            if name == self.planner_config.bottle and self.planner_config.cup in objects:
                cup = objects[self.planner_config.cup][0]
                if name in self._held and last_tcp is not None and dt is not None:
                    bottom = pos + (tcp - last_tcp) / dt * c.lookahead_s  # the held bottle moves with the TCP
                    beside = np.linalg.norm(bottom[:2] - cup[:2]) < c.cup_clear_radius_m
                    if beside and bottom[2] < cup[2] + c.cup_rim_m and _z_axis(quat)[2] > 0.7:
                        return "bottle_toward_cup"  # an upright bottle carried into the cup's wall
                axis = _z_axis(quat)
                tilt = math.acos(float(np.clip(axis[2], -1.0, 1.0)))
                mouth = pos + c.mouth_offset_m * axis
                if tilt > c.tilt_hazard_rad and np.linalg.norm(mouth[:2] - cup[:2]) > c.cup_radius_m:
                    return "tilt_not_over_cup"
        if closed and st.gripper < c.empty_grip:
            return "grasp_missed"
        if self._poor_grasp(objects, tcp, float(st.gripper)):
            return "poor_grasp"
        tcp_quat = np.asarray(st.tcp_quat, float)
        if not closed and last_tcp is not None and dt is not None and self._approach_off_target(
                objects, tcp, (tcp - last_tcp) / dt, tcp_quat):
            return "approach_off_target"
        if (self._progress is None or np.linalg.norm(tcp - self._progress[1]) > c.no_progress_m
                or quat_angle(tcp_quat, self._progress[2]) > c.no_progress_rad):
            self._progress = (now, tcp, tcp_quat)
        elif now - self._progress[0] > c.no_progress_s:
            self._progress = (now, tcp, tcp_quat)
            return "no_progress"
        return None

    def _poor_grasp(self, objects: dict, tcp: np.ndarray, gripper: float) -> bool:
        """The gripper closed on the object off-centre while it is still low above the table: it will
        slip out during the lift (pick-and-place: the fruit's centre more than ``poor_grasp_m`` beside
        the TCP horizontally; pouring: the bottle's grasp point more than ``poor_grasp_m`` from the TCP)."""
        c, pc = self.config, self.planner_config
        if not c.empty_grip < gripper < 0.95:
            return False
        task = self.task if self.task != "multi_skill" else recognise_task(objects)
        if task == "pouring":
            pos, quat = objects[pc.bottle]
            grasp = pos + pc.pouring.grasp_height_m * _z_axis(quat)
            low = tcp[2] < pc.pouring.grasp_height_m + c.low_m  # a standing bottle's grasp height (table z = 0)
            off = float(np.linalg.norm((grasp - tcp)[:2]))  # depth and side; a vertical slip is no poor grasp
            return low and c.poor_grasp_m < off and float(np.linalg.norm(grasp - tcp)) < c.hold_radius_m
        fruits = self._task_objects(objects)
        if not fruits:
            return False
        from teleskill.constraints.limits import MODE_LIMITS

        fruit = objects[fruits[0]][0]
        low = tcp[2] < MODE_LIMITS["downward"].z[0] + c.low_m  # just above the lowest grasp height
        off = float(np.linalg.norm((fruit - tcp)[:2]))
        return low and c.poor_grasp_m < off and float(np.linalg.norm(fruit - tcp)) < c.hold_radius_m

    def _approach_off_target(self, objects: dict, tcp: np.ndarray, v: np.ndarray,
                             tcp_quat: np.ndarray | None = None) -> bool:
        """The open hand is on its final approach toward a point beside the object's grasp point: the
        fingers would hit the object off-centre (knock it away or grasp it badly). Pick-and-place: the TCP
        descends below the hover height, near the fruit, on a heading that meets the grasp height more than
        ``approach_offset_m`` (horizontally) from the fruit;
        pouring: the TCP moves toward the bottle within ``approach_back_m`` behind it, more than
        ``approach_offset_m`` sideways off the grasp point at about the grasp height, or heading past the
        bottle's axis."""
        c, pc = self.config, self.planner_config
        task = self.task if self.task != "multi_skill" else recognise_task(objects)
        if task == "pouring":
            bottle = objects[pc.bottle][0]
            grasp = bottle + np.array([0.0, 0.0, pc.pouring.grasp_height_m])
            behind = 0.0 < grasp[0] - tcp[0] < c.approach_back_m
            level = abs(tcp[2] - grasp[2]) < c.approach_level_m  # at the grasp height: the final approach
            off = abs(float(tcp[1] - grasp[1]))  # sideways (the height is the operator's to choose)
            if behind and level and v[0] > c.approach_speed_mps and c.approach_offset_m < off < c.finger_reach_m:
                return True
            # heading past the bottle's axis: the palm would push into the bottle (short look-ahead: a hand
            # slowing down onto the axis never predicts past it)
            ahead = tcp[0] + v[0] * c.approach_lookahead_s - grasp[0]
            near = -c.approach_back_m < tcp[0] - grasp[0] < c.hold_radius_m and off < c.approach_offset_m * 2
            return near and v[0] > c.approach_speed_mps and ahead > c.approach_past_m
        fruits = self._task_objects(objects)
        if not fruits:
            return False
        fruit = objects[fruits[0]][0]
        drop = float(tcp[2] - (fruit[2] + pc.pick_place.grasp_dz))  # height above the grasp height [m]
        low = tcp[2] < pc.pick_place.hover_z - 0.01 and drop < c.approach_watch_m
        near = float(np.linalg.norm((tcp - fruit)[:2])) < c.hold_radius_m
        if not (low and near and v[2] < -c.approach_speed_mps):
            return False
        # where the descent meets the grasp height, on its present heading: a hand that descends at a slant
        # toward the fruit lands on it (a scripted operator hovers and descends straight down, a policy
        # rarely does); the old test of the present offset alone took over in 15 of the 17 supervised
        # rollouts whose policy went on to succeed alone (docs/results.md)
        landing = tcp[:2] + v[:2] * (max(drop, 0.0) / -float(v[2]))
        d = landing - fruit[:2]
        # the fingers close along the flange x axis (sim/gripper.py)
        closing = quat_to_matrix(tcp_quat)[:2, 0] if tcp_quat is not None else np.zeros(2)
        n = float(np.linalg.norm(closing))
        if n < 0.5:  # no orientation, or the fingers do not close horizontally: one tolerance
            return float(np.linalg.norm(d)) > c.approach_offset_m
        along = float(d @ closing) / n  # the closing fingers centre the fruit along their axis
        across = float(np.linalg.norm(d - along * closing / n))
        return across > c.approach_offset_m or abs(along) > c.approach_closing_offset_m

    # -- decisions ---------------------------------------------------------------------------------
    def on_help_request(self, t: float, reason: str = "help_request") -> None:
        """The robot asked for help at ``t`` [s]: take over after the reaction delay."""
        if not self.in_control and self._pending is None:
            self._pending = _Pending(t + self.factors.reaction_delay_s, reason)
            self.events.append(SupervisorEvent(t, "help_request", reason))

    def update(self, now: float) -> SupervisorDecision:
        """Watch one tick; returns whether :attr:`device` is in control now, and why."""
        hazard = self.predict(now)
        self._watch_gripper()
        if self.in_control:
            if not self.device.finished and self._on_track(now, hazard):
                self.in_control = False
                self.events.append(SupervisorEvent(now, "handback", "on_track"))
                return SupervisorDecision(False, "on_track")
            return SupervisorDecision(True, self.reason)
        if hazard is not None and self._pending is None:
            self._pending = _Pending(now + self.factors.reaction_delay_s, hazard)
        if self._pending is not None and now >= self._pending.due:
            self._take_over(now, self._pending.reason)
            return SupervisorDecision(True, self.reason)
        return SupervisorDecision(False, None)

    def _on_track(self, now: float, hazard: str | None) -> bool:
        """The correction may hand back: it reached ``handback_phase`` from an earlier phase, the object is
        held, no hazard is in sight and it lasted ``min_control_s``."""
        planner = self.device.planner
        return (hazard is None and now - self._since >= self.config.min_control_s
                and planner.phase == self.config.handback_phase and planner.index > self._phase_at_takeover
                and self.holding())

    def _take_over(self, now: float, reason: str) -> None:
        self.device.resume(now, holding=self.holding(), grip_closed=self.gripper_closed(),
                           regrasp=reason == "poor_grasp")
        self._phase_at_takeover = self.device.planner.index
        self.in_control = True
        self._since = now
        self._pending = None
        self.reason = reason
        self.events.append(SupervisorEvent(now, "takeover", reason))


def _z_axis(quat_xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = quat_xyzw
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


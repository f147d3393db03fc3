"""A real operator as the shared-autonomy supervisor: holding the trigger takes over, releasing hands back.

:class:`OperatorTakeover` wraps a :class:`teleskill.devices.base.Device` (VIVE, keyboard) in the
interface of the simulated :class:`teleskill.operator.supervisor.Supervisor` (``update(now) ->
decision``, ``device``, ``on_help_request``, ``reset``, ``events``), so :class:`Rollout` runs the same
loop with a human or the simulated expert.

Fail-safe: a lost or stale device stream (``tracking_valid`` False, a sample older than
``stale_timeout_s``, non-finite trigger) counts as *operator in control* with reason ``device_lost``:
the rollout then runs the teleop step, which holds the arm still for exactly those samples, so the
robot never moves on its own while nobody can stop it. On a help request the device is buzzed
(``haptic``). The menu button ends the episode: a short press ``save``, held ``discard``
(:attr:`episode_event`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from teleskill.config import Config, num
from teleskill.devices.base import Device
from teleskill.devices.vive import ViveConfig
from teleskill.operator.supervisor import SupervisorDecision, SupervisorEvent
from teleskill.teleop.buttons import ButtonConfig, ButtonLogic


@dataclass
class TakeoverConfig(Config):
    """Thresholds of the trigger takeover.

    Attributes:
        vr: the operator's controller settings; its ``trigger_threshold`` (the teleop dead man's, the one
            field of that knob) is the trigger value above which the operator is in control.
        stale_timeout_s: a sample older than this is a lost stream [s].
        help_haptic_strength: haptic pulse strength on a help request (0..1).
        help_haptic_s: haptic pulse duration [s].
        help_haptic: buzz on a help request (False when another alert, e.g. the rollout's
            :class:`teleskill.autonomy.alerts.AlertPolicy`, plays the help pattern).
    """

    vr: ViveConfig = field(default_factory=ViveConfig)
    stale_timeout_s: float = num(0.1, gt=0.0, le=10.0)
    help_haptic_strength: float = num(1.0, ge=0.0, le=1.0)
    help_haptic_s: float = num(0.2, gt=0.0, le=10.0)
    help_haptic: bool = True


class OperatorTakeover:
    """Trigger-held takeover by a human with a real device (see the module docstring).

    Args:
        device: the operator's connected device.
        config: :class:`TakeoverConfig`.
    """

    def __init__(self, device: Device, config: TakeoverConfig | None = None) -> None:
        self.device = device
        self.config = config or TakeoverConfig()
        self._buttons = ButtonLogic(ButtonConfig())
        self.reset(0)

    def reset(self, seed: int) -> None:
        """Forget the previous episode (``seed`` is unused: a human is not seeded)."""
        del seed
        self._buttons.reset()
        self.events: list[SupervisorEvent] = []
        self.in_control = False
        self.reason: str | None = None
        self.episode_event: str | None = None
        self._help_at: float | None = None

    def on_help_request(self, t: float, reason: str = "help_request") -> None:
        """The robot asked for help at ``t`` [s]: buzz the controller and log the request."""
        self.events.append(SupervisorEvent(t, "help_request", reason))
        self._help_at = t
        if not self.config.help_haptic:
            return
        try:
            self.device.haptic(self.config.help_haptic_strength, self.config.help_haptic_s)
        except Exception:  # noqa: BLE001 - an alert that fails must not stop the (already holding) loop
            self.events.append(SupervisorEvent(t, "haptic_failed", reason))

    def update(self, now: float) -> SupervisorDecision:
        """Read the device at loop time ``now`` [s]; in control while the trigger is held or the stream is lost."""
        c = self.config
        s = self.device.read(now)
        ts, trig = float(s.timestamp), float(s.trigger)
        fresh = s.tracking_valid and math.isfinite(ts) and abs(now - ts) <= c.stale_timeout_s and math.isfinite(trig)
        if fresh:
            ev = self._buttons.update(bool(s.grip), s.trackpad, bool(s.trackpad_pressed), bool(s.menu), now)
            if ev.episode_event is not None:
                self.episode_event = ev.episode_event
        if not fresh:
            want, reason = True, "device_lost"
        elif trig > c.vr.trigger_threshold:
            want, reason = True, "help_request" if self._help_at is not None else "trigger"
        else:
            want, reason = False, "trigger_released"
        if want != self.in_control:
            self.events.append(SupervisorEvent(now, "takeover" if want else "handback", reason))
            self.in_control = want
            self._help_at = None
        self.reason = reason if want else None
        return SupervisorDecision(want, reason)

"""Haptic alerts for the operator: a pulse when uncertainty rises past a threshold, a stronger pattern
when the robot asks for help.

The policy is stepped from the control loop (:meth:`AlertPolicy.update` once per tick) and calls
:meth:`teleskill.devices.base.Device.haptic` (VIVE: OpenVR ``triggerHapticPulse``; keyboard: the
terminal bell). It never blocks and never raises: a failing device is logged and the loop goes on.
A multi-pulse help pattern is spread over later ticks instead of sleeping in between.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

from teleskill.devices.base import Device

log = logging.getLogger(__name__)


@dataclass
class AlertPolicy:
    """When and how hard to buzz the operator's controller.

    Attributes:
        threshold: normalised uncertainty ``xi_hat`` (0..1) whose upward crossing fires one pulse.
        hysteresis: ``xi_hat`` must fall below ``threshold - hysteresis`` before the next crossing counts,
            so noise around the threshold does not buzz every tick.
        pulse_us: duration of the threshold pulse [microseconds] (OpenVR caps one pulse near 3999 us).
        pulse_strength: strength of the threshold pulse, 0..1.
        help_pulse_us: duration of each help-request pulse [microseconds].
        help_pulses: number of pulses in the help-request pattern.
        help_gap_s: time between help-request pulses [s].
        cooldown_s: minimum time between two threshold pulses [s] (help requests ignore it).
    """

    threshold: float = 0.5
    hysteresis: float = 0.05
    pulse_us: int = 2000
    pulse_strength: float = 0.6
    help_pulse_us: int = 3999
    help_pulses: int = 3
    help_gap_s: float = 0.15
    cooldown_s: float = 2.0
    _armed: bool = field(default=True, init=False, repr=False)
    _last_fire_t: float = field(default=-math.inf, init=False, repr=False)
    _last_t: float = field(default=0.0, init=False, repr=False)
    _pending: list[float] = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"alert threshold must be in (0, 1) like xi_hat, got {self.threshold}")
        if self.pulse_us <= 0 or self.help_pulse_us <= 0 or self.help_pulses < 1:
            raise ValueError("pulse durations must be > 0 us and help_pulses >= 1")

    def reset(self) -> None:
        """Forget crossings and pending pulses (call at each episode start)."""
        self._armed = True
        self._last_fire_t = -math.inf
        self._pending.clear()

    def update(self, xi_hat: float | None, t: float, device: Device) -> bool:
        """Step the policy at control-loop time ``t`` [s] with this tick's ``xi_hat`` (None/NaN: no data).

        Fires pending help-pattern pulses that are due, and one threshold pulse on an upward crossing
        of :attr:`threshold` (outside the cooldown). Returns True when a threshold pulse fired.
        """
        self._last_t = float(t)
        while self._pending and self._pending[0] <= t:
            self._pending.pop(0)
            self._buzz(device, 1.0, self.help_pulse_us)
        if xi_hat is None or not math.isfinite(xi_hat):
            return False
        if xi_hat < self.threshold - self.hysteresis:
            self._armed = True
            return False
        if xi_hat >= self.threshold and self._armed:
            self._armed = False
            if t - self._last_fire_t >= self.cooldown_s:
                self._last_fire_t = float(t)
                self._buzz(device, self.pulse_strength, self.pulse_us)
                return True
        return False

    def on_help_request(self, device: Device, t: float | None = None) -> None:
        """Start the help pattern: one full-strength pulse now, the rest on later :meth:`update` calls.

        Args:
            device: the operator's device.
            t: control-loop time [s] of the request; defaults to the time of the last update.
        """
        now = self._last_t if t is None else float(t)
        self._buzz(device, 1.0, self.help_pulse_us)
        self._pending = sorted(self._pending + [now + k * self.help_gap_s for k in range(1, self.help_pulses)])

    @staticmethod
    def _buzz(device: Device, strength: float, pulse_us: int) -> None:
        try:
            device.haptic(strength, pulse_us * 1e-6)
        except Exception as e:  # a broken haptic channel must never stop the control loop
            log.warning("haptic alert failed on %s: %s (the control loop continues)", type(device).__name__, e)

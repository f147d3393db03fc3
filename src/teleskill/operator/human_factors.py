"""A seeded model of how a human operator differs from a perfect controller.

Three effects, all configuration: a reaction delay (the operator sees object poses late), a speed
scale with band-limited tremor on the commanded hand velocity and orientation, and occasional
mistakes (an overshoot past a waypoint or a poor grasp approach). Every random draw comes from a
``numpy.random.Generator`` seeded by the caller, so an episode is reproducible from its seed.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from teleskill.config import Config, num
from teleskill.errors import ConfigError

MISTAKE_KINDS: tuple[str, ...] = ("overshoot", "poor_approach")


@dataclass
class HumanFactors(Config):
    """How the simulated operator deviates from an ideal one.

    Attributes:
        reaction_delay_s: delay of the operator's view of object poses [s].
        speed_scale: multiplies the operator's preferred hand speed (1 = calm nominal hand).
        max_speed_mps: preferred peak hand (TCP) speed before ``speed_scale`` [m/s].
        max_accel_mps2: hand acceleration limit [m/s^2] (smooth starts and stops).
        tremor_linear_mps: standard deviation of the velocity tremor [m/s].
        tremor_angular_rad: standard deviation of the orientation tremor [rad].
        tremor_bandwidth_hz: corner frequency of the first-order tremor filter [Hz].
        mistake_rate: probability that an episode contains one mistake (0..1).
        mistake_kinds: which mistakes may be drawn (subset of :data:`MISTAKE_KINDS`).
        overshoot_m: how far an overshoot goes past its waypoint [m].
        poor_approach_m: lateral grasp offset of a poor approach [m].
        standoff_jitter_m: half-width of a per-episode random offset of the stand-off waypoint before
            the grasp (pouring's approach, pick-and-place's hover), base frame [m]; uniform in
            [-j, j] in x and y and [-j/2, j/2] in z. The grasp itself stays exact, so the final approach
            corrects the offset: the demonstrations then show the last leg converging on the object from
            around the nominal line (DART-style state coverage) instead of one straight line. 0 = off.
    """

    reaction_delay_s: float = num(0.15, ge=0.0, le=60.0)
    speed_scale: float = num(1.0, gt=0.0, le=100.0)
    max_speed_mps: float = num(0.18, gt=0.0, le=10.0)
    max_accel_mps2: float = num(0.6, gt=0.0, le=100.0)
    tremor_linear_mps: float = num(0.002, ge=0.0, le=1.0)
    tremor_angular_rad: float = num(0.004, ge=0.0, le=1.0)
    tremor_bandwidth_hz: float = num(1.5, gt=0.0, le=1000.0)
    mistake_rate: float = num(0.0, ge=0.0, le=1.0)
    mistake_kinds: tuple[str, ...] = MISTAKE_KINDS
    overshoot_m: float = num(0.06, ge=0.0, le=1.0)
    poor_approach_m: float = num(0.035, ge=0.0, le=1.0)
    standoff_jitter_m: float = num(0.0, ge=0.0, le=0.2)

    def check(self) -> None:
        unknown = set(self.mistake_kinds) - set(MISTAKE_KINDS)
        if unknown:
            raise ConfigError(f"unknown mistake kind(s) {sorted(unknown)}; valid: {list(MISTAKE_KINDS)}")


@dataclass
class Mistake:
    """One planned mistake of an episode.

    Attributes:
        kind: ``"overshoot"`` or ``"poor_approach"``.
        offset: base-frame position offset applied to the affected waypoint [m], shape (3,).
    """

    kind: str
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))


def draw_mistake(factors: HumanFactors, rng: np.random.Generator) -> Mistake | None:
    """Draw this episode's mistake (or None) with probability ``factors.mistake_rate``.

    Overshoot offsets point mostly down and forward (past the target); poor approaches are a
    horizontal offset of ``poor_approach_m`` in a random direction.
    """
    if factors.mistake_rate <= 0 or rng.random() >= factors.mistake_rate or not factors.mistake_kinds:
        return None
    kind = str(rng.choice(list(factors.mistake_kinds)))
    if kind == "overshoot":
        offset = np.array([0.3 * rng.uniform(-1, 1), 0.3 * rng.uniform(-1, 1), -1.0])
        offset *= factors.overshoot_m / np.linalg.norm(offset)
    else:
        ang = rng.uniform(0, 2 * math.pi)
        offset = factors.poor_approach_m * np.array([math.cos(ang), math.sin(ang), 0.0])
    return Mistake(kind, offset)


def draw_standoff_offset(factors: HumanFactors, rng: np.random.Generator) -> np.ndarray:
    """This episode's stand-off offset (3,) [m, base frame]: zeros when ``standoff_jitter_m`` is 0
    (and then no random number is drawn, so episodes without jitter are unchanged)."""
    j = factors.standoff_jitter_m
    if j <= 0:
        return np.zeros(3)
    return rng.uniform(-1.0, 1.0, 3) * np.array([j, j, 0.5 * j])


class Tremor:
    """Band-limited noise: white noise through a first-order low-pass filter, stationary std ``sigma``.

    Args:
        sigma: stationary standard deviation per axis (units of the signal).
        bandwidth_hz: filter corner frequency [Hz].
        dt: sample period [s].
        dim: number of axes.
        rng: random generator (seeded by the caller).
    """

    def __init__(self, sigma: float, bandwidth_hz: float, dt: float, dim: int, rng: np.random.Generator):
        self._a = math.exp(-2 * math.pi * bandwidth_hz * dt)
        self._gain = sigma * math.sqrt(1 - self._a**2)
        self._rng = rng
        self._x = np.zeros(dim)
        self._sigma = sigma

    def sample(self) -> np.ndarray:
        """The next filtered sample, shape (dim,)."""
        if self._sigma <= 0:
            return self._x
        self._x = self._a * self._x + self._gain * self._rng.standard_normal(self._x.shape)
        return self._x.copy()


class DelayedView:
    """What the operator currently perceives: observations delayed by ``delay_s``.

    ``push(t, value)`` records the true value at time ``t`` [s]; ``get(t)`` returns the newest value
    recorded at or before ``t - delay_s`` (the oldest one while the buffer is younger than the delay).
    """

    def __init__(self, delay_s: float):
        self.delay_s = delay_s
        self._buf: deque[tuple[float, object]] = deque()

    def clear(self) -> None:
        self._buf.clear()

    def push(self, t: float, value: object) -> None:
        self._buf.append((t, value))

    def get(self, t: float) -> object:
        if not self._buf:
            raise LookupError("DelayedView.get before any push")
        cutoff = t - self.delay_s
        while len(self._buf) > 1 and self._buf[1][0] <= cutoff:
            self._buf.popleft()
        return self._buf[0][1]

"""Controller button logic: gripper toggle, mode selection, episode save/discard (pure, stateful).

Semantics (paper section II-B and the authors' code):

* **grip**: the gripper toggles when the button is *released*;
* **trackpad**: a press (edge) with ``|x| < 0.3`` and ``y > 0.6`` selects ``"forward"``, ``y < -0.6``
  selects ``"downward"``; anywhere else it does nothing;
* **menu**: released before ``long_press_s`` -> ``"save"``; held for ``long_press_s`` -> ``"discard"``,
  fired once *at the moment the threshold passes* (so the operator knows without letting go); the later
  release then does nothing.

Debouncing: a button's state change is accepted only if at least ``debounce_s`` has passed since that
button's previous accepted change; faster chatter is ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from teleskill.config import Config, num


@dataclass
class ButtonConfig(Config):
    """Button thresholds.

    Attributes:
        menu_long_press_s: hold time [s] of the menu button that discards the episode.
        debounce_s: minimum time [s] between two accepted state changes of one button.
        trackpad_x_max: ``|x|`` must stay below this for a mode press.
        trackpad_y_min: ``|y|`` must exceed this for a mode press (up = forward, down = downward).
    """

    menu_long_press_s: float = num(3.0, gt=0.0, le=60.0)
    debounce_s: float = num(0.03, ge=0.0, le=1.0)
    trackpad_x_max: float = num(0.3, gt=0.0, le=1.0)
    trackpad_y_min: float = num(0.6, ge=0.0, lt=1.0)


@dataclass
class ButtonEvents:
    """Events of one update.

    Attributes:
        grip_toggled: the grip button was released this update.
        mode_request: ``"forward"``/``"downward"`` when the trackpad selected a mode, else None.
        episode_event: ``"save"``, ``"discard"`` or None.
    """

    grip_toggled: bool = False
    mode_request: str | None = None
    episode_event: str | None = None


class _Debounced:
    """One boolean button with debounced edges."""

    def __init__(self, debounce_s: float):
        self.debounce_s = debounce_s
        self.state = False
        self.changed_at = -math.inf

    def update(self, raw: bool, now: float) -> int:
        """+1 on an accepted press, -1 on an accepted release, 0 otherwise."""
        raw = bool(raw)
        if raw == self.state or now - self.changed_at < self.debounce_s:
            return 0
        self.state = raw
        self.changed_at = now
        return 1 if raw else -1


class ButtonLogic:
    """Turns raw button states into events. Call :meth:`update` once per fresh controller sample."""

    def __init__(self, config: ButtonConfig | None = None):
        self.config = config or ButtonConfig()
        self.reset()

    def reset(self) -> None:
        """Forget every button state (a button held across a reset fires nothing until released)."""
        d = self.config.debounce_s
        self._grip = _Debounced(d)
        self._pad = _Debounced(d)
        self._menu = _Debounced(d)
        self._menu_pressed_at: float | None = None
        self._menu_fired = False
        self._primed = False

    def update(
        self, grip: bool, trackpad: tuple[float, float], trackpad_pressed: bool, menu: bool, now: float
    ) -> ButtonEvents:
        """Advance the button state to time ``now`` [s] and return this update's events.

        Args:
            grip: grip button held.
            trackpad: touch position (x, y), each in [-1, 1].
            trackpad_pressed: trackpad clicked.
            menu: menu button held.
            now: loop time [s].
        """
        ev = ButtonEvents()
        if not self._primed:
            # Adopt the current state without firing: a button already held at start/reset is ignored.
            self._primed = True
            self._grip.state, self._pad.state, self._menu.state = (
                bool(grip),
                bool(trackpad_pressed),
                bool(menu),
            )
            self._menu_fired = bool(menu)
            return ev
        c = self.config
        if self._grip.update(grip, now) < 0:
            ev.grip_toggled = True
        if self._pad.update(trackpad_pressed, now) > 0:
            x, y = float(trackpad[0]), float(trackpad[1])
            if abs(x) < c.trackpad_x_max:
                if y > c.trackpad_y_min:
                    ev.mode_request = "forward"
                elif y < -c.trackpad_y_min:
                    ev.mode_request = "downward"
        edge = self._menu.update(menu, now)
        if edge > 0:
            self._menu_pressed_at = now
            self._menu_fired = False
        elif edge < 0:
            if not self._menu_fired:
                ev.episode_event = "save"
            self._menu_pressed_at = None
            self._menu_fired = False
        if (
            self._menu.state
            and not self._menu_fired
            and self._menu_pressed_at is not None
            and now - self._menu_pressed_at >= c.menu_long_press_s
        ):
            ev.episode_event = "discard"
            self._menu_fired = True
        return ev

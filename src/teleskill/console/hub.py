"""The console hub: the one object the control loop talks to (pure Python, thread-safe, no web imports).

The control loop *publishes* (latest camera frame, one tick of robot/uncertainty state per control
period, discrete events) and *reads* :attr:`ConsoleHub.paused` every tick, commanding zero velocity
while it is true. The web server (:mod:`teleskill.console.server`) *subscribes* and forwards to the
browser. Publishers never block and never wait on a subscriber: every subscription is a bounded
buffer that drops its oldest message when full, and each publish holds the hub lock only for a few
list operations. JPEG encoding of frames happens later, in the server, only when a page asks.

Times ``t`` are the control loop's clock [s] (simulation time in the sim, wall clock on hardware).
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

#: event kinds the console understands (others are recorded and listed, but not drawn specially).
EVENT_KINDS = (
    "help_request",  # the robot asks for help (uncertainty over the help threshold)
    "takeover",  # the operator takes control
    "handback",  # the operator hands control back to the robot
    "pause",  # motion paused (console button or another source; detail: source)
    "resume",  # motion resumed
    "episode_start",
    "episode_end",  # detail: success (bool), failure (str reason or None)
)
#: who is commanding the robot, as published in every tick.
CONTROLLERS = ("robot", "operator", "paused", "idle")


def _finite_or_none(x: float | None) -> float | None:
    if x is None:
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _jsonable(d: dict[str, Any] | None) -> dict[str, Any]:
    """A shallow copy of ``d`` with numpy scalars/arrays and non-finite floats made JSON-safe."""
    out: dict[str, Any] = {}
    for k, v in (d or {}).items():
        if isinstance(v, np.generic):
            v = v.item()
        elif isinstance(v, np.ndarray):
            v = v.tolist()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[str(k)] = v
    return out


@dataclass(frozen=True)
class Frame:
    """The latest camera image.

    Attributes:
        image: RGB ``uint8`` array, shape (H, W, 3). A private copy: publishers may reuse their buffer.
        t: control-loop time of the image [s].
        seq: frame counter, increasing by one per accepted frame (starts at 1).
    """

    image: np.ndarray
    t: float
    seq: int


class Subscription:
    """A bounded, drop-oldest message buffer between the hub and one consumer (e.g. one browser tab).

    Messages are ``(channel, payload)`` tuples, channel ``"tick"`` or ``"event"``. :meth:`put` never
    blocks; when the buffer is full the oldest message is dropped and :attr:`dropped` counts it.
    """

    def __init__(self, maxsize: int) -> None:
        if maxsize < 1:
            raise ValueError(f"subscription maxsize must be >= 1, got {maxsize}")
        self._buf: collections.deque[tuple[str, dict]] = collections.deque(maxlen=maxsize)
        self._cond = threading.Condition()
        self.dropped = 0
        self.closed = False

    def put(self, channel: str, payload: dict) -> None:
        """Append a message; drops the oldest when full. Never blocks for longer than a list append."""
        with self._cond:
            if self.closed:
                return
            if len(self._buf) == self._buf.maxlen:
                self.dropped += 1
            self._buf.append((channel, payload))
            self._cond.notify()

    def get(self, timeout: float | None = None) -> tuple[str, dict] | None:
        """The oldest message, waiting up to ``timeout`` [s] (None: forever); None on timeout or close."""
        with self._cond:
            if not self._buf and not self.closed:
                self._cond.wait(timeout)
            return self._buf.popleft() if self._buf else None

    def drain(self) -> list[tuple[str, dict]]:
        """All buffered messages, oldest first, without waiting."""
        with self._cond:
            out = list(self._buf)
            self._buf.clear()
            return out

    def qsize(self) -> int:
        with self._cond:
            return len(self._buf)

    def close(self) -> None:
        """Stop receiving; wakes a waiting :meth:`get`."""
        with self._cond:
            self.closed = True
            self._cond.notify_all()


class ConsoleHub:
    """Shared state between the control loop and the operator's console.

    Args:
        history: number of recent ticks kept for pages that connect late (at 30 Hz, 900 = 30 s).
        max_events: events kept in memory (oldest dropped past this; a run has far fewer).
        subscriber_queue: per-subscriber buffer length [messages].
    """

    def __init__(self, history: int = 900, max_events: int = 100_000, subscriber_queue: int = 512) -> None:
        self._lock = threading.Lock()
        self._pause = threading.Event()
        self._ticks: collections.deque[dict] = collections.deque(maxlen=history)
        self._events: collections.deque[dict] = collections.deque(maxlen=max_events)
        self._subs: list[Subscription] = []
        self._subscriber_queue = subscriber_queue
        self._frame: Frame | None = None
        self._frame_seq = 0
        self._last_t = 0.0
        self._event_seq = 0
        self.rejected_frames = 0

    # -- publishers (control loop) ------------------------------------------------------------------
    def publish_frame(self, image_rgb_uint8: np.ndarray, t: float) -> None:
        """Keep ``image_rgb_uint8`` (H, W, 3) ``uint8`` RGB as the latest frame (a copy; older dropped).

        A frame of the wrong shape or dtype is not shown (counted in :attr:`rejected_frames`, logged
        once); it never raises, so a bad camera frame cannot break the control loop.
        """
        img = np.asarray(image_rgb_uint8)
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3 or img.shape[0] < 1 or img.shape[1] < 1:
            if self.rejected_frames == 0:
                log.warning(
                    "console: ignoring a frame of shape %s dtype %s; publish uint8 RGB (H, W, 3)",
                    img.shape,
                    img.dtype,
                )
            self.rejected_frames += 1
            return
        copy = np.array(img, copy=True, order="C")
        with self._lock:
            self._frame_seq += 1
            self._frame = Frame(copy, float(t), self._frame_seq)

    def publish_tick(
        self,
        t: float,
        *,
        xi_hat: float | None,
        speed_factor: float | None,
        mode: str,
        gripper: float,
        controller: str,
        episode: int,
        round_index: int,
        task: str,
    ) -> None:
        """Publish one control tick.

        Args:
            t: control-loop time [s].
            xi_hat: normalised skill uncertainty in [0, 1]; None (or NaN) when not computed this tick.
            speed_factor: action scale applied, ``1 / (1 + xi_hat)`` in the paper; None when not used.
            mode: configuration mode (``forward`` / ``downward``).
            gripper: opening, 0 = closed .. 1 = open.
            controller: who commands the robot: ``robot``, ``operator``, ``paused`` or ``idle``.
            episode: episode index; round_index: DAgger round; task: task name.
        """
        tick = {
            "t": float(t),
            "xi_hat": _finite_or_none(xi_hat),
            "speed_factor": _finite_or_none(speed_factor),
            "mode": str(mode),
            "gripper": _finite_or_none(gripper),
            "controller": str(controller),
            "episode": int(episode),
            "round": int(round_index),
            "task": str(task),
        }
        with self._lock:
            self._last_t = tick["t"]
            self._ticks.append(tick)
            subs = list(self._subs)
        for s in subs:
            s.put("tick", tick)

    def publish_event(self, kind: str, t: float, detail: dict | None = None) -> None:
        """Record a discrete event (see :data:`EVENT_KINDS`) at control-loop time ``t`` [s].

        ``detail`` must be JSON-friendly (numpy scalars and arrays are converted); for
        ``episode_end`` it carries ``success`` (bool) and ``failure`` (reason string or None).
        """
        if not isinstance(kind, str) or not kind:
            raise ValueError(f"event kind must be a non-empty string such as {EVENT_KINDS[0]!r}, got {kind!r}")
        self._record(kind, float(t), _jsonable(detail))

    def _record(self, kind: str, t: float, detail: dict) -> dict:
        with self._lock:
            self._event_seq += 1
            ev = {"seq": self._event_seq, "t": t, "wall": time.time(), "kind": kind, "detail": detail}
            self._events.append(ev)
            subs = list(self._subs)
        for s in subs:
            s.put("event", ev)
        return ev

    # -- pause (console -> control loop) ------------------------------------------------------------
    @property
    def paused(self) -> bool:
        """True while the robot must hold still; the control loop checks it every tick."""
        return self._pause.is_set()

    def request_pause(self, source: str = "console") -> None:
        """Pause motion now and record a ``pause`` event (at the latest tick's time)."""
        with self._lock:
            t = self._last_t
        self._pause.set()
        self._record("pause", t, {"source": str(source)})

    def request_resume(self, source: str = "console") -> None:
        """Allow motion again and record a ``resume`` event."""
        with self._lock:
            t = self._last_t
        self._pause.clear()
        self._record("resume", t, {"source": str(source)})

    # -- readers (server, tests, reports) ------------------------------------------------------------
    def events(self) -> list[dict]:
        """Every recorded event in order, each ``{"seq", "t", "wall", "kind", "detail"}`` (copies)."""
        with self._lock:
            return [dict(e, detail=dict(e["detail"])) for e in self._events]

    def ticks(self) -> list[dict]:
        """The recent ticks kept for late subscribers, oldest first (copies)."""
        with self._lock:
            return [dict(x) for x in self._ticks]

    def latest_frame(self) -> Frame | None:
        """The latest accepted frame, or None before the first one."""
        with self._lock:
            return self._frame

    def snapshot(self) -> dict:
        """Everything a page needs on connect: ``ticks``, ``events``, ``paused``, ``frame_seq``."""
        with self._lock:
            return {
                "ticks": [dict(x) for x in self._ticks],
                "events": [dict(e) for e in self._events],
                "paused": self._pause.is_set(),
                "frame_seq": self._frame_seq,
            }

    def subscribe(self) -> Subscription:
        """A new bounded subscription receiving every later tick and event; :meth:`unsubscribe` it."""
        sub = Subscription(self._subscriber_queue)
        with self._lock:
            self._subs.append(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        """Stop delivering to ``sub`` and close it (idempotent)."""
        with self._lock:
            if sub in self._subs:
                self._subs.remove(sub)
        sub.close()

    @property
    def subscriber_count(self) -> int:
        with self._lock:
            return len(self._subs)

"""Failure onsets and takeover times of evaluation trials, from the task's own evaluator.

The onset of a failed trial is its first latched failure event: a task event flag's first time
(``TrialResult.onsets``: ``grasp_missed``, a drop, a fallen bottle, spilled beads, a fruit off the table)
or a safety event (a collision, a joint limit, an over-speed; a latched one is an e-stop, a divergence).
Labels:

``failure``             the trial failed on a task flag or an e-stop; onset = its first event;
``timeout_with_event``  the trial hit the time cap after a failure event; onset = that event;
``timeout_no_event``    the trial hit the time cap with no failure event: no onset (counted separately);
``success``             the trial succeeded (events it recovered from are not onsets).

A trial that failed for another reason (``error: ...``, ``operator_end``) without an event gets its end
time as onset and that reason as cause. Takeovers are labelled the same way: the first takeover's time
and the supervisor's reason.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from teleskill.evaluation.results import TrialResult

LABELS = ("failure", "timeout_with_event", "timeout_no_event", "success")


@dataclass
class Onset:
    """When and why a trial went wrong.

    Attributes:
        label: one of :data:`LABELS`.
        time_s: simulation time of the onset [s] (None for ``success`` and ``timeout_no_event``).
        cause: the event's name (task flag or safety event kind), or the failure reason.
        takeover_s: time of the first takeover [s] (None without one).
        takeover_reason: the supervisor's reason for it.
    """

    label: str
    time_s: float | None
    cause: str
    takeover_s: float | None = None
    takeover_reason: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def failure_events(trial: TrialResult) -> list[tuple[float, str]]:
    """Every timed failure event of a trial, ``(time [s], name)`` sorted by time."""
    out = [(float(t), str(name)) for name, t in (trial.onsets or {}).items() if t is not None and math.isfinite(t)]
    for e in trial.safety_events:
        t = float(e.get("time", math.nan) if e.get("time") is not None else math.nan)
        if math.isfinite(t):
            out.append((t, str(e.get("kind", "safety_event"))))
    return sorted(out)


def trial_onset(trial: TrialResult) -> Onset:
    """The :class:`Onset` of one trial (see the module docstring)."""
    take = next((e for e in trial.events if e.get("kind") == "takeover"), None)
    take_s = float(take["time"]) if take is not None else None
    take_reason = take.get("reason") if take is not None else None
    if trial.success:
        return Onset("success", None, "", take_s, take_reason)
    events = failure_events(trial)
    timeout = trial.failure == "timeout"
    if events:
        t, name = events[0]
        return Onset("timeout_with_event" if timeout else "failure", t, name, take_s, take_reason)
    if timeout:
        return Onset("timeout_no_event", None, "timeout", take_s, take_reason)
    end = float(trial.tick_time[-1]) if trial.tick_time else float(trial.duration_s)
    return Onset("failure", end, str(trial.failure or "unknown"), take_s, take_reason)


def takeover_times(trial: TrialResult) -> list[float]:
    """Times [s] of every takeover of a trial."""
    return [float(e["time"]) for e in trial.events if e.get("kind") == "takeover"]


def onset_table(trials: list[TrialResult]) -> dict:
    """Counts per label and per cause, and the onsets per trial (seed, label, time, cause)."""
    rows = [{"seed": t.seed, **trial_onset(t).to_dict()} for t in trials]
    labels = {lab: sum(r["label"] == lab for r in rows) for lab in LABELS}
    causes: dict[str, int] = {}
    for r in rows:
        if r["label"] in ("failure", "timeout_with_event"):
            causes[r["cause"]] = causes.get(r["cause"], 0) + 1
    return {"labels": labels, "causes": dict(sorted(causes.items(), key=lambda kv: -kv[1])), "trials": rows}

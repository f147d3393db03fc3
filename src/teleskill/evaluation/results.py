"""Result records of the evaluation harness and their JSON form.

A :class:`TrialResult` is one seeded episode (scalars and per-tick traces), an :class:`ArmSummary` the
statistics of one arm (one policy x task x condition), an :class:`EvalResult` both plus the
configuration and software versions. JSON is written atomically; NaN and infinity become ``null``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from teleskill.errors import DataError
from teleskill.jsonio import json_safe


@dataclass
class TrialResult:
    """One seeded evaluation episode.

    Attributes:
        index: trial index i (the seed is ``seed + i``).
        seed: the episode seed (workcell, policy dropout masks, supervisor).
        task: the episode's (sub-)task, ``pouring`` or ``pick_place``.
        start_mode: configuration mode at the start (``forward`` / ``downward``).
        required_mode: the mode the (sub-)task is done in.
        transition_needed: the start mode differs from the required mode.
        transition_ok: the required mode was reached (None when no transition was needed).
        success: task success as judged by the simulator.
        failure: failure reason (None on success): a task flag, a safety event kind, ``timeout``, ``error: ...``.
        diverged: a safety event or a forced (emergency) stop happened.
        safety_events: ``{"kind", "time", "detail"}`` per event (simulation time [s]).
        duration_s: simulated episode duration [s].
        steps: control ticks.
        robot_steps: ticks the policy was in control.
        correction_steps: ticks the (simulated) human was in control.
        takeovers: human take-overs (interventions).
        handbacks: hand-backs to the policy.
        help_requests: help requests raised by the policy.
        mode_sequence: configuration modes visited, in order.
        events: take-over / hand-back / help-request events ``{"time", "kind", "reason"}``.
        tick_time: simulation time at the end of each tick [s], (steps,).
        xi: skill uncertainty per tick (NaN under human control), (steps,).
        xi_hat: normalised uncertainty per tick in [0, 1) (NaN under human control), (steps,).
        speed_factor: applied speed factor per tick (NaN under human control), (steps,).
        tcp_speed: TCP speed resulting from each tick's command [m/s], (steps - 1,).
        actor: ``robot`` / ``correction`` per tick, (steps,).
        wall_s: wall-clock time of the trial [s].
        onsets: the task evaluator's failure events -> simulation time [s] each first latched.
        decisions: per skill decision: ``time`` [s], ``xi_hat``, ``score`` and every uncertainty measure.
    """

    index: int
    seed: int
    task: str
    start_mode: str
    required_mode: str
    transition_needed: bool
    transition_ok: bool | None
    success: bool
    failure: str | None
    diverged: bool
    safety_events: list[dict]
    duration_s: float
    steps: int
    robot_steps: int
    correction_steps: int
    takeovers: int
    handbacks: int
    help_requests: int
    mode_sequence: list[str]
    events: list[dict]
    tick_time: list[float]
    xi: list[float]
    xi_hat: list[float]
    speed_factor: list[float]
    tcp_speed: list[float]
    actor: list[str]
    wall_s: float = 0.0
    onsets: dict[str, float] = field(default_factory=dict)
    decisions: list[dict] = field(default_factory=list)

    def outcome(self) -> tuple:
        """The seed-determined outcome (no wall time): equal for two runs of the same seed."""
        return (self.seed, self.task, self.success, self.failure, self.steps, self.takeovers, self.help_requests,
                tuple(self.mode_sequence), tuple(e["kind"] for e in self.safety_events))


@dataclass
class ArmSummary:
    """Statistics over the trials of one arm.

    Attributes:
        trials: number of trials n.
        successes: number of successes k.
        success_rate: k / n.
        success_ci95: Wilson 95 % interval of the success rate.
        failure_taxonomy: failure reason -> count (successes left out).
        safety_events_per_trial: mean number of safety events per trial.
        safety_event_kinds: safety event kind -> count.
        divergences: trials with a safety event or a forced stop.
        takeovers_per_trial: mean interventions per trial.
        help_requests_per_trial: mean help requests per trial.
        transitions_needed: trials whose start mode differs from the required mode.
        transitions_ok: of those, trials that reached the required mode.
        transition_rate: transitions_ok / transitions_needed (NaN when none was needed).
        transition_ci95: Wilson 95 % interval of the transition rate.
        median_duration_s: median simulated episode duration [s].
        high_uncertainty: how "high uncertainty" ticks were chosen (``rule``, ``threshold``).
        speed_ratio_high_low: median TCP speed at high-uncertainty robot ticks / at the other robot ticks.
        slowdown: ``1 - speed_ratio_high_low``.
        median_speed_factor: median applied speed factor over robot ticks.
        median_xi_hat: median xi_hat over robot ticks.
    """

    trials: int
    successes: int
    success_rate: float
    success_ci95: tuple[float, float]
    failure_taxonomy: dict[str, int]
    safety_events_per_trial: float
    safety_event_kinds: dict[str, int]
    divergences: int
    takeovers_per_trial: float
    help_requests_per_trial: float
    transitions_needed: int
    transitions_ok: int
    transition_rate: float
    transition_ci95: tuple[float, float]
    median_duration_s: float
    high_uncertainty: dict[str, Any]
    speed_ratio_high_low: float
    slowdown: float
    median_speed_factor: float
    median_xi_hat: float


@dataclass
class EvalResult:
    """One ``teleskill eval`` run: configuration, software, per-trial records and the summary.

    Attributes:
        config: the :class:`teleskill.evaluation.harness.EvalConfig` as a dict.
        software: versions (:func:`software_info`).
        trials: per-trial records, ordered by index.
        summary: the arm's statistics.
        wall_s: wall-clock time of all trials [s].
        trials_per_minute: trials / wall minutes.
        videos: written video files (name -> path) and whether the re-run reproduced the trial.
        retries: trials re-run because their worker process (or cluster node) died.
    """

    config: dict[str, Any]
    software: dict[str, str]
    trials: list[TrialResult]
    summary: ArmSummary
    wall_s: float
    trials_per_minute: float
    videos: dict[str, Any] = field(default_factory=dict)
    retries: int = 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EvalResult:
        """Inverse of :meth:`to_dict` (after a JSON round trip; ``null`` traces values become NaN)."""
        trials = []
        for t in d["trials"]:
            t = dict(t)
            for k in ("tick_time", "xi", "xi_hat", "speed_factor", "tcp_speed"):
                t[k] = [math.nan if v is None else float(v) for v in t[k]]
            t["decisions"] = [{k: math.nan if v is None else v for k, v in dec.items()} for dec in t.get("decisions", [])]
            trials.append(TrialResult(**t))
        s = dict(d["summary"])
        for k in ("success_ci95", "transition_ci95"):
            s[k] = tuple(s[k])
        for k in ("transition_rate", "speed_ratio_high_low", "slowdown", "median_speed_factor", "median_xi_hat",
                  "median_duration_s"):
            s[k] = math.nan if s[k] is None else float(s[k])
        return cls(config=d["config"], software=d["software"], trials=trials, summary=ArmSummary(**s),
                   wall_s=d["wall_s"], trials_per_minute=d["trials_per_minute"], videos=d.get("videos", {}),
                   retries=int(d.get("retries", 0)))


def software_info() -> dict[str, str]:
    """teleskill, Python, numpy, torch and mujoco versions (those importable) and the platform."""
    import importlib.metadata as md

    from teleskill import __version__

    out = {"teleskill": __version__, "python": platform.python_version(), "platform": platform.platform()}
    for name in ("numpy", "torch", "mujoco"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "not installed"
    return out


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as JSON atomically (temporary file, then rename); NaN/inf become null."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(json_safe(data), f, indent=1, allow_nan=False)
    os.replace(tmp, p)
    return p


def read_json(path: str | Path) -> Any:
    """Read a JSON result file.

    Raises:
        DataError: the file is missing or not valid JSON (delete it and re-run the part that wrote it).
    """
    p = Path(path)
    try:
        return json.loads(p.read_text())
    except FileNotFoundError as e:
        raise DataError(f"{p} does not exist; run the evaluation that writes it first") from e
    except json.JSONDecodeError as e:
        raise DataError(f"{p} is not valid JSON ({e}); delete it and re-run the part that wrote it") from e


def read_trials(paths: list[str | Path]) -> list[TrialResult]:
    """The trials of several ``results.json`` files (``teleskill eval``), in order.

    Raises:
        DataError: a file is missing or not valid JSON.
    """
    return [t for p in paths for t in EvalResult.from_dict(read_json(p)).trials]

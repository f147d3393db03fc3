"""How much the simulated supervisor helps: a mistake-making demonstrator as a stand-in autonomous driver.

The driver is a :class:`ScriptedOperator` that makes one mistake per episode (``mistake_rate``); the
supervisor (when enabled) watches, takes over through its own device and hands back. Both drive the
same :class:`teleskill.teleop.session.TeleopSession` tick, so everything passes through the teleop step.
After a hand-back the driver resumes from the current state without its mistake (back on track).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

from teleskill.operator.human_factors import HumanFactors


@dataclass
class SupervisedOutcome:
    """One episode of the study.

    Attributes:
        seed: episode seed.
        success: task success at the end.
        safety_events: safety events the simulator raised.
        failure: the evaluator's failure flag, or None.
        takeovers: (time [s], reason) of each take-over.
        mistake: the driver's mistake kind, or None.
        sim_time_s: simulated duration [s].
    """

    seed: int
    success: bool
    safety_events: int
    failure: str | None
    takeovers: list[tuple[float, str]] = field(default_factory=list)
    mistake: str | None = None
    sim_time_s: float = 0.0


def run_supervised_episode(task: str, seed: int, supervise: bool, mistake_rate: float = 1.0,
                           dynamic: bool = False, max_episode_s: float = 30.0, workcell=None) -> SupervisedOutcome:
    """Run one episode of the mistake-making driver, with or without the supervisor.

    Args:
        task: ``pouring``, ``pick_place`` or ``multi_skill``.
        seed: episode seed (scene and mistake).
        supervise: enable the supervisor.
        mistake_rate: the driver's mistake probability per episode.
        dynamic: moving-object disturbances.
        max_episode_s: simulated time cap [s].
        workcell: reuse this workcell (built when None).
    """
    from teleskill.operator.demonstrator import ScriptedOperator
    from teleskill.operator.supervisor import Supervisor
    from teleskill.sim import make_workcell
    from teleskill.teleop.session import SessionConfig, TeleopSession

    wc = workcell if workcell is not None else make_workcell(task, seed=seed, dynamic=dynamic)
    driver = ScriptedOperator(wc, task, HumanFactors(mistake_rate=mistake_rate), seed)
    sup = Supervisor(wc, HumanFactors(), task=task, seed=seed) if supervise else None
    session = TeleopSession(wc.robot, driver, None, None, task, SessionConfig(status_line=False))
    wc.reset(seed)
    driver.reset(seed)
    if sup is not None:
        sup.reset(seed)
    session.step.reset()
    mistake = driver.log.mistake
    t0 = wc.time
    in_control = False
    while wc.time - t0 < max_episode_s and not wc.robot.estopped:
        now = wc.robot.state().timestamp
        active = driver
        if sup is not None:
            dec = sup.update(now)
            if in_control and not dec.takeover:
                driver.resume(now, holding=sup.holding(), grip_closed=sup.gripper_closed())
            in_control = dec.takeover
            active = sup.device if dec.takeover else driver
        res = session.tick(active.read(now))
        if res.event in ("save", "discard"):
            break
    wc.robot.stop()
    status = wc.evaluate()
    takeovers = [(e.time, e.reason) for e in (sup.events if sup else []) if e.kind == "takeover"]
    return SupervisedOutcome(seed, bool(status.success), len(wc.safety_events), status.failure, takeovers,
                             mistake.kind if mistake else None, wc.time - t0)


def mistake_study(task: str, episodes: int, seed: int = 0, mistake_rate: float = 1.0,
                  dynamic: bool = False) -> dict:
    """Failure and safety-event rates without and with the supervisor on the same seeded episodes.

    Returns:
        ``{"unsupervised": {...}, "supervised": {...}}`` with ``failure_rate``, ``safety_event_rate``,
        ``takeovers_per_episode`` and the per-episode outcomes (JSON-friendly).
    """
    from teleskill.sim import make_workcell

    wc = make_workcell(task, seed=seed, dynamic=dynamic)
    out: dict = {}
    for supervise in (False, True):
        t = time.perf_counter()
        runs = [run_supervised_episode(task, seed + i, supervise, mistake_rate, dynamic, workcell=wc)
                for i in range(episodes)]
        n = max(len(runs), 1)
        out["supervised" if supervise else "unsupervised"] = {
            "failure_rate": sum(not r.success for r in runs) / n,
            "safety_event_rate": sum(r.safety_events > 0 for r in runs) / n,
            "takeovers_per_episode": sum(len(r.takeovers) for r in runs) / n,
            "wall_s": time.perf_counter() - t,
            "episodes": [dataclasses.asdict(r) for r in runs],
        }
    return out

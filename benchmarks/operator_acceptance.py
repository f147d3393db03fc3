"""Issue 6 acceptance figures of the simulated operator: demonstrator and supervisor rates per task.

1. ``demos``: ``--episodes`` seeded scripted demonstrations per task (seeds ``--seed`` ..), static and with
   dynamic disturbances, through the ``teleskill collect`` episode runner with nothing recorded; figures = success rate and safety-event rate (episodes with
   at least one safety event). Acceptance: success >= 0.95 static, >= 0.90 dynamic, no safety event.
2. ``mistakes``: ``--study-episodes`` seeded episodes per task of a driver that makes one mistake per
   episode (``mistake_rate`` 1), without and with the simulated supervisor (the same seeds);
   figures = failure rate, safety-event rate and take-overs per episode of both.

Episodes run in ``--workers`` spawned processes (one workcell each). Run:
``.venv/bin/python benchmarks/operator_acceptance.py [--episodes 100 --study-episodes 30]``; the last
line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor

_WORKCELLS: dict = {}


def _workcell(task: str, dynamic: bool):
    from teleskill.sim import make_workcell

    key = (task, dynamic)
    if key not in _WORKCELLS:
        _WORKCELLS[key] = make_workcell(task, seed=0, dynamic=dynamic)
    return _WORKCELLS[key]


def _demo(args: tuple[str, int, bool]) -> tuple[bool, int]:
    from teleskill.operator.collect import CollectConfig, EpisodeRunner

    task, seed, dynamic = args
    key = ("demo", task, dynamic)
    if key not in _WORKCELLS:  # the collect path exactly (teleskill collect), without a repository
        _WORKCELLS[key] = EpisodeRunner(CollectConfig(task=task, dynamic=dynamic), None)
    ep = _WORKCELLS[key].run(seed)
    return ep.success, ep.safety_events


def _study(args: tuple[str, int, bool]) -> tuple[bool, int, int]:
    from teleskill.operator.mistake_study import run_supervised_episode

    task, seed, supervise = args
    out = run_supervised_episode(task, seed, supervise, mistake_rate=1.0, workcell=_workcell(task, False))
    return out.success, out.safety_events, len(out.takeovers)


def _init() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100, help="demonstrations per task and scene kind")
    ap.add_argument("--study-episodes", type=int, default=30, help="mistake-study episodes per task and arm")
    ap.add_argument("--seed", type=int, default=1000, help="first demonstration seed")
    ap.add_argument("--study-seed", type=int, default=0, help="first mistake-study seed")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tasks", nargs="+", default=["pouring", "pick_place"])
    a = ap.parse_args()
    figures: dict = {}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.workers, mp_context=mp.get_context("spawn"), initializer=_init) as pool:
        for task in a.tasks:
            for dynamic in (False, True):
                res = list(pool.map(_demo, [(task, a.seed + i, dynamic) for i in range(a.episodes)]))
                n = max(len(res), 1)
                figures[f"{task}_{'dynamic' if dynamic else 'static'}"] = {
                    "episodes": len(res), "success_rate": sum(s for s, _ in res) / n,
                    "safety_event_rate": sum(e > 0 for _, e in res) / n}
                print(task, "dynamic" if dynamic else "static", figures[f"{task}_{'dynamic' if dynamic else 'static'}"],
                      flush=True)
            for supervise in (False, True):
                res = list(pool.map(_study, [(task, a.study_seed + i, supervise) for i in range(a.study_episodes)]))
                n = max(len(res), 1)
                key = f"{task}_mistakes_{'supervised' if supervise else 'unsupervised'}"
                figures[key] = {"episodes": len(res), "failure_rate": sum(not s for s, _, _ in res) / n,
                                "safety_event_rate": sum(e > 0 for _, e, _ in res) / n,
                                "takeovers_per_episode": sum(k for _, _, k in res) / n}
                print(key, figures[key], flush=True)
    figures["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()

"""Evaluation throughput: trials per minute of `teleskill eval` on the local and the Ray backend, same work.

Demo size = the ``demo`` training preset's HSN (64x64 conv encoder, 128-wide heads; untrained weights, so
every trial runs to the time cap: the slowest case), K = 64 MC-dropout passes, 96x96 policy camera.
Each backend runs the same seeded trials (``eval``'s worker, through :func:`teleskill.parallel.run_trials`)
with the same number of workers; trials per minute count the workers' start (spawned processes or Ray
actors building workcell + policy) but not the start of the Ray runtime itself (on a cluster it is
already running; its start is printed separately). The local backend runs first, before Ray starts, so
Ray's idle daemons do not slow it down. Each trial's CPU time is measured in its worker too: on a shared
machine it is the per-trial cost to extrapolate from (docs/cluster.md), where wall time is not.

Usage: ``python benchmarks/evaluation_throughput.py [--task pick_place] [--trials 8] [--workers 2]
[--max-duration 10] [--backends local,ray]``. Last line: one JSON object (``ray_overhead`` = 1 - ray / local
trials per minute; target <= 0.15 at 2 workers).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np


class CpuTimed:
    """An ``eval`` worker that also reports each trial's CPU time [s] (robust to other load on the machine)."""

    def __init__(self, config, policy: str) -> None:
        from teleskill.evaluation.harness import EvalWorker

        self.inner = EvalWorker(config, policy)

    def run(self, index: int):
        t0 = time.process_time()
        trial = self.inner.run(index)
        return trial, time.process_time() - t0

    def close(self) -> None:
        self.inner.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="pick_place")
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-duration", type=float, default=10.0)
    ap.add_argument("--supervisor", action="store_true")
    ap.add_argument("--backends", default="local,ray", help="comma separated: local, ray")
    args = ap.parse_args()

    import torch

    from teleskill.evaluation.harness import EvalConfig
    from teleskill.inference.config import InferenceConfig
    from teleskill.parallel import WorkerSpec, make_backend, run_trials
    from teleskill.skills.checkpoint import save_checkpoint
    from teleskill.skills.config import demo_config
    from teleskill.skills.hsn import HSN

    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    out: dict = {"task": args.task, "trials": args.trials, "workers": args.workers,
                 "max_duration_s": args.max_duration, "supervisor": args.supervisor, "load_average_1min_before":
                 os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        torch.manual_seed(0)
        model = HSN(demo_config().model)
        std = np.ones(9)
        std[:3] = 0.05
        model.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), std)
        ckpt = str(save_checkpoint(Path(tmp) / "demo", model.eval()))
        cfg = EvalConfig(policy=ckpt, task=args.task, trials=args.trials, workers=args.workers,
                         max_duration_s=args.max_duration, inference=InferenceConfig(k=64),
                         supervisor=args.supervisor, progress=False)
        outcomes = {}
        for backend in backends:
            if backend == "ray":
                import ray

                t0 = time.perf_counter()
                ray.init(num_cpus=args.workers, include_dashboard=False, logging_level="ERROR")
                out["ray_runtime_start_s"] = time.perf_counter() - t0
            run = run_trials(list(range(args.trials)), WorkerSpec(CpuTimed, (cfg,), {"policy": ckpt}),
                             make_backend(backend, args.workers), progress=False)
            trials = [t for t, _ in run.results]
            cpu = [c for _, c in run.results]
            sim_s = sum(t.duration_s for t in trials)
            trial_wall = float(np.mean([t.wall_s for t in trials]))
            out[backend] = {"trials_per_minute": 60.0 * len(trials) / run.wall_s, "wall_s": run.wall_s,
                            "mean_trial_wall_s": trial_wall, "mean_trial_cpu_s": float(np.mean(cpu)),
                            "cpu_s_per_sim_s": float(np.sum(cpu) / sim_s), "sim_s_per_wall_s": sim_s / run.wall_s,
                            "retries": run.retries}
            outcomes[backend] = [t.outcome() for t in trials]
            print(f"{backend}: {args.trials} {args.task} trials of {args.max_duration:g} s with {args.workers} "
                  f"workers: {out[backend]['trials_per_minute']:.2f} trials/min (worker start included), "
                  f"{trial_wall:.1f} s wall and {np.mean(cpu):.1f} s CPU per trial")
    out["load_average_1min_after"] = os.getloadavg()[0]
    if "local" in out and "ray" in out:
        out["ray_overhead"] = 1.0 - out["ray"]["trials_per_minute"] / out["local"]["trials_per_minute"]
        out["same_outcomes"] = outcomes["local"] == outcomes["ray"]
        print(f"ray overhead: {100 * out['ray_overhead']:.1f} % of local trials/min (target <= 15 %); "
              f"Ray runtime start {out['ray_runtime_start_s']:.1f} s (not counted); same outcomes: "
              f"{out['same_outcomes']}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()

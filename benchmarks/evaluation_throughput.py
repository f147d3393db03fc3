"""Evaluation throughput: trials per minute of `teleskill eval` with parallel workers at demo size.

Demo size = the ``demo`` training preset's HSN (64x64 conv encoder, 128-wide heads; untrained weights, so
every trial runs to the time cap: the slowest case), K = 64 MC-dropout passes, 96x96 policy camera.
Usage: ``python benchmarks/evaluation_throughput.py [--task pick_place] [--trials 4] [--workers 2]
[--max-duration 10]``. Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="pick_place")
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-duration", type=float, default=10.0)
    ap.add_argument("--supervisor", action="store_true")
    args = ap.parse_args()

    import torch

    from teleskill.evaluation.harness import EvalConfig, evaluate
    from teleskill.skills.checkpoint import save_checkpoint
    from teleskill.skills.config import demo_config
    from teleskill.skills.hsn import HSN

    with tempfile.TemporaryDirectory() as tmp:
        torch.manual_seed(0)
        model = HSN(demo_config().model)
        std = np.ones(9)
        std[:3] = 0.05
        model.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), std)
        ckpt = save_checkpoint(Path(tmp) / "demo", model.eval())
        cfg = EvalConfig(policy=str(ckpt), task=args.task, trials=args.trials, workers=args.workers,
                         max_duration_s=args.max_duration, inference=["k=64"], supervisor=args.supervisor,
                         progress=False)
        t0 = time.perf_counter()
        res = evaluate(cfg, None)
        wall = time.perf_counter() - t0
    sim_s = sum(t.duration_s for t in res.trials)
    out = {"task": args.task, "trials": args.trials, "workers": args.workers, "max_duration_s": args.max_duration,
           "supervisor": args.supervisor, "trials_per_minute": res.trials_per_minute,
           "wall_s_including_worker_start": wall, "sim_s_per_wall_s": sim_s / res.wall_s,
           "mean_trial_wall_s": float(np.mean([t.wall_s for t in res.trials]))}
    print(f"{args.trials} {args.task} trials of {args.max_duration:g} s with {args.workers} workers: "
          f"{res.trials_per_minute:.2f} trials/min, {out['sim_s_per_wall_s']:.2f} sim s per wall s")
    print(json.dumps(out))


if __name__ == "__main__":
    main()

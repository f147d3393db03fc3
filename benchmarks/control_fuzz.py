"""The issue-19 fuzz at full size: 100k fuzzed samples through the action executor and 100k through the
teleop step (NaN/inf/zero/huge/non-unit inputs), every goal re-measured with ``pose_angles``; the
invariants are those of ``tests/test_fuzz_control.py`` (which runs 6000 per path in the suite).

    .venv/bin/python benchmarks/control_fuzz.py [--n 100000] [--seed 19]

Any violated invariant raises (AssertionError naming the sample); the last line is a JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_fuzz_control import run_executor_fuzz, run_teleop_fuzz  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=19)
    args = ap.parse_args()
    res = {}
    for name, fn, seed in (("executor", run_executor_fuzz, args.seed), ("teleop_step", run_teleop_fuzz, args.seed + 1)):
        t0 = time.perf_counter()
        counts = fn(args.n, seed)
        wall = time.perf_counter() - t0
        res[name] = {**counts, "seed": seed, "wall_s": round(wall, 2), "us_per_sample": round(1e6 * wall / args.n, 1)}
        print(f"{name}: {counts} in {wall:.1f} s ({1e6 * wall / args.n:.0f} us/sample), all invariants held")
    print(json.dumps(res))


if __name__ == "__main__":
    main()

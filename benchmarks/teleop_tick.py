"""Time one full teleop step (frames + constraints + IK + command) on realistic controller samples.

Samples: the robot sits at the forward or downward base pose plus uniform ±5 deg joint noise; the
controller reports a velocity of up to 0.08 m/s per axis and an orientation within ±10 deg of the
TCP's, with the dead man held. Prints human-readable lines, then one JSON object as the last line.

Each sample is timed ``--repeats`` times: ``p50_us``/``p99_us`` are over the first pass (what a loop
sees, including preemption by other processes); ``p99_best_us`` uses each sample's fastest pass, the
step's own cost on an idle core.

Usage: ``.venv/bin/python benchmarks/teleop_tick.py [--n 20000] [--seed 0]``
"""

from __future__ import annotations

import argparse
import gc
import json
import time

import numpy as np

from teleskill.constraints import mode_base_joints
from teleskill.devices.base import ControllerSample
from teleskill.geometry.rotations import axis_angle_to_quat, matrix_to_quat, quat_mul
from teleskill.robots.base import RobotState
from teleskill.teleop.step import TeleopConfig, TeleopStep


def make_cases(step: TeleopStep, n: int, seed: int) -> list[tuple[ControllerSample, RobotState]]:
    rng = np.random.default_rng(seed)
    model = step.executor.model
    cal = step.calibration
    cases = []
    for i in range(n):
        mode = ("forward", "downward")[i % 2]
        q = mode_base_joints(mode) + np.radians(rng.uniform(-5.0, 5.0, 6))
        T = model.fk(q)
        tcp_quat = matrix_to_quat(T[:3, :3])
        state = RobotState(
            q=q, tcp_pos=T[:3, 3], tcp_quat=tcp_quat, gripper=1.0, mode=mode, timestamp=float(i)
        )
        target = quat_mul(axis_angle_to_quat(np.radians(rng.uniform(-10.0, 10.0, 3))), tcp_quat)
        sample = ControllerSample(
            timestamp=float(i),
            linear_velocity=cal.from_robot_velocity(rng.uniform(-0.08, 0.08, 3)),
            orientation=cal.from_robot_orientation(target),
            trigger=1.0,
        )
        cases.append((sample, state))
    return cases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000, help="number of samples")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="timed passes over the samples")
    args = parser.parse_args()

    step = TeleopStep(TeleopConfig())
    cases = make_cases(step, args.n, args.seed)
    for sample, state in cases[:200]:  # warm-up
        step.step(sample, state, state.timestamp)
    times = np.empty((max(1, args.repeats), len(cases)))
    holds: dict[str, int] = {}
    gc.disable()
    try:
        for r in range(times.shape[0]):
            for k, (sample, state) in enumerate(cases):
                t0 = time.perf_counter()
                out = step.step(sample, state, state.timestamp)
                times[r, k] = time.perf_counter() - t0
                if r == 0 and out.hold_reason is not None:
                    holds[out.hold_reason] = holds.get(out.hold_reason, 0) + 1
    finally:
        gc.enable()
    us = times[0] * 1e6
    best = times.min(axis=0) * 1e6
    result = {
        "n": len(cases),
        "p50_us": round(float(np.percentile(us, 50)), 2),
        "p90_us": round(float(np.percentile(us, 90)), 2),
        "p99_us": round(float(np.percentile(us, 99)), 2),
        "max_us": round(float(us.max()), 2),
        "p50_best_us": round(float(np.percentile(best, 50)), 2),
        "p99_best_us": round(float(np.percentile(best, 99)), 2),
        "engaged_fraction": round(1.0 - sum(holds.values()) / len(cases), 4),
        "holds": holds,
        "target_p99_us": 200.0,
    }
    print(f"teleop step over {result['n']} samples (forward + downward, dead man held)")
    print(
        f"  p50 {result['p50_us']} us   p90 {result['p90_us']} us   p99 {result['p99_us']} us   max {result['max_us']} us"
    )
    print(
        f"  fastest of {times.shape[0]} passes per sample: p50 {result['p50_best_us']} us   p99 {result['p99_best_us']} us"
    )
    print(f"  engaged {result['engaged_fraction'] * 100:.1f} %   holds {holds}")
    print(f"  target p99 <= 200 us: {'met' if result['p99_us'] <= 200.0 else 'NOT met'}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()

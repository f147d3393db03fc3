"""Simulator speed: physics real-time factor per task (arm holding, beads in the bottle; and a scripted
pour for pouring) and observation render fps at 128x128, 224x224 and 640x480 (rear camera, full scene).

Run: ``.venv/bin/python benchmarks/sim_speed.py``. Last line: one JSON object.
"""

from __future__ import annotations

import json
import time

import numpy as np

from teleskill.sim import make_workcell
from teleskill.sim.cartesian import R_FORWARD, move_tcp, rot_x, wait


def physics_rtf(task: str, seconds: float = 3.0) -> float:
    wc = make_workcell(task, seed=0)
    n = round(seconds / wc.robot.control_period_s)
    t = time.perf_counter()
    for k in range(n):
        wc.robot.speed_j(np.full(6, 0.05 * np.sin(k / 10)), accel=2.0)
        wc.robot.sync()
    rtf = seconds / (time.perf_counter() - t)
    wc.close()
    return rtf


def pour_rtf() -> tuple[float, float]:
    """Real-time factor of a whole scripted pour (beads flowing) and its bead fraction in the cup."""
    wc = make_workcell("pouring", seed=3)
    r = wc.robot
    t = time.perf_counter()
    pb, _ = wc.object_poses()["bottle"]
    pc, _ = wc.object_poses()["cup"]
    gh = wc.task_info()["grasp_height"]
    move_tcp(r, [pb[0] - 0.1, pb[1], gh], R_FORWARD)
    move_tcp(r, [pb[0], pb[1], gh], R_FORWARD, max_speed=0.08)
    r.set_gripper(0.0)
    wait(r, 1.0)
    move_tcp(r, [pb[0], pb[1], gh + 0.1], R_FORWARD, max_speed=0.1)
    phi = np.radians(135)
    goal = [pc[0], pc[1] - (wc.task_info()["bottle_height"] - gh) * np.sin(phi), 0.185]
    move_tcp(r, goal, R_FORWARD, max_speed=0.1)
    for k in range(1, 7):
        move_tcp(r, goal, rot_x(-phi * k / 6) @ R_FORWARD, max_ang_speed=0.8)
    wait(r, 2.0)
    rtf = wc.time / (time.perf_counter() - t)
    frac = wc.evaluate().beads_in_cup
    wc.close()
    return rtf, frac


def render_fps(height: int, width: int, frames: int = 60) -> float:
    wc = make_workcell("pouring", seed=0)
    wc.render("rear", height, width)
    t = time.perf_counter()
    for _ in range(frames):
        wc.render("rear", height, width)
    fps = frames / (time.perf_counter() - t)
    wc.close()
    return fps


def main() -> None:
    result: dict[str, float] = {}
    for task in ("pouring", "pick_place"):
        result[f"rtf_{task}_hold"] = round(physics_rtf(task), 2)
        print(f"physics real-time factor, {task} (arm moving slowly, objects at rest): {result[f'rtf_{task}_hold']}x")
    rtf, frac = pour_rtf()
    result["rtf_pouring_scripted_pour"] = round(rtf, 2)
    result["pour_beads_in_cup"] = round(frac, 3)
    print(f"physics real-time factor, scripted pour with beads flowing: {rtf:.2f}x (beads in cup {frac:.2f})")
    for h, w in ((128, 128), (224, 224), (480, 640)):
        key = f"render_fps_{w}x{h}"
        result[key] = round(render_fps(h, w), 1)
        print(f"render fps rear camera {w}x{h}: {result[key]}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()

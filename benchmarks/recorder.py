"""Recorder overhead per step at 640x480 (one and two cameras) and SkillDataset loader throughput.

The recorder is paced at the control rate (30 Hz) as in the teleop loop, with camera-like frames
(gradient, moving object, sensor noise); the time of ``EpisodeWriter.append`` is what the control loop
pays. Usage: ``.venv/bin/python benchmarks/recorder.py [--steps 150]``. Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from teleskill.data import Repository
from teleskill.data.recorder import RecorderConfig
from teleskill.data.synthetic import synthetic_image, synthetic_steps


def recorder(root: Path, cameras: tuple[str, ...], steps: int, hz: float, noise: int,
             config: RecorderConfig) -> dict:
    repo = Repository(root, recorder=config)
    rng = np.random.default_rng(0)
    frames = [synthetic_image(t, 480, 640, noise=noise, rng=rng) for t in range(30)]
    times = []
    with repo.begin_episode("pouring", "teleop", control_hz=hz) as w:
        t_next = time.perf_counter()
        for t, s in enumerate(synthetic_steps(steps, cameras=(), hz=hz)):
            s.images = {c: frames[(t + 5 * i) % len(frames)] for i, c in enumerate(cameras)}
            t0 = time.perf_counter()
            w.append(s)
            times.append(time.perf_counter() - t0)
            t_next += 1.0 / hz
            time.sleep(max(0.0, t_next - time.perf_counter()))
        t0 = time.perf_counter()
        eid = w.save(True)
        save_s = time.perf_counter() - t0
        backlog, raw, pending = w.max_backlog, w.raw_frames, w.max_pending_bytes
    ms = np.array(times) * 1e3
    row = repo.row(eid)
    return {"mean_ms": float(ms.mean()), "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max()),
            "save_s": save_s, "max_backlog_steps": backlog, "raw_frame_fraction": raw / (steps * len(cameras)),
            "max_pending_mib": pending / 2**20,
            "bytes_per_frame": row.file_size / (steps * len(cameras)), "compression_ratio":
            row.file_size / (steps * len(cameras) * 480 * 640 * 3)}


def loader(root: Path, episodes: int, steps: int) -> dict:
    import torch

    from teleskill.data.dataset import SkillDataset

    repo = Repository(root)
    for e in range(episodes):
        with repo.begin_episode("pouring", "teleop") as w:
            for s in synthetic_steps(steps, cameras=("rear",), height=240, width=320, seed=e):
                w.append(s)
            w.save(True)
    t0 = time.perf_counter()
    SkillDataset(repo, image_size=(64, 64), cache_dir=root / "cache")
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ds = SkillDataset(repo, image_size=(64, 64), cache_dir=root / "cache")
    cached_build_s = time.perf_counter() - t0
    dl = torch.utils.data.DataLoader(ds, batch_size=64, shuffle=True, num_workers=0)
    n = 0
    t0 = time.perf_counter()
    for _ in range(2):
        for batch in dl:
            n += len(batch["t"])
    return {"samples_per_s": n / (time.perf_counter() - t0), "first_build_s": build_s,
            "cached_build_s": cached_build_s, "cache_hits": ds.cache_hits, "samples": len(ds)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--hz", type=float, default=30.0)
    ap.add_argument("--noise", type=int, default=6, help="sensor noise amplitude of the frames (0..255)")
    ap.add_argument("--gzip-threads", type=int, default=RecorderConfig.gzip_threads, help="recorder gzip threads")
    ap.add_argument("--nice", type=int, default=RecorderConfig.gzip_nice, help="niceness of the gzip threads")
    args = ap.parse_args()
    config = RecorderConfig(gzip_threads=args.gzip_threads, gzip_nice=args.nice)
    out: dict = {"gzip_threads": args.gzip_threads, "gzip_nice": args.nice}
    with tempfile.TemporaryDirectory() as d:
        for cams in (("rear",), ("rear", "front")):
            r = recorder(Path(d) / f"rec{len(cams)}", cams, args.steps, args.hz, args.noise, config)
            out[f"recorder_{len(cams)}cam_640x480"] = r
            print(f"{len(cams)} camera(s) 640x480 at {args.hz:g} Hz: append mean {r['mean_ms']:.3f} ms, "
                  f"p99 {r['p99_ms']:.3f} ms, max {r['max_ms']:.2f} ms; save {r['save_s']:.2f} s; "
                  f"backlog {r['max_backlog_steps']} steps, {r['max_pending_mib']:.0f} MiB; "
                  f"{r['raw_frame_fraction']:.0%} frames stored raw; {r['compression_ratio']:.2f} of raw size")
        lo = loader(Path(d) / "loader", 4, 150)
        out["loader"] = lo
        print(f"loader: {lo['samples_per_s']:.0f} samples/s at 64x64 batch 64; first build {lo['first_build_s']:.2f} s, "
              f"cached {lo['cached_build_s']:.3f} s")
    with open("/proc/loadavg") as f:
        out["loadavg"] = f.read().split()[0]
    print(json.dumps(out))


if __name__ == "__main__":
    main()

"""Latency of one conservative skill decision and of batched vs sequential MC-dropout passes (CPU).

A skill decision = encode the image once + K MC-dropout passes of the prior + uncertainty + blend +
decode, with every uncertainty measure on (the K sampled skills decoded in one batched pass, RND
novelty and the state kNN over 50 000 states included; ``ConservativeSkillPolicy.act`` on a skill boundary). ``measures_ms`` times each
measure alone on the same K passes. "Sequential" runs the K prior passes one
at a time with ``prior_mc(k=1)``, as a naive implementation would. Figures are medians [ms] over
``--repeats`` runs (min and p90 of the decision too: other processes on a shared CPU inflate the
tail), 2 torch threads, untrained weights (latency does not depend on training).

Run: ``.venv/bin/python benchmarks/inference_latency.py``; the last line is one JSON object.
Targets on the 2-core CPU: one decision <= 30 ms (conv 64x64) and batched >= 10x faster than sequential.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np
import torch

from teleskill.inference import ConservativeSkillPolicy, InferenceConfig
from teleskill.inference import measures as ms
from teleskill.inference.novelty import RND
from teleskill.inference.state_novelty import StateKNN
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN


def timed_ms(fn, repeats: int, warmup: int = 3) -> list[float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return times


def median_ms(fn, repeats: int) -> float:
    return statistics.median(timed_ms(fn, repeats))


def bench(name: str, cfg: HSNConfig, k: int, repeats: int) -> dict[str, float | str]:
    torch.manual_seed(0)
    model = HSN(cfg).eval()
    policy = ConservativeSkillPolicy(model, InferenceConfig(k=k))
    policy.rnd = RND(model.feature_dim + 16).eval()  # every measure on, novelty included
    h, w = cfg.image_size
    rng = np.random.default_rng(0)
    # the size StateKNNConfig keeps at most, with units: all three state kNN measures on
    policy.state_knn = StateKNN(rng.normal(size=(50_000, 16)), k=5, scales=(1.0, 0.1))
    image = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    state = rng.normal(0, 0.3, size=16)

    def decision() -> None:
        policy.reset()
        policy.act(image, state)

    img_t = torch.from_numpy(image).permute(2, 0, 1)[None]
    st_raw = torch.as_tensor(state, dtype=torch.float32)[None]
    st = model.prior_state(st_raw)  # the prior's input: + the previous action with a history
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        feat = model.encode_image(img_t)

    def prior_batched() -> None:
        with torch.no_grad():
            model.prior_mc(feat, st, k, generator=gen)

    def prior_sequential() -> None:
        with torch.no_grad():
            for _ in range(k):
                model.prior_mc(feat, st, 1, generator=gen)

    def decision_sequential() -> None:
        with torch.no_grad():
            f = model.encode_image(img_t)
            mus, lss = zip(*(model.prior_mc(f, st, 1, generator=gen) for _ in range(k)), strict=True)
            z = torch.cat(mus).mean(0)
            model.normalizer.denormalize_actions(model.decode(z, f if cfg.decoder_closed_loop else None))

    def encode() -> None:
        with torch.no_grad():
            model.encode_image(img_t)

    with torch.no_grad():
        mu, ls = (x[:, 0] for x in model.prior_mc(feat, st, k, generator=gen))
        mu_np, ls_np = mu.double().numpy(), ls.double().numpy()
        closed = bool(cfg.decoder_closed_loop)
        raw = model.normalizer.denormalize_actions(model.decode(mu, feat.expand(k, -1) if closed else None))
        raw = raw.double().numpy()
        dpos, dquat, grip = raw[..., :3], raw[..., 3:7], raw[..., 7]

    def decode_k() -> None:
        with torch.no_grad():
            model.decode(mu, feat.expand(k, -1) if closed else None)

    def rnd_score() -> None:
        with torch.no_grad():
            policy.rnd.score(feat, st_raw)

    per_measure = {
        "det_std": lambda: ms.skill_uncertainty(ls_np), "logdet_std": lambda: ms.logdet_spread(ls_np),
        "mean_spread": lambda: ms.mean_spread(mu_np, ls_np), "mixture_mi": lambda: ms.mixture_mi(mu_np, ls_np),
        "decode_k_skills": decode_k, "tcp_spread": lambda: ms.tcp_spread(dpos, 1 / 30),
        "chunk_shift": lambda: ms.chunk_shift(dpos, dpos, 0), "rot_spread": lambda: ms.rot_spread(dquat),
        "grip_spread": lambda: ms.grip_spread(grip), "rnd": rnd_score,
        "state_knn": lambda: policy.state_knn.score(st[0, :16].double().numpy()),
        "state_knn+grip_knn+state_grip_knn": lambda: policy.state_knn.scores(st[0, :16].double().numpy()),
    }
    out: dict[str, float | str] = {"config": name}
    out["measures_ms"] = {m: median_ms(fn, repeats) for m, fn in per_measure.items()}
    times = timed_ms(decision, repeats)
    out["decision_ms"] = statistics.median(times)
    out["decision_p90_ms"] = float(np.percentile(times, 90))
    out["decision_min_ms"] = min(times)
    out["decision_sequential_ms"] = median_ms(decision_sequential, max(repeats // 4, 3))
    out["encode_ms"] = median_ms(encode, repeats)
    out["prior_batched_ms"] = median_ms(prior_batched, repeats)
    out["prior_sequential_ms"] = median_ms(prior_sequential, max(repeats // 4, 3))
    out["prior_speedup"] = out["prior_sequential_ms"] / out["prior_batched_ms"]
    out["decision_speedup"] = out["decision_sequential_ms"] / out["decision_ms"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=100)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    results = [
        bench("conv_64x64", HSNConfig(), args.k, args.repeats),
        # the demo's pouring policy: previous-action history and a 4-head prior ensemble
        bench("conv_64x64_4heads", HSNConfig(prior_heads=4, prior_history="prev_action"), args.k, args.repeats),
        bench("resnet18_224x224", HSNConfig(encoder="resnet18", image_size=(224, 224)), args.k, max(args.repeats // 5, 5)),
    ]
    for r in results:
        print(
            f"{r['config']:>18}: decision {r['decision_ms']:.2f} ms (min {r['decision_min_ms']:.2f}, p90 {r['decision_p90_ms']:.2f}; encode {r['encode_ms']:.2f}, prior K={args.k} "
            f"batched {r['prior_batched_ms']:.3f}); sequential decision {r['decision_sequential_ms']:.2f} ms, "
            f"prior sequential {r['prior_sequential_ms']:.2f} ms; speedup prior x{r['prior_speedup']:.1f}, "
            f"decision x{r['decision_speedup']:.1f}"
        )
        print(f"{'':>18}  per measure [ms]: " + ", ".join(f"{m} {v:.3f}" for m, v in r["measures_ms"].items()))
    conv = results[0]
    summary = {
        "k": args.k,
        "threads": args.threads,
        "load_avg_1min": os.getloadavg()[0],
        "results": results,
        "target_decision_ms": 30.0,
        "decision_ok": conv["decision_ms"] <= 30.0,
        "target_prior_speedup": 10.0,
        "speedup_ok": conv["prior_speedup"] >= 10.0,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
